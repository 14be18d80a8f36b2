"""The sampled-data simulator: it owns time.

Each control tick k (t_k = k dt):

    sense -> controller.step -> limits -> stimulation hold -> physical delay line
          -> integrate the plant over the substeps -> log

:func:`simulate` runs the one compiled tick of :mod:`nmes.engine.tick` and keeps every
tick. The controller's command at t_k reaches the muscle at the first pulse at or after
t_k (when a stimulation is given), then ``input_delay_s`` later through the delay line
(the electromechanical delay of ch. 5.5), and is held constant (zero-order hold) over
the RK4 substeps of [t_k, t_k+1). The disturbance torque is sampled at t_k and held
over the sample too.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from nmes.engine import build as engine
from nmes.errors import ConfigError
from nmes.signals.sensors import IdealSensor
from nmes.sim.integrators import input_delay_samples, substeps_per_sample
from nmes.sim.results import Result

LIMIT_POLICIES = engine.LIMIT_POLICIES


def subject_rngs(seed: int, batch: int) -> list[np.random.Generator]:
    """One independent generator per subject (SeedSequence children), replayable alone."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(batch)]


class LazySubjectRngs(Sequence):
    """:func:`subject_rngs`, made on first use: a build whose components draw nothing
    (most scenarios) does not pay for them (2,000 generators take about 25 ms, a
    cohort chunk builds twice)."""

    def __init__(self, seed: int, batch: int):
        self._seed, self._batch, self._rngs = seed, batch, None

    def _all(self) -> list[np.random.Generator]:
        if self._rngs is None:
            self._rngs = subject_rngs(self._seed, self._batch)
        return self._rngs

    def __len__(self) -> int:
        return self._batch

    def __getitem__(self, i):
        return self._all()[i]

    def __iter__(self):
        return iter(self._all())


def make_trial(plant, controller, reference, *, dt: float, duration_s: float,
               integration_step_s: float | None = None, input_delay_s=0.0, stimulation=None,
               sensor=None, disturbance=None, x0=None, batch: int = 1, seed: int = 0,
               noise_seeds=None, input_limit=None, limit_policy: str = "abort",
               settle_s: float = 4.0, meta=None) -> engine.Trial:
    """The engine's :class:`~nmes.engine.build.Trial` for the arguments of :func:`simulate`.

    ``noise_seeds``: one SeedSequence per subject; default ``SeedSequence(seed).spawn(B)``,
    the streams of :func:`subject_rngs`.
    """
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ConfigError("sim.duration_s", f"must be a finite number > 0 (got {duration_s})")
    h = dt if integration_step_s is None else integration_step_s
    try:
        substeps_per_sample(dt, h)
    except ValueError as exc:
        raise ConfigError("", str(exc)) from None
    if batch < 1:
        raise ConfigError("batch", f"must be >= 1 (got {batch})")
    if limit_policy not in LIMIT_POLICIES:
        raise ConfigError("sim.limit_policy", f"must be one of {LIMIT_POLICIES}")
    sensor = IdealSensor() if sensor is None else sensor
    try:
        d = input_delay_samples(input_delay_s, dt)
    except ValueError as exc:
        raise ConfigError("", str(exc)) from None
    d = np.asarray(d, dtype=np.int64)
    if d.ndim and d.shape != (batch,):
        raise ConfigError("sim.input_delay_s", f"per-subject delays need shape ({batch},)")
    x = plant.initial_state(batch) if x0 is None else np.array(x0, dtype=float, copy=True)
    if x.shape != (batch, len(plant.state_names)):
        raise ConfigError("x0", f"must have shape {(batch, len(plant.state_names))}, "
                          f"got {x.shape}")
    if noise_seeds is None:
        noise_seeds = tuple(np.random.SeedSequence(seed).spawn(batch))
    elif len(noise_seeds) != batch:
        raise ConfigError("noise_seeds", f"need one per subject ({batch})")
    return engine.Trial(
        plant=plant, controller=controller, reference=reference, stimulation=stimulation,
        sensor=sensor, disturbance=disturbance, dt=dt, duration_s=duration_s,
        integration_step_s=h, input_delay_samples=np.broadcast_to(d, (batch,)).copy(),
        settle_s=settle_s, batch=batch, x0=x, input_limit=input_limit,
        limit_policy=limit_policy, noise_seeds=tuple(noise_seeds), meta=dict(meta or {}))


def simulate(
    plant,
    controller,
    reference,
    *,
    dt: float,
    duration_s: float,
    integration_step_s: float | None = None,
    input_delay_s: float = 0.0,
    stimulation=None,
    sensor=None,
    disturbance=None,
    x0: np.ndarray | None = None,
    batch: int = 1,
    seed: int = 0,
    input_limit=None,
    limit_policy: str = "abort",
    settle_s: float = 4.0,
    progress=None,
) -> Result:
    """Run one closed-loop trial for a batch of B subjects and return its :class:`Result`.

    Args:
        plant, controller, reference: see :mod:`nmes.plants.base`,
            :mod:`nmes.controllers.base`, :mod:`nmes.signals.references`.
        dt: control sample period (s); the controller's ``dt`` must equal it.
        duration_s: trial length (s); T = round(duration_s / dt) samples.
        integration_step_s: RK4 step (s), defaults to dt; dt must be an integer multiple.
        input_delay_s: physical input (electromechanical) delay, rounded to whole samples;
            a scalar, or a (B,) array of per-subject delays.
        stimulation: a :class:`nmes.stimulation.Stimulation` (limits + pulse hold), or
            None for torque-driven plants (the command is applied as is).
        sensor: an angle sensor model (default: ideal).
        disturbance: a disturbance torque model (default: none).
        input_limit: scalar or (m,) bound on |u| for torque plants (ch. 5.4's 240 / 20 N m);
            ``limit_policy`` "abort" ends that subject's trial when it is reached,
            "saturate" clips the command.
        settle_s: start of the steady state for the metrics in ``extras["metrics"]``.
        progress: optional callable ``progress(k, T)``.
    """
    trial = make_trial(plant, controller, reference, dt=dt, duration_s=duration_s,
                       integration_step_s=integration_step_s, input_delay_s=input_delay_s,
                       stimulation=stimulation, sensor=sensor, disturbance=disturbance, x0=x0,
                       batch=batch, seed=seed, input_limit=input_limit,
                       limit_policy=limit_policy, settle_s=settle_s)
    B, T = trial.batch, trial.T
    nq, m, nx = plant.n_q, plant.n_u, len(plant.state_names)
    # The kernel writes every tick's rows into one (T, rows, columns) array. A lone
    # subject's result arrays are (1, T, n) views of it (no per-block arrays, no copies);
    # a batch's are copied out once, so that each subject's trace is contiguous.
    shape = engine.trace_shape(trial, 1)
    if B == 1:
        # The trace, the reference samples and the times in one allocation, of which the
        # result holds views: freed, it stays with the allocator for the next trial. As
        # three, glibc gave the pages back to the system after every other trial (freeing
        # the previous result took 0.28 ms, and the new one's pages faulted in again).
        n_tr, n_ref = math.prod(shape), T * 5 * nq
        buf = np.empty(n_tr + n_ref + T)
        full = buf[:n_tr].reshape(shape)
        refs = buf[n_tr: n_tr + n_ref].reshape(T, 5, nq)
        t = buf[n_tr + n_ref:]
    else:  # copied out per subject below: the trace is freed on return
        full, refs, t = np.empty(shape), np.empty((T, 5, nq)), np.empty(T)
    out = engine.run(trial, trace_every=1, progress=progress, trace_out=full, refs_out=refs)
    xs, qm, uc, ua = (full[:, a:b, :B].transpose(2, 0, 1) if B == 1 else
                      np.ascontiguousarray(full[:, a:b, :B].transpose(2, 0, 1))
                      for a, b in ((0, nx), (nx, nx + nq), (nx + nq, nx + nq + m),
                                   (nx + nq + m, nx + nq + 2 * m)))
    d = trial.input_delay_samples
    np.multiply(np.arange(T, dtype=float), dt, out=t)  # the engine's k dt (k is exact)
    return Result(
        t=t,
        q=xs[:, :, :nq],
        dq=xs[:, :, nq: 2 * nq],
        q_meas=qm,
        q_des=refs,
        u_cmd=uc,
        u_applied=ua,
        x=xs,
        state_names=tuple(plant.state_names),
        input_unit=getattr(controller, "unit", plant.input_unit),
        status=out.status,
        end_index=out.end_index,
        extras={"input_delay_samples": int(d[0]) if np.all(d == d[0]) else d.tolist(),
                "substeps": trial.nsub, "metrics": out.rows()},
    )
