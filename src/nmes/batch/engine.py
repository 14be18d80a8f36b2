"""Run a :class:`~nmes.batch.spec.BatchSpec`: compiled (numba) or pure numpy, same results.

The trial is advanced in time blocks. Per block the reference trajectory, the pulse
schedule and the steady-state / phase masks are computed once for all subjects, the
sensor noise is drawn from each subject's own stream (the same numbers as
:func:`nmes.sim.loop.simulate` draws up front), and the decimated traces of the block
are handed to ``trace_sink`` and forgotten, so memory does not grow with the duration.
Metrics are accumulated per subject as the trial runs (:mod:`nmes.batch.kernel`), never
from stored ``(B, T)`` arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nmes.batch import kernel as K
from nmes.batch.spec import BatchSpec, _controller_classes, check_supported, per_subject
from nmes.controllers.base import Measurement
from nmes.controllers.rise import Rise
from nmes.errors import ConfigError
from nmes.plants import knee_kernel
from nmes.signals.sensors import EncoderSensor

BACKENDS = ("auto", "numba", "numpy")
LANES = 16  # batches run padded to a multiple of this (>= any vector width x interleave)
METRIC_NAMES = (
    "rms_error_deg", "max_steady_state_error_deg", "rms_steady_state_error_deg", "rms_input",
    "max_steady_state_input", "max_abs_input", "rms_applied_input", "rms_error_extension_deg",
    "rms_error_flexion_deg",
)  # fmt: skip
TRACE_NAMES = ("q_rad", "dq_rad_s", "q_meas_rad", "u_cmd", "u_applied")


@dataclass(frozen=True, slots=True)
class BatchResult:
    """Per-subject metrics ``(B,)`` (the names of :func:`nmes.analysis.metrics.compute_metrics`),
    status strings and end indices; ``x_final`` the plant states at the end ``(B, n_x)``."""

    metrics: dict
    status: list
    end_index: np.ndarray
    x_final: np.ndarray
    backend: str

    def rows(self) -> list[dict]:
        """One dict per subject, as :func:`nmes.analysis.metrics.result_metrics` gives."""
        out = []
        for b in range(len(self.status)):
            row = {"status": self.status[b]}
            row.update({k: float(v[b]) for k, v in self.metrics.items()})
            out.append(row)
        return out


def resolve_backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise ConfigError("--engine", f"must be one of {', '.join(BACKENDS)} (got {backend!r})")
    if backend == "auto":
        return "numba" if K.HAVE_NUMBA else "numpy"
    if backend == "numba" and not K.HAVE_NUMBA:
        raise ConfigError("--engine", "numba is not installed (pip install nmes[fast])")
    return backend


def _block_times(spec: BatchSpec, k0: int, k1: int):
    """Shared per-tick inputs for ticks [k0, k1): refs (n, 5), pulses, masks."""
    t = np.arange(k0, k1) * spec.dt
    refs = np.ascontiguousarray(spec.reference.sample_many(t)[:, :, 0])
    if spec.stimulation is not None:
        i = np.arange(max(k0 - 1, 0), k1)
        kk = np.floor(i * spec.dt * spec.stimulation.frequency_hz + 1e-9)
        p = np.empty(k1 - k0, dtype=bool)
        if k0 == 0:
            p[0] = True
            p[1:] = kk[1:] > kk[:-1]
        else:
            p[:] = kk[1:] > kk[:-1]
    else:
        p = np.ones(k1 - k0, dtype=bool)
    ss = t >= spec.settle_s
    return t, refs, p, ss, refs[:, 1] > 0, refs[:, 1] < 0


class _Noise:
    """Each subject's standard normals, drawn block by block from its own stream."""

    def __init__(self, seeds):
        self.rngs = [np.random.default_rng(s) for s in seeds]

    def block(self, n: int) -> np.ndarray:
        out = np.empty((n, len(self.rngs)))
        for b, r in enumerate(self.rngs):
            out[:, b] = r.standard_normal((n, 1))[:, 0]
        return out


def _gains(ctrl, B):
    NNRise, PDCompensated = _controller_classes()
    g = np.zeros((4, B))
    if isinstance(ctrl, Rise | NNRise):
        for i, name in enumerate(("ks", "beta", "alpha1", "alpha2")):
            g[i] = per_subject(getattr(ctrl, name), B, f"controller.{name}")
    else:
        g[0] = per_subject(ctrl.k_b, B, "controller.k_b")
        g[1] = per_subject(ctrl.alpha, B, "controller.alpha")
    return g


def _init(spec: BatchSpec):
    """Sensor and controller initialisation with the reference objects (tick 0)."""
    B = spec.batch
    x = np.array(spec.x0, dtype=float)
    s_state = spec.sensor.init(B, x[:, :1])
    return x, s_state


def run(
    spec: BatchSpec,
    *,
    backend: str = "auto",
    time_block: int = 2000,
    trace_every: int = 0,
    trace_sink=None,
    threads: bool = True,
) -> BatchResult:
    """Simulate every subject of ``spec``; metrics stream, traces go to ``trace_sink``.

    ``trace_every``: keep every n-th tick (0: no traces). ``trace_sink(k, t, q_des,
    traces)`` is called per time block with the traced tick indices ``k``, times ``t``
    (s), the reference angle ``q_des`` (rad) and ``traces`` ``(N_TRACE, n, B)`` in the
    order of :data:`TRACE_NAMES`.
    """
    check_supported(spec)
    backend = resolve_backend(backend)
    if trace_every < 0:
        raise ConfigError("--traces", "must be >= 0")
    if trace_every and time_block % trace_every:
        time_block = max(trace_every, (time_block // trace_every) * trace_every)
    if backend == "numpy":
        from nmes.batch.numpy_path import run_numpy

        return run_numpy(spec, time_block=time_block, trace_every=trace_every,
                         trace_sink=trace_sink)
    B = spec.batch
    if B == 1 or B % LANES == 0:
        return _run_numba(spec, time_block, trace_every, trace_sink, threads)
    # Pad with copies of the last subject so that every subject runs through the
    # vectorised loop bodies, never a scalar remainder loop (whose fused multiply-adds
    # may round differently): a subject's numbers then do not depend on its position or
    # on how a cohort is chunked. The copies are dropped from the result.
    idx = np.concatenate([np.arange(B), np.full(LANES - B % LANES, B - 1)])
    sink = None
    if trace_sink is not None:
        def sink(k, t, q_des, traces):
            trace_sink(k, t, q_des, traces[:, :, :B])
    r = _run_numba(spec.subset(idx), time_block, trace_every, sink, threads)
    return BatchResult(metrics={k: v[:B] for k, v in r.metrics.items()}, status=r.status[:B],
                       end_index=r.end_index[:B], x_final=r.x_final[:B], backend=r.backend)


def _run_numba(spec, time_block, trace_every, trace_sink, threads):
    NNRise, PDCompensated = _controller_classes()
    B, T, dt = spec.batch, spec.T, spec.dt
    plant, ctrl, sensor = spec.plant, spec.controller, spec.sensor
    x, s_state = _init(spec)
    nx = x.shape[1]
    noise = _Noise(spec.noise_seeds) if spec.needs_noise else None
    t, refs, pulses, ss, ext, flx = _block_times(spec, 0, min(time_block, T))
    nz = noise.block(len(t)) if noise is not None else np.zeros((1, B))
    # tick-0 measurement through the sensor object itself
    y0, s_state = sensor.read(s_state, x[:, :1], x[:, 1:2], np.full((B, 1), np.nan),
                              nz[0][:, None] if noise is not None else None, dt)
    ref0 = spec.reference.sample_many(np.array([0.0]))[0]
    c0 = ctrl.init(B, 0.0, y0, ref0)

    X = np.zeros((4, B))  # always four rows (q, q', x, phi); unused ones stay 0
    X[:nx] = x.T
    P = np.ascontiguousarray(plant.packed(B))
    ls = np.zeros((K.N_LS, B))
    ls[K.S_QM] = y0.q[:, 0]
    ls[K.S_DQM] = y0.dq[:, 0]
    if isinstance(sensor, EncoderSensor):
        ls[K.S_QPREV] = s_state.q_prev[:, 0]
        ls[K.S_DQF] = s_state.dq_f[:, 0]
        kind, res = K.ENCODER, sensor.resolution_rad
        a_vel = 1.0 - np.exp(-2.0 * np.pi * sensor.velocity_cutoff_hz * dt)
        noise_rad = sensor.noise_rad
    else:
        kind, res, a_vel, noise_rad = K.IDEAL, 1.0, 0.0, 0.0
    acc = np.zeros((K.N_ACC, B))
    for r in (K.A_MAXE_SS, K.A_MAXU_SS, K.A_MAXABS_U):
        acc[r] = -np.inf
    end = np.full(B, T, dtype=np.int64)
    alive = np.ones(B, dtype=np.bool_)
    status = np.zeros(B, dtype=np.int8)
    dsamp = np.ascontiguousarray(spec.delay_samples, dtype=np.int64)
    L = int(dsamp.max()) + 1
    dbuf = np.zeros((L, B))
    stim = spec.stimulation
    has_stim = stim is not None
    lower, upper = (stim.lower, stim.upper) if has_stim else (0.0, 0.0)
    dist = spec.disturbance
    if dist is not None and hasattr(dist, "amplitudes"):
        da = np.ascontiguousarray(np.asarray(dist.amplitudes, float).reshape(B, -1).T)
        dw = np.ascontiguousarray(np.asarray(dist.omegas, float).reshape(B, -1).T)
        dp = np.ascontiguousarray(np.asarray(dist.phases, float).reshape(B, -1).T)
    else:
        da = dw = dp = np.zeros((0, B))
    gains = _gains(ctrl, B)
    cs = np.zeros((4, B))  # rows: nu, e2(0), then per-tick scratch (tau_d, e2)
    N2, g1, g2, WB, UB = 1, 0.0, 0.0, 1.0, 1.0
    nn_U, nn_W = np.zeros((4, B)), np.zeros((2, B))
    pd_hist, d_a, pd_B = np.zeros((0, B)), 0, 0.0
    if isinstance(ctrl, NNRise):
        kind_c = K.NN_RISE
        cs[K.R_NU] = c0.rise.nu[:, 0]
        cs[K.R_E20] = c0.rise.e2_0[:, 0]
        N2 = ctrl.n_hidden
        g1, g2, WB, UB = float(ctrl.gamma1), float(ctrl.gamma2), float(ctrl.W_B), float(ctrl.U_B)
        nn_U = np.ascontiguousarray(np.asarray(c0.U, float).reshape(B, 4 * N2).T)
        nn_W = np.ascontiguousarray(np.asarray(c0.W, float).reshape(B, N2 + 1).T)
    elif isinstance(ctrl, Rise):
        kind_c = K.RISE
        cs[K.R_NU] = np.asarray(c0.nu, float)[:, 0]
        cs[K.R_E20] = np.asarray(c0.e2_0, float)[:, 0]
    else:
        kind_c = K.PD_COMP
        d_a = ctrl.delay_samples
        pd_B = float(np.asarray(ctrl._B())[0, 0])
        pd_hist = np.ascontiguousarray(np.asarray(c0.history, float)[:, ::-1, 0].T)
    run_ticks = K.entry(B, threads)
    h, nsub = spec.integration_step_s, spec.nsub
    widx = pd_idx = 0
    k0 = 0
    while k0 < T:
        k1 = min(k0 + time_block, T)
        if k0 > 0:
            t, refs, pulses, ss, ext, flx = _block_times(spec, k0, k1)
            nz = noise.block(k1 - k0) if noise is not None else nz[:1]
        n_dec = (k1 - k0 + trace_every - 1) // trace_every if trace_every else 0
        tr = np.empty((K.N_TRACE, n_dec, B)) if n_dec else np.empty((K.N_TRACE, 1, B))
        run_ticks(k0, k1, k0, dt, h, nsub, refs, pulses, ss, ext, flx, nz, noise is not None,
                  X, P, plant.calcium, plant.fatigue, ls, acc, end, alive, status, dbuf, widx,
                  dsamp, has_stim, lower, upper, kind, res, a_vel, noise_rad, da, dw, dp,
                  kind_c, gains, cs, nn_U, nn_W, N2, g1, g2, WB, UB, pd_hist, pd_idx, d_a,
                  pd_B, trace_every, tr)
        if n_dec and trace_sink is not None:
            sel = np.arange(0, k1 - k0, trace_every)
            trace_sink(k0 + sel, t[sel], refs[sel, 0], tr)
        widx = (widx + (k1 - k0)) % L
        if d_a:
            pd_idx = (pd_idx + (k1 - k0)) % d_a
        k0 = k1
    return BatchResult(
        metrics=finalize(acc, spec.settle_s),
        status=status_strings(status, end, dt),
        end_index=end,
        x_final=np.ascontiguousarray(X[:nx].T),
        backend="numba",
    )


def finalize(acc: np.ndarray, settle_s: float) -> dict:
    """Metric rows ``(B,)`` from the streaming accumulators (kernel.A_* rows)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        def rms(s, n):
            return np.where(acc[n] > 0, np.sqrt(acc[s] / np.where(acc[n] > 0, acc[n], 1)), np.nan)

        has_ss = acc[K.A_N_SS] > 0
        has = acc[K.A_N] > 0
        return {
            "rms_error_deg": rms(K.A_E2, K.A_N),
            "max_steady_state_error_deg": np.where(has_ss, acc[K.A_MAXE_SS], np.nan),
            "rms_steady_state_error_deg": rms(K.A_E2_SS, K.A_N_SS),
            "rms_input": rms(K.A_U2, K.A_N),
            "max_steady_state_input": np.where(has_ss, acc[K.A_MAXU_SS], np.nan),
            "max_abs_input": np.where(has, acc[K.A_MAXABS_U], np.nan),
            "settle_s": np.full(acc.shape[1], float(settle_s)),
            "rms_applied_input": rms(K.A_UA2, K.A_N),
            "rms_error_extension_deg": rms(K.A_E2_EXT, K.A_N_EXT),
            "rms_error_flexion_deg": rms(K.A_E2_FLX, K.A_N_FLX),
        }


_REASONS = {K.ABORT_COMMAND: "controller output not finite",
            K.ABORT_STATE: "plant state not finite"}


def status_strings(status, end, dt) -> list[str]:
    """The status strings of :func:`nmes.sim.loop.simulate`."""
    out = []
    for s, e in zip(status, end):
        if s == K.OK:
            out.append("completed")
        else:
            out.append(f"aborted: {_REASONS[int(s)]} at t = {int(e) * dt:.3f} s")
    return out


__all__ = ["run", "BatchResult", "METRIC_NAMES", "TRACE_NAMES", "finalize", "knee_kernel",
           "Measurement"]
