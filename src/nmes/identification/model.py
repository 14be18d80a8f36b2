"""The knee model as identification sees it: which parameters, and their batched prediction.

A candidate parameter set is a column of a batch: :func:`predict` runs the compiled
engine once per recording with B candidates as B subjects (per-subject plant rows, per
subject delays), the recorded stimulation replayed by the playback law
(:mod:`nmes.controllers.playback`) through the recording's pulse-rate hold. No second
integrator or plant: the same tick as ``nmes run``. The sensor is ideal: the model's
angle is compared with the measured one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nmes.controllers.playback import Playback
from nmes.errors import ConfigError
from nmes.signals.sensors import IdealSensor
from nmes.stimulation import Stimulation

# name: (transform, lower, upper, group, unit, what it is). Inside the optimiser a
# "log" parameter is log(value) and a "lin" one is the value itself.
PARAMS: dict[str, tuple[str, float, float, str, str, str]] = {
    "I_com": ("log", 1e-3, 1.0, "passive", "kg m^2", "shank-foot inertia, J of (2-2)"),
    "k1": ("log", 1e-3, 100.0, "passive", "N m/rad", "elastic moment scale of (2-3)"),
    "k2": ("log", 0.05, 20.0, "passive", "1/rad", "elastic moment shape of (2-3)"),
    "k3": ("lin", -1.0, 3.0, "passive", "rad", "elastic rest angle of (2-3)"),
    "B1": ("log", 1e-4, 10.0, "passive", "N m", "Coulomb-like damping of (2-4)"),
    "B2": ("log", 0.5, 500.0, "passive", "s/rad", "tanh slope of (2-4)"),
    "B3": ("log", 1e-3, 10.0, "passive", "N m s/rad", "viscous damping of (2-4)"),
    "V_min": ("lin", 0.0, 80.0, "recruitment", "V", "recruitment threshold of (4-6)"),
    "V_max": ("lin", 10.0, 1000.0, "recruitment", "V", "recruitment saturation of (4-6)"),
    "F_max": ("log", 100.0, 50_000.0, "recruitment", "N", "peak force F_m of (4-2)"),
    "w": ("log", 1.0, 500.0, "activation", "rad/s", "calcium dynamics rate of (4-5)"),
    "phi_min": ("lin", 0.01, 0.99, "fatigue", "1", "fatigue floor of (4-7)"),
    "T_f": ("log", 1.0, 2000.0, "fatigue", "s", "fatigue time constant of (4-7)"),
    "T_r": ("log", 1.0, 2000.0, "fatigue", "s", "recovery time constant of (4-7)"),
    "delay_s": ("lin", 0.0, 0.200, "delay", "s", "electromechanical delay (ch. 5.5)"),
}
DELAY = "delay_s"
# Muscle options of each model name; "knee" takes them from the base scenario's plant.
MODELS = {"knee": None, "knee-static": (False, False), "knee-calcium": (True, False),
          "knee-fatigue": (True, True)}
_PASSIVE = ("I_com", "k1", "k2", "k3", "B1", "B2", "B3")
# What each muscle option fits when --params is not given (the protocols' full model).
DEFAULT_PARAMS = {
    (False, False): (*_PASSIVE, "V_min", "F_max", DELAY),
    (True, False): (*_PASSIVE, "V_min", "F_max", "w", DELAY),
    # V_max too, as a nuisance parameter: below saturation F_max absorbs it in the force,
    # but the fatigue rate (4-7) is driven by the activation x, which scales with
    # 1 / (V_max - V_min). Held at its base value, a person's other V_max biases T_f by
    # their ratio (-2.5 % for -2.5 %, measured in the recovery study) and the intervals
    # miss; fitted, the F_max-V_max correlation (+1.00) carries into T_f's interval.
    (True, True): (*_PASSIVE, "V_min", "F_max", "V_max", "w", "phi_min", "T_f", "T_r", DELAY),
}
NEEDS = {"w": "calcium", "phi_min": "fatigue", "T_f": "fatigue", "T_r": "fatigue"}
FAIL_RESIDUAL_RAD = 1.0  # the residual of a sample after a candidate's trial aborted


def model_options(model: str, base) -> tuple[bool, bool]:
    """(calcium, fatigue) of ``--model`` (``knee``: the base plant's own)."""
    if model not in MODELS:
        raise ConfigError("--model", f"unknown model {model!r}; allowed: {', '.join(MODELS)}")
    return MODELS[model] or (bool(base.calcium), bool(base.fatigue))


def parse_params(text: str | None, calcium: bool, fatigue: bool) -> list[str]:
    """The parameters fitted, from ``--params a,b,...`` (default: the model's)."""
    names = DEFAULT_PARAMS[(calcium, fatigue)] if not text else [
        s.strip() for s in text.split(",") if s.strip()]
    out, seen = [], set()
    for n in names:
        if n in seen:
            raise ConfigError("--params", f"{n} is given twice")
        seen.add(n)
        if n not in PARAMS:
            raise ConfigError("--params", f"unknown parameter {n!r}; allowed: "
                                          f"{', '.join(PARAMS)}")
        need = NEEDS.get(n)
        if need and not {"calcium": calcium, "fatigue": fatigue}[need]:
            want = "knee-calcium" if need == "calcium" else "knee-fatigue"
            raise ConfigError("--params", f"{n} needs --model {want}")
        out.append(n)
    if not out:
        raise ConfigError("--params", "name at least one parameter")
    return out


def to_z(name: str, v):
    return np.log(v) if PARAMS[name][0] == "log" else np.asarray(v, float)


def from_z(name: str, z):
    return np.exp(z) if PARAMS[name][0] == "log" else np.asarray(z, float)


def z_bounds(names) -> tuple[np.ndarray, np.ndarray]:
    lo = np.array([float(to_z(n, PARAMS[n][1])) for n in names])
    hi = np.array([float(to_z(n, PARAMS[n][2])) for n in names])
    return lo, hi


class _Still:
    """A constant reference (the playback law does not read it): q_d = q0."""

    def __init__(self, q0: float):
        self.q0 = q0
        self.n = 1

    def sample_many(self, t):
        out = np.zeros((np.size(t), 5, 1))
        out[:, 0, 0] = self.q0
        return out

    def sample(self, t):
        return self.sample_many(np.array([t]))[0]


@dataclass(frozen=True, slots=True, kw_only=True)
class Problem:
    """Recordings, the base plant configuration and what is fitted."""

    recordings: tuple  # of Recording
    base: object  # KneeConfig: every value not fitted
    names: tuple  # parameters fitted (delay_s among them or not)
    base_delay_s: float  # s, the delay when not fitted (and the first guess)
    stride: int  # residuals every stride-th sample
    fit_masks: tuple  # per recording (T_dec,) bool: samples used by the fit
    holdout_masks: tuple  # per recording (T_dec,) bool: held-out samples

    def plant(self, Z: np.ndarray):
        """The knee plant of B candidates ``Z`` ``(B, p)`` (optimiser coordinates)."""
        from nmes.experiments.components import knee_from_config

        over = {n: from_z(n, Z[:, i]) for i, n in enumerate(self.names) if n != DELAY}
        return knee_from_config(self.base, over)

    def delays(self, Z: np.ndarray) -> np.ndarray:
        """(B,) s: the candidates' delays (the base delay when it is not fitted)."""
        if DELAY in self.names:
            return np.asarray(Z[:, self.names.index(DELAY)], float)
        return np.full(Z.shape[0], float(self.base_delay_s))


def delivered(rec) -> np.ndarray:
    """The amplitude the muscle is given at each sample: the recording's amplitude
    latched at the pulses (the pulse-rate hold of :mod:`nmes.stimulation`), ``(T,)``."""
    stim = Stimulation(frequency_hz=rec.frequency_hz, pulse_width_us=rec.pulse_width_us,
                       lower=0.0, upper=max(1.0, float(np.max(rec.amplitude))))
    pulses = stim.pulse_ticks(rec.T, rec.dt)
    idx = np.maximum.accumulate(np.where(pulses, np.arange(rec.T), 0))
    return rec.amplitude[idx]


def shifted(u: np.ndarray, n: float) -> np.ndarray:
    """``u`` delayed by ``n`` samples (not necessarily whole): u(k - n) by Keys' cubic
    convolution (a = -1/2), exact at whole samples, zero before the start. Its
    continuous first derivative in ``n`` (linear interpolation has a kink at every
    sample) lets the optimiser move the delay along its valley with the calcium rate."""
    k0 = int(np.floor(n))
    f = n - k0
    w = (((-0.5 * f + 1.0) * f - 0.5) * f,  # weights of u[k - k0 + 1], u[k - k0], ...
         (1.5 * f - 2.5) * f * f + 1.0,
         ((-1.5 * f + 2.0) * f + 0.5) * f,
         (0.5 * f - 0.5) * f * f)
    pad = np.concatenate([np.zeros(k0 + 2), u, np.zeros(1)])
    T = u.size
    out = np.zeros(T)
    for j, wj in enumerate(w):  # u[k - k0 + 1 - j] sits at pad[k + 3 - j]
        out += wj * pad[3 - j: 3 - j + T]
    return out


def predict(problem: Problem, Z: np.ndarray, *, workers: int | None = None) -> list[np.ndarray]:
    """Model angles (rad) per recording, ``(B, T_dec)`` each, for B candidates ``Z``
    ``(B, p)`` (optimiser coordinates), every ``stride``-th sample.

    The delay is applied to the held amplitude before the engine (which then has no
    delay line and no hold of its own), interpolated between samples (:func:`shifted`),
    so the prediction is smooth in the delay and the optimiser fits it like the rest.

    The recordings, and the candidates of each, are split between ``workers`` threads
    (default: the machine's cores): the engine releases the GIL, and a fit's batch (1-20
    candidates) is too small for the engine's own parallel build, which splits 64-subject
    blocks.
    """
    import os
    from concurrent.futures import ThreadPoolExecutor

    Z = np.atleast_2d(np.asarray(Z, float))
    B = Z.shape[0]
    if B < 2:  # B >= 2 always takes the batch build: one compilation serves the fit
        return [q[:B] for q in predict(problem, np.vstack([Z, Z]), workers=workers)]
    cores = max(1, workers or os.cpu_count() or 1)
    n_chunk = max(1, min(cores, B // 2))  # chunks of >= 2 candidates
    bounds = np.linspace(0, B, n_chunk + 1).round().astype(int)
    chunks = [(int(lo), int(hi)) for lo, hi in zip(bounds[:-1], bounds[1:])]
    out = [np.empty((B, (rec.T + problem.stride - 1) // problem.stride))
           for rec in problem.recordings]
    # every (recording, chunk) is a task, the longest first: a small batch (the
    # optimiser's single trial point) still runs its recordings side by side
    tasks = sorted(((i, lo, hi) for i in range(len(problem.recordings)) for lo, hi in chunks),
                   key=lambda t: -problem.recordings[t[0]].T * (t[2] - t[1]))
    n_work = min(cores, len(tasks))
    if n_work == 1:
        for i, lo, hi in tasks:
            out[i][lo:hi] = _predict_one(problem, problem.recordings[i], Z[lo:hi])
        return out
    with ThreadPoolExecutor(max_workers=n_work) as pool:
        futs = {pool.submit(_predict_one, problem, problem.recordings[i], Z[lo:hi]):
                (i, lo, hi) for i, lo, hi in tasks}
        for f, (i, lo, hi) in futs.items():
            out[i][lo:hi] = f.result()
    return out


def _predict_one(problem: Problem, rec, Z: np.ndarray) -> np.ndarray:
    """One recording's model angles ``(B, T_dec)`` for candidates ``Z`` (B >= 2)."""
    from nmes.engine.build import run
    from nmes.sim.loop import make_trial

    Bp = Z.shape[0]
    plant = problem.plant(Z)
    delays = problem.delays(Z)
    dt = rec.dt
    held = delivered(rec)
    seq = np.stack([shifted(held, d / dt) for d in delays])
    ctrl = Playback(values=seq, dt=dt, unit="V")
    x0 = plant.initial_state(Bp)
    x0[:, 0] = float(np.mean(rec.q[: max(1, int(round(0.02 / dt)))]))
    x0[:, 1] = 0.0
    h = dt / max(1, int(np.ceil(dt / 0.001 - 1e-9)))
    trial = make_trial(plant, ctrl, _Still(float(x0[0, 0])), dt=dt, duration_s=rec.T * dt,
                       integration_step_s=h, input_delay_s=0.0, stimulation=None,
                       sensor=IdealSensor(), x0=x0, batch=Bp, settle_s=0.0)
    n_dec = (rec.T + problem.stride - 1) // problem.stride
    q = np.empty((Bp, n_dec))
    pos = [0]

    def sink(k, t, r, tr):
        n = tr.shape[0]
        q[:, pos[0]: pos[0] + n] = tr[:, 0, :].T
        pos[0] += n

    res = run(trial, trace_every=problem.stride, trace_sink=sink, threads=False)
    for b in range(Bp):  # an aborted candidate: its later samples count as misses
        if res.status[b] != "completed":
            kk = int(res.end_index[b]) // problem.stride
            q[b, kk:] = q[b, max(kk - 1, 0)] + FAIL_RESIDUAL_RAD
    q[~np.isfinite(q)] = FAIL_RESIDUAL_RAD
    return q


def measured(problem: Problem) -> list[np.ndarray]:
    """Measured angles (rad) on the same decimated grid as :func:`predict`."""
    return [rec.q[:: problem.stride] for rec in problem.recordings]
