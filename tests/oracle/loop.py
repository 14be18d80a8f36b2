"""Reference: the per-tick numpy simulator the engine replaced (the test oracle).

Each control tick k (t_k = k dt):

    sense -> controller.step -> limits -> stimulation hold -> physical delay line
          -> integrate the plant over the substeps -> log

The controller's command at t_k reaches the muscle at the first pulse at or after t_k
(when a stimulation is given), then ``input_delay_s`` later through the delay line
(the electromechanical delay of ch. 5.5), and is held constant (zero-order hold) over
the RK4 substeps of [t_k, t_k+1). The disturbance torque is sampled at t_k and held
over the sample too, so the numpy and the compiled integrators compute the same thing.
"""

from __future__ import annotations

import numpy as np

from nmes.sim.integrators import input_delay_samples, substeps_per_sample
from nmes.sim.results import Result
from oracle.delay import DelayLine
from oracle.integrators import rk4_step
from oracle.sensors import IdealSensor

LIMIT_POLICIES = ("abort", "saturate")


def subject_rngs(seed: int, batch: int) -> list[np.random.Generator]:
    """One independent generator per subject (SeedSequence children), replayable alone."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(batch)]


class _StateHistory:
    """Plant states on the integration grid, for state-delayed plants (ch. 6)."""

    def __init__(self, plant, x0, h, n_total):
        self.plant, self.x0, self.h = plant, x0, h
        self.buf = np.empty((n_total + 1, *x0.shape))
        self.buf[0] = x0
        self.n = 1

    def append(self, x):
        self.buf[self.n] = x
        self.n += 1

    def at(self, s: float) -> np.ndarray:
        """State at time s, linearly interpolated; the plant's history for s < 0."""
        if s < 0.0:
            hist = getattr(self.plant, "history", None)
            return hist(s, self.x0.shape[0]) if hist is not None else self.x0
        j = s / self.h
        i = int(np.floor(j + 1e-12))
        if i >= self.n - 1:
            return self.buf[self.n - 1]
        a = j - i
        return self.buf[i] if a < 1e-12 else (1 - a) * self.buf[i] + a * self.buf[i + 1]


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
        disturbance: object with ``torque(t, batch) -> (B, n_q)`` (default: none).
        input_limit: scalar or (m,) bound on |u| for torque plants (ch. 5.4's 240 / 20 N m);
            ``limit_policy`` "abort" ends that subject's trial when it is reached,
            "saturate" clips the command.
        progress: optional callable ``progress(k, T)`` called every 1000 ticks.
    """
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"sim.duration_s: must be a finite number > 0 (got {duration_s})")
    h = dt if integration_step_s is None else integration_step_s
    nsub = substeps_per_sample(dt, h)
    if abs(controller.dt - dt) > 1e-12:
        raise ValueError(f"controller.dt: must equal sim.dt_s ({dt}), got {controller.dt}")
    if limit_policy not in LIMIT_POLICIES:
        raise ValueError(f"sim.limit_policy: must be one of {LIMIT_POLICIES}")
    if batch < 1:
        raise ValueError(f"batch: must be >= 1 (got {batch})")
    sensor = IdealSensor() if sensor is None else sensor
    if controller.needs_acceleration and not (
        isinstance(sensor, IdealSensor) or getattr(sensor, "acceleration", False)
    ):
        raise ValueError("sensor.acceleration: this controller needs q''; set it to true")
    T = int(round(duration_s / dt))
    n, m = plant.n_q, plant.n_u
    d = input_delay_samples(input_delay_s, dt)
    if np.ndim(d) and np.shape(d) != (batch,):
        raise ValueError(f"sim.input_delay_s: per-subject delays need shape ({batch},)")
    x = plant.initial_state(batch) if x0 is None else np.array(x0, dtype=float, copy=True)
    if x.shape != (batch, len(plant.state_names)):
        raise ValueError(f"x0: must have shape {(batch, len(plant.state_names))}, got {x.shape}")
    nx = x.shape[1]

    t_grid = np.arange(T) * dt
    refs = reference.sample_many(t_grid)  # (T, 5, n)
    if refs.shape[2] != n:
        raise ValueError(f"reference: has {refs.shape[2]} joints, the plant has {n}")
    rngs = subject_rngs(seed, batch)
    noise = None
    if getattr(sensor, "needs_noise", False):
        noise = np.stack([r.standard_normal((T, n)) for r in rngs], axis=0)  # (B, T, n)

    pulses = stimulation.pulse_ticks(T, dt) if stimulation is not None else np.ones(T, bool)
    off = 0.0
    delay = DelayLine(d, (batch, m), initial=off)
    held = np.full((batch, m), off)
    limit = None if input_limit is None else np.broadcast_to(np.asarray(input_limit, float), (m,))
    hist = _StateHistory(plant, x, h, T * nsub) if plant.state_delay_s > 0 else None
    tau = plant.state_delay_s

    zeros_w = np.zeros((batch, n))
    dist = (lambda s: zeros_w) if disturbance is None else (lambda s: disturbance.torque(s, batch))

    def accel(t, x, u):
        return plant.derivative(t, x, u, dist(t), _xdel(t, x))[:, n : 2 * n]

    advance = None  # the oracle integrates the per-equation derivative

    def _xdel(s, xs):
        return xs if hist is None else hist.at(s - tau)

    q_log = np.empty((batch, T, n))
    dq_log = np.empty((batch, T, n))
    qm_log = np.empty((batch, T, n))
    uc_log = np.zeros((batch, T, m))
    ua_log = np.zeros((batch, T, m))
    x_log = np.empty((batch, T, nx))
    alive = np.ones(batch, dtype=bool)
    status = ["completed"] * batch
    end_index = np.full(batch, T)
    u_applied = np.full((batch, m), off)

    def sense(k, x, s_state):
        q, dq = x[:, :n], x[:, n : 2 * n]
        ddq = accel(k * dt, x, u_applied) if controller.needs_acceleration else np.nan * q
        return sensor.read(s_state, q, dq, ddq, None if noise is None else noise[:, k], dt)

    s_state = sensor.init(batch, x[:, :n])
    y0, s_state = sense(0, x, s_state)
    c_state = controller.init(batch, 0.0, y0, refs[0])
    y = y0
    for k in range(T):
        t = k * dt
        if k > 0:
            y, s_state = sense(k, x, s_state)
        u_cmd, c_state = controller.step(c_state, t, dt, y, refs[k])
        u_cmd = np.asarray(u_cmd, dtype=float)
        bad = ~np.all(np.isfinite(u_cmd), axis=1) & alive
        if bad.any():
            _abort(bad, k, t, "controller output not finite", alive, status, end_index)
        if limit is not None:
            over = np.any(np.abs(u_cmd) >= limit, axis=1) & alive
            if limit_policy == "abort" and over.any():
                _abort(over, k, t, "input limit reached", alive, status, end_index)
            u_cmd = np.clip(u_cmd, -limit, limit)
        u_cmd = np.where(alive[:, None], u_cmd, 0.0)
        if pulses[k]:
            held = stimulation.clamp(u_cmd) if stimulation is not None else u_cmd
            if stimulation is not None:
                held = np.where(alive[:, None], held, 0.0)  # an aborted trial stops stimulating
        u_applied = delay.push(held)

        q_log[:, k] = x[:, :n]
        dq_log[:, k] = x[:, n : 2 * n]
        qm_log[:, k] = y.q
        uc_log[:, k] = u_cmd
        ua_log[:, k] = u_applied
        x_log[:, k] = x

        # Input and disturbance torque are held over the sample (zero-order hold).
        ua, wk = u_applied, dist(t)
        x_next = advance(t, x, ua, wk, h, nsub) if advance is not None else None
        if x_next is None:
            def f(s, xs, ua=ua, wk=wk):
                return plant.derivative(s, xs, ua, wk, _xdel(s, xs))

            for j in range(nsub):
                x = rk4_step(f, t + j * h, x, h)
                if hist is not None:
                    hist.append(x)
        else:
            x = x_next
        blown = ~np.all(np.isfinite(x), axis=1) & alive
        if blown.any():
            _abort(blown, k, t, "plant state not finite", alive, status, end_index)
            x = np.where(np.isfinite(x), x, 0.0)
        if progress is not None and k % 1000 == 0:
            progress(k, T)

    return Result(
        t=t_grid,
        q=q_log,
        dq=dq_log,
        q_meas=qm_log,
        q_des=refs,
        u_cmd=uc_log,
        u_applied=ua_log,
        x=x_log,
        state_names=tuple(plant.state_names),
        input_unit=getattr(controller, "unit", plant.input_unit),
        status=status,
        end_index=end_index,
        extras={"input_delay_samples": d if np.ndim(d) == 0 else d.tolist(), "substeps": nsub},
    )


def _abort(mask, k, t, reason, alive, status, end_index):
    for b in np.flatnonzero(mask):
        status[b] = f"aborted: {reason} at t = {t:.3f} s"
        end_index[b] = k
    alive &= ~mask
