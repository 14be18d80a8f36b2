"""Compile and drive the one tick: a trial of B subjects, any plant, controller, sensor.

:func:`run` packs the components of a :class:`Trial` into rows, compiles the tick of
:mod:`nmes.engine.tick` for this combination of laws (once per process; numba caches
the machine code on disk), then advances the trial in time blocks. Per block the
reference samples (with the controller's features), the pulse schedule and the
steady-state / phase masks are computed once for all subjects, each subject's sensor
noise is drawn from its own stream, and the traced ticks are handed to ``trace_sink``,
so memory does not grow with the duration. Metrics stream (:func:`tick.accumulate`).

Engines differ only in how they drive this: :func:`nmes.sim.loop.simulate` keeps every
tick of a trial, cohorts keep every n-th tick of each chunk (:mod:`nmes.cohort`), the
real-time loop calls the same laws through each component's ``step``/``read``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba as nb
import numpy as np

from nmes.engine import jit, tick
from nmes.engine.layout import flatten
from nmes.errors import ConfigError
from nmes.measurement import Measurement

METRIC_NAMES = (
    "rms_error_deg", "max_steady_state_error_deg", "rms_steady_state_error_deg", "rms_input",
    "max_steady_state_input", "max_abs_input", "rms_applied_input", "rms_error_extension_deg",
    "rms_error_flexion_deg",
)  # fmt: skip
LIMIT_POLICIES = ("abort", "saturate")
VARIANTS = ("one", "serial", "parallel")


@dataclass(frozen=True, slots=True, kw_only=True)
class Trial:
    """One closed-loop trial of ``batch`` subjects, as the engine runs it.

    ``delay_samples``: (B,) whole samples of physical input delay per subject.
    ``input_limit``: None or (m,) bounds on |u| with ``limit_policy`` "abort" (the
    subject's trial ends) or "saturate" (the command is clipped).
    ``noise_seeds``: one SeedSequence per subject for the sensor noise, or None.
    """

    plant: object
    controller: object
    reference: object
    stimulation: object
    sensor: object
    disturbance: object
    dt: float
    duration_s: float
    integration_step_s: float
    delay_samples: np.ndarray
    settle_s: float
    batch: int
    x0: np.ndarray
    input_limit: object = None
    limit_policy: str = "abort"
    noise_seeds: tuple | None = None
    meta: dict = field(default_factory=dict)

    @property
    def T(self) -> int:
        return int(round(self.duration_s / self.dt))

    @property
    def nsub(self) -> int:
        from nmes.sim.integrators import substeps_per_sample

        return substeps_per_sample(self.dt, self.integration_step_s)


@dataclass(frozen=True, slots=True)
class TrialResult:
    """Per-subject metrics ``(B,)`` (names of :data:`METRIC_NAMES`, joint suffixes
    ``_j1``, ``_j2`` for multi-joint plants), status strings, end indices and the final
    plant states ``(B, n_x)``."""

    metrics: dict
    status: list
    end_index: np.ndarray
    x_final: np.ndarray

    def rows(self) -> list[dict]:
        out = []
        for b in range(len(self.status)):
            row = {"status": self.status[b]}
            row.update({k: float(v[b]) for k, v in self.metrics.items()})
            out.append(row)
        return out


# ----------------------------------------------------------------------------- compile

_KERNELS: dict = {}


def kernel(plant_rhs, n_params: int, sense_law, ctrl_law, variant: str, delayed: bool):
    """The compiled ``run_ticks`` for one combination of laws (compiled on first call)."""
    key = (plant_rhs, n_params, sense_law, ctrl_law, variant, delayed)
    fn = _KERNELS.get(key)
    if fn is not None:
        return fn
    g = dict(jit.law_globals(tick))
    g["plant_rhs"] = jit.inline_law(plant_rhs)
    g["sense_law"] = jit.inline_law(sense_law)
    g["ctrl_law"] = jit.inline_law(ctrl_law)
    g["param_tuple"] = jit.inline(tick.make_param_tuple(n_params))
    g["rk4_subject"] = jit.rebind(tick.rk4_subject, g)
    g["rk4_block"] = jit.rebind(tick.rk4_delayed if delayed else tick.rk4_plain, g)
    g["prange"] = nb.prange if variant == "parallel" else range
    g["NMAX"] = 1 if variant == "one" else tick.BLOCK
    tag = (jit.source_tag(tick, plant_rhs, sense_law, ctrl_law)
           + f"{n_params}_{variant}{'_delayed' if delayed else ''}")
    # Each build has its own names: compiled functions are linked by name, and cached
    # libraries loaded in a later process must not resolve one build's callee to another.
    g["_tick_block"] = jit.rebind(tick._tick_block, g, jit.plain, f"_tick_block_{tag}")
    opts = dict(error_model="numpy", cache=True, nogil=True)
    if variant == "parallel":
        opts["parallel"] = True
    fn = jit.rebind(tick.run_ticks, g, nb.njit(**opts), f"run_ticks_{tag}")
    _KERNELS[key] = fn
    return fn


def _variant(batch: int, threads: bool) -> str:
    if batch == 1:
        return "one"
    return "parallel" if (threads and batch > tick.BLOCK) else "serial"


# ----------------------------------------------------------------------------- run


def _disturbance_rows(dist, batch: int):
    if dist is None or not hasattr(dist, "engine_rows"):
        if dist is not None and type(dist).__name__ != "NoDisturbance":
            raise ConfigError("disturbance.kind", f"{type(dist).__name__} has no engine form "
                              "(engine_rows)")
        z = np.zeros((0, batch))
        return z, z, z
    return dist.engine_rows(batch)


def _pulses(stim, k0: int, k1: int, dt: float) -> np.ndarray:
    if stim is None:
        return np.ones(k1 - k0, dtype=np.bool_)
    return stim.pulse_ticks_range(k0, k1, dt)


class _Noise:
    """Each subject's standard normals ``(n, nq)``, drawn block by block from its stream
    (the same numbers as one draw of ``(T, nq)`` up front)."""

    def __init__(self, seeds, nq: int):
        self.rngs = [np.random.default_rng(s) for s in seeds]
        self.nq = nq

    def block(self, n: int) -> np.ndarray:
        out = np.empty((n, self.nq, len(self.rngs)))
        for b, r in enumerate(self.rngs):
            out[:, :, b] = r.standard_normal((n, self.nq))
        return out


def check_trial(trial: Trial) -> None:
    """Refuse, with a one-line error, what the engine cannot run as given."""
    plant, ctrl = trial.plant, trial.controller
    for obj, section, attrs in ((plant, "plant", ("engine_rhs", "packed")),
                                (ctrl, "controller", ("law", "gains", "features")),
                                (trial.sensor, "sensor", ("law", "params_row"))):
        missing = [a for a in attrs if not hasattr(obj, a)]
        if missing:
            raise ConfigError(f"{section}.kind", f"{type(obj).__name__} does not declare "
                              f"{', '.join(missing)} (see docs/extending.md)")
    if abs(ctrl.dt - trial.dt) > 1e-12:
        raise ConfigError("controller.dt", f"must equal sim.dt_s ({trial.dt}), got {ctrl.dt}")
    if trial.limit_policy not in LIMIT_POLICIES:
        raise ConfigError("sim.limit_policy", f"must be one of {LIMIT_POLICIES}")
    if ctrl.n_out != plant.n_u:
        raise ConfigError("controller.n_out", f"the plant has {plant.n_u} inputs, the "
                          f"controller {ctrl.n_out} outputs")
    if len(plant.state_names) > 4 or plant.n_u > 2:
        raise ConfigError("plant.kind", "the engine integrates at most 4 states and 2 inputs")
    if plant.state_delay_s > 0:
        k = plant.state_delay_s / trial.integration_step_s
        if abs(k - round(k)) > 1e-9 * max(1.0, k) or round(k) < 1:
            raise ConfigError("plant.tau_s", "the state delay must be a whole number (>= 1) "
                              f"of integration steps ({trial.integration_step_s} s)")
    if ctrl.needs_acceleration:
        from nmes.signals.sensors import IdealSensor

        if not (isinstance(trial.sensor, IdealSensor) or getattr(trial.sensor, "acceleration",
                                                                   False)):
            raise ConfigError("sensor.acceleration", "this controller needs q''; set it true")


def run(trial: Trial, *, trace_every: int = 0, trace_sink=None, time_block: int = 2000,
        threads: bool = True, progress=None) -> TrialResult:
    """Simulate every subject of ``trial``; metrics stream, traces go to ``trace_sink``.

    ``trace_every``: keep every n-th tick (0: none). ``trace_sink(k, t, refs, traces)`` is
    called per time block with the traced tick indices, times (s), reference samples
    ``(n, N_DERIV, nq)`` and ``traces`` ``(n, rows, B)``: the plant states, the measured
    angles, the commands and the applied inputs, in that order.
    ``progress(k, T)`` is called after each time block.
    """
    check_trial(trial)
    plant, ctrl, sensor, stim = trial.plant, trial.controller, trial.sensor, trial.stimulation
    B, T, dt, h, nsub = trial.batch, trial.T, trial.dt, trial.integration_step_s, trial.nsub
    nq, m = plant.n_q, plant.n_u
    nx = len(plant.state_names)
    if trace_every < 0:
        raise ConfigError("trace_every", "must be >= 0")
    if trace_every and time_block % trace_every:
        time_block = max(trace_every, (time_block // trace_every) * trace_every)
    P = np.ascontiguousarray(plant.packed(B), dtype=float)
    fn = kernel(plant.engine_rhs, P.shape[0], sensor.law, ctrl.law, _variant(B, threads),
                plant.state_delay_s > 0)

    X = np.zeros((4, B))
    X[:nx] = np.asarray(trial.x0, dtype=float).T
    X0 = X.copy()
    T_hist = int(round(plant.state_delay_s / h)) if plant.state_delay_s > 0 else 0
    hist = np.zeros((T_hist + 2 if T_hist else 1, 4, B))
    hist[0] = X0
    dsamp = np.ascontiguousarray(trial.delay_samples, dtype=np.int64).reshape(B)
    L = int(dsamp.max()) + 1
    dbuf = np.zeros((L, m, B))
    limit = np.full(m, np.inf) if trial.input_limit is None else np.ascontiguousarray(
        np.broadcast_to(np.asarray(trial.input_limit, dtype=float), (m,)))
    limit_mode = (tick.LIMIT_NONE if trial.input_limit is None else
                  tick.LIMIT_ABORT if trial.limit_policy == "abort" else tick.LIMIT_SATURATE)
    da, dw, dp = (np.ascontiguousarray(a, dtype=float)
                  for a in _disturbance_rows(trial.disturbance, B))
    has_stim = stim is not None
    lower, upper = (float(stim.lower), float(stim.upper)) if has_stim else (0.0, 0.0)
    noise = _Noise(trial.noise_seeds, nq) if (trial.noise_seeds is not None
                                              and sensor.needs_noise) else None
    acc = np.zeros((tick.N_ACC * nq, B))
    for j in range(nq):
        for r in tick.MAX_ROWS:
            acc[j * tick.N_ACC + r] = -np.inf
    end = np.full(B, T, dtype=np.int64)
    alive = np.ones(B, dtype=np.bool_)
    status = np.zeros(B, dtype=np.int8)
    SS = flatten(sensor.init(B, np.asarray(trial.x0, float)[:, :nq]), B)
    SP = np.ascontiguousarray(sensor.params_row(), dtype=float)
    Y = np.zeros((3 * nq, B))
    UC, UH, UA = np.zeros((m, B)), np.zeros((m, B)), np.zeros((m, B))
    DDQ = np.full((nq, B), np.nan)
    WK = np.zeros(B)
    G = np.ascontiguousarray(ctrl.gains(B), dtype=float)
    n_rows = nx + nq + 2 * m

    def block_inputs(k0, k1):
        t = np.arange(k0, k1) * dt
        refs = np.asarray(trial.reference.sample_many(t), dtype=float)  # (n, 5, nq)
        if refs.shape[2] != nq:
            raise ConfigError("reference", f"has {refs.shape[2]} joints, the plant has {nq}")
        feats = ctrl.features(refs)
        rv = np.ascontiguousarray(np.concatenate([refs.reshape(len(t), -1), feats], axis=1))
        nz = noise.block(k1 - k0) if noise is not None else np.zeros((1, nq, B))
        return (t, refs, rv, _pulses(stim, k0, k1, dt), t >= trial.settle_s,
                np.ascontiguousarray(refs[:, 1, :] > 0), np.ascontiguousarray(refs[:, 1, :] < 0),
                nz)

    def cfg(sense_only):
        return (float(dt), float(h), int(nsub), int(nq), int(m), int(nx), has_stim, lower,
                upper, int(limit_mode), int(T_hist), bool(ctrl.needs_acceleration),
                noise is not None, sense_only)

    blk = block_inputs(0, min(time_block, T))
    t_b, refs_b, rv, pulses, ssm, ext, flx, nz = blk
    empty_tr = np.zeros((1, n_rows, B))
    E = np.zeros((nq, tick.BLOCK))
    scr_rows = max(int(ctrl.scratch_rows), 1)

    def arrays(S, tr):
        return (X, P, G, S, SS, SP, Y, UC, UH, UA, DDQ, WK, dbuf, dsamp, limit, da, dw, dp, acc,
                end, alive, status, hist, X0, E, np.zeros((scr_rows, 1)), tr)

    # Tick 0 is sensed before the controller's init (RISE keeps e2(0), NN draws weights).
    S_dummy = np.zeros((1, B))
    fn(0, 1, 0, cfg(True), arrays(S_dummy, empty_tr), rv, pulses, ssm, ext, flx, nz, 0, 0,
       scr_rows)
    y0 = Measurement.from_rows(Y, nq)
    S = flatten(ctrl.init(B, 0.0, y0, refs_b[0]), B)
    widx = 0
    k0 = 0
    while k0 < T:
        k1 = min(k0 + time_block, T)
        if k0 > 0:
            t_b, refs_b, rv, pulses, ssm, ext, flx, nz = block_inputs(k0, k1)
        n_dec = (k1 - k0 + trace_every - 1) // trace_every if trace_every else 0
        tr = np.empty((n_dec, n_rows, B)) if n_dec else empty_tr
        fn(k0, k1, k0, cfg(False), arrays(S, tr), rv, pulses, ssm, ext, flx, nz, widx,
           trace_every, scr_rows)
        if n_dec and trace_sink is not None:
            sel = np.arange(0, k1 - k0, trace_every)
            trace_sink(k0 + sel, t_b[sel], refs_b[sel], tr)
        widx = (widx + (k1 - k0)) % L
        k0 = k1
        if progress is not None:
            progress(k0, T)
    return TrialResult(metrics=finalize(acc, trial.settle_s, nq),
                       status=status_strings(status, end, dt),
                       end_index=end, x_final=np.ascontiguousarray(X[:nx].T))


def finalize(acc: np.ndarray, settle_s: float, nq: int = 1) -> dict:
    """Metric rows ``(B,)`` from the streaming accumulators (joint suffixes if nq > 1)."""
    out = {}
    A = tick
    with np.errstate(invalid="ignore", divide="ignore"):
        for j in range(nq):
            a = acc[j * A.N_ACC: (j + 1) * A.N_ACC]

            def rms(s, n, a=a):
                return np.where(a[n] > 0, np.sqrt(a[s] / np.where(a[n] > 0, a[n], 1)), np.nan)

            has_ss = a[A.A_N_SS] > 0
            has = a[A.A_N] > 0
            sfx = "" if nq == 1 else f"_j{j + 1}"
            out.update({
                f"rms_error_deg{sfx}": rms(A.A_E2, A.A_N),
                f"max_steady_state_error_deg{sfx}": np.where(has_ss, a[A.A_MAXE_SS], np.nan),
                f"rms_steady_state_error_deg{sfx}": rms(A.A_E2_SS, A.A_N_SS),
                f"rms_input{sfx}": rms(A.A_U2, A.A_N),
                f"max_steady_state_input{sfx}": np.where(has_ss, a[A.A_MAXU_SS], np.nan),
                f"max_abs_input{sfx}": np.where(has, a[A.A_MAXABS_U], np.nan),
                f"settle_s{sfx}": np.full(a.shape[1], float(settle_s)),
                f"rms_applied_input{sfx}": rms(A.A_UA2, A.A_N),
                f"rms_error_extension_deg{sfx}": rms(A.A_E2_EXT, A.A_N_EXT),
                f"rms_error_flexion_deg{sfx}": rms(A.A_E2_FLX, A.A_N_FLX),
            })
    return out


def status_strings(status, end, dt) -> list[str]:
    """"completed" or "aborted: <reason> at t = <s> s" per subject."""
    out = []
    for s, e in zip(status, end):
        if s == tick.OK:
            out.append("completed")
        else:
            out.append(f"aborted: {tick.REASONS[int(s)]} at t = {int(e) * dt:.3f} s")
    return out
