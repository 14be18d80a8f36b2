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

import os
import types
from dataclasses import dataclass, field

import numpy as np

from nmes.engine import jit, tick
from nmes.engine.jit import nb  # imported there, where numba's own refusals are said
from nmes.engine.layout import flatten
from nmes.errors import ConfigError
from nmes.measurement import Measurement

METRIC_NAMES = (
    "rms_error_deg", "max_steady_state_error_deg", "rms_steady_state_error_deg", "rms_input",
    "max_steady_state_input", "max_abs_input", "rms_applied_input", "rms_error_extension_deg",
    "rms_error_flexion_deg",
)  # fmt: skip
LIMIT_POLICIES = ("abort", "saturate")
# Subject-ticks per time block by default: the block's inputs and traces are computed and
# handed over in Python once per block, so small batches take longer blocks (measured,
# one subject, 30 s: 21.2 ms with 8192-tick blocks, 23.9 ms with 2000, 24.9 ms in one).
TICKS_PER_BLOCK = 8192
VARIANTS = ("one", "serial", "parallel")


@dataclass(frozen=True, slots=True, kw_only=True)
class Trial:
    """One closed-loop trial of ``batch`` subjects, as the engine runs it.

    ``input_delay_samples``: (B,) whole samples of physical input delay per subject.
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
    input_delay_samples: np.ndarray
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


def kernel(plant_rhs, n_params: int, sense_law, ctrl_law, variant: str, delayed: bool,
           dims: tuple[int, int, int]):
    """The compiled ``run_ticks`` for one combination of laws (compiled on first call);
    ``dims``: the plant's joints, inputs and states, constants of the build."""
    key = (plant_rhs, n_params, sense_law, ctrl_law, variant, delayed, dims)
    fn = _KERNELS.get(key)
    if fn is not None:
        return fn
    g = dict(jit.law_globals(tick))
    g["plant_rhs"] = jit.inline_law(plant_rhs)
    g["sense_law"] = jit.inline_law(sense_law)
    g["ctrl_law"] = jit.inline_law(ctrl_law)
    g["param_tuple"] = jit.inline(tick.lone_params if variant == "one"
                                  else tick.make_param_tuple(n_params))
    g["rk4_subject"] = jit.rebind(tick.rk4_subject, g)
    g["rk4_block"] = jit.rebind(tick.rk4_delayed if delayed else tick.rk4_plain, g)
    g["prange"] = nb.prange if variant == "parallel" else range
    g["NMAX"] = 1 if variant == "one" else tick.BLOCK
    g["NQ"], g["NU"], g["NX"] = (int(d) for d in dims)
    tag = (jit.source_tag(tick, plant_rhs, sense_law, ctrl_law)
           + f"{n_params}_{'x'.join(str(int(d)) for d in dims)}_{variant}"
           + ("_delayed" if delayed else ""))
    # Each build has its own names: compiled functions are linked by name, and cached
    # libraries loaded in a later process must not resolve one build's callee to another.
    g["_tick_block"] = jit.rebind(tick._tick_block, g, jit.plain, f"_tick_block_{tag}")
    opts = dict(error_model="numpy", nogil=True)
    if variant == "parallel":
        opts["parallel"] = True
    fn = jit.rebind(tick.run_ticks, g, jit.cached(**opts), f"run_ticks_{tag}")
    _KERNELS[key] = fn
    return fn


def kernel_spec(plant, sensor, controller, variant: str, n_params: int | None = None) -> tuple:
    """The arguments of :func:`kernel` for these components: everything that decides
    their compiled tick (``nmes compile`` groups scenarios by it). ``n_params``: the rows
    of the plant's packed parameters, if the caller has packed them (default: packs one
    subject)."""
    if n_params is None:
        n_params = plant.packed(1).shape[0]
    return (plant.engine_rhs, int(n_params), sensor.law, controller.law, variant,
            plant.state_delay_s > 0, (int(plant.n_q), int(plant.n_u), len(plant.state_names)))


_STEPPERS: dict = {}


def plant_step(plant, *, compiled: bool = True):
    """``step(t, h, n, x, u, w) -> x``: n RK4 steps of one subject of ``plant``, input
    ``u`` (m,) and disturbance ``w`` held, with the engine's integrator and the plant's
    law, for a caller that owns time. ``compiled=False`` runs the same two sources
    interpreted (no compile when a process starts: the hardware emulator, which must
    answer its host at once; about 0.1 ms per step)."""
    if plant.state_delay_s > 0:
        raise ConfigError("plant.tau_s", "a state-delayed plant is integrated by the engine's "
                          "trial only (its history lives there)")
    P = np.ascontiguousarray(plant.packed(1), dtype=float)
    key = (plant.engine_rhs, P.shape[0], compiled)
    fn = _STEPPERS.get(key)
    if fn is None and not compiled:
        g = dict(vars(tick))
        g["plant_rhs"] = plant.engine_rhs
        g["rk4_subject"] = types.FunctionType(tick.rk4_subject.__code__, g, "rk4_subject")
        fn = _STEPPERS[key] = types.FunctionType(tick.rk4_one.__code__, g, "rk4_one")
    elif fn is None:
        g = dict(jit.law_globals(tick))
        g["plant_rhs"] = jit.inline_law(plant.engine_rhs)
        g["rk4_subject"] = jit.rebind(tick.rk4_subject, g)
        tag = jit.source_tag(tick, plant.engine_rhs) + f"{P.shape[0]}"
        fn = _STEPPERS[key] = jit.rebind(tick.rk4_one, g, jit.cached(
            error_model="numpy", nogil=True), f"rk4_one_{tag}")
    p = tuple(float(v) for v in P[:, 0])
    nx = len(plant.state_names)
    m = plant.n_u

    def step(t, h, n, x, u, w):
        xx = np.zeros(4)
        xx[:nx] = np.asarray(x, dtype=float).reshape(-1)[:nx]
        uu = np.asarray(u, dtype=float).reshape(-1)
        y = fn(float(t), float(h), int(n), xx, float(uu[0]), float(uu[m - 1]),
               float(np.asarray(w, dtype=float).reshape(-1)[0]), p)
        return np.array(y[:nx]).reshape(1, nx)

    return step


def padded_batch(batch: int) -> int:
    """The columns of the engine's ``(rows, B)`` arrays for a batch of ``batch``: B, or,
    where the row stride (8 B bytes) lies within 128 bytes of a multiple of 4 KiB, B
    raised by at most 48 subjects to a stride 256 bytes past one (B % 512 = 32). A store
    to row r and a load from row r' of a nearby subject then no longer share address
    bits 0-11, which the CPU takes for a dependency (4K aliasing). Measured per leg and
    tick on 2 cores (AMD EPYC, knee + RISE, 5 s): 512 / 1,024 / 1,536 / 2,048 subjects
    74.7-78.1 ns, 520 (64 bytes past) 73.5 ns, 1,040 (128) 69.4 ns, 1,000 / 2,000 /
    2,080 (192-384 bytes from one) 66.7-67.6 ns. The extra columns are dummies (copies
    of the last subject) whose results are dropped; docs/scale.md has the figures
    with the padding."""
    if batch <= tick.BLOCK:
        return batch
    r = batch % 512
    if r < 16:
        return batch - r + 32
    if r > 496:
        return batch - r + 544
    return batch


def _pad(a, width: int) -> np.ndarray:
    """``a`` (..., B) widened to (..., width) with copies of its last column, C-contiguous."""
    a = np.asarray(a)
    extra = width - a.shape[-1]
    if extra == 0:
        return a
    return np.ascontiguousarray(np.concatenate([a, np.repeat(a[..., -1:], extra, axis=-1)],
                                               axis=-1))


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


_POOL = None


def _inputs_pool():
    """One worker thread that computes the next time block's inputs (the reference and
    its features in numpy, each subject's noise) while the compiled tick, which holds no
    GIL, runs the current block on the other core. Measured on rise-dual-period (one
    subject, 30 s, 12 alternating runs): 34.9 against 40.2 ms."""
    global _POOL
    if _POOL is None:
        from concurrent.futures import ThreadPoolExecutor

        _POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="nmes-inputs")
    return _POOL


def _forget_pool():  # a forked child has the pool object but not its thread
    global _POOL
    _POOL = None


os.register_at_fork(after_in_child=_forget_pool)


class Session:
    """A trial held open between calls: :meth:`advance` runs it on to a later tick.

    Everything :func:`run` keeps between time blocks lives here, so a caller can stop
    after any tick, read the plant state, the measurement and the applied input, change
    the controller's gain rows ``G`` (for :class:`~nmes.controllers.constant.Constant`
    these are the commands themselves: an action supplied from outside, as a
    reinforcement-learning environment does) and go on. The ticks run are the same
    compiled tick as :func:`run`'s, block for block.

    ``threads`` (default True) lets the parallel build use every core for a batch of
    more than one block, and otherwise lets a second thread compute the next time
    block's inputs while the current block runs (the same numbers either way).
    """

    def __init__(self, trial: Trial, *, trace_every: int = 0, trace_sink=None,
                 time_block: int | None = None, threads: bool = True,
                 trace_out: np.ndarray | None = None, refs_out: np.ndarray | None = None):
        check_trial(trial)
        self.trial = trial
        plant, ctrl, sensor, stim = trial.plant, trial.controller, trial.sensor, trial.stimulation
        B, h = trial.batch, trial.integration_step_s
        self._Bp = Bp = padded_batch(B)  # the kernel's columns (B and dummies)
        self.nq, self.m = nq, m = plant.n_q, plant.n_u
        self.nx = nx = len(plant.state_names)
        if trace_every < 0:
            raise ConfigError("trace_every", "must be >= 0")
        if time_block is None:
            time_block = max(2000, TICKS_PER_BLOCK // B)
        if trace_every and time_block % trace_every:
            time_block = max(trace_every, (time_block // trace_every) * trace_every)
        self.trace_every, self.trace_sink, self.time_block = trace_every, trace_sink, time_block
        P = _pad(np.ascontiguousarray(plant.packed(B), dtype=float), Bp)
        self._variant = _variant(B, threads)
        self._fn = kernel(*kernel_spec(plant, sensor, ctrl, self._variant, P.shape[0]))
        X = np.zeros((4, Bp))
        X[:nx] = _pad(np.asarray(trial.x0, dtype=float).T, Bp)
        X0 = X.copy()
        self._T_hist = T_hist = (int(round(plant.state_delay_s / h))
                                 if plant.state_delay_s > 0 else 0)
        hist = np.zeros((T_hist + 2 if T_hist else 1, 4, Bp))
        hist[0] = X0
        dsamp = _pad(np.ascontiguousarray(trial.input_delay_samples, dtype=np.int64).reshape(B),
                     Bp)
        self._L = int(dsamp.max()) + 1
        dbuf = np.zeros((self._L, m, Bp))
        limit = np.full(m, np.inf) if trial.input_limit is None else np.ascontiguousarray(
            np.broadcast_to(np.asarray(trial.input_limit, dtype=float), (m,)))
        self._limit_mode = (tick.LIMIT_NONE if trial.input_limit is None else
                            tick.LIMIT_ABORT if trial.limit_policy == "abort"
                            else tick.LIMIT_SATURATE)
        da, dw, dp = (_pad(np.ascontiguousarray(a, dtype=float), Bp)
                      for a in _disturbance_rows(trial.disturbance, B))
        self._stim = (float(stim.lower), float(stim.upper)) if stim is not None else None
        self._noise = _Noise(trial.noise_seeds, nq) if (trial.noise_seeds is not None
                                                         and sensor.needs_noise) else None
        acc = np.zeros((tick.N_ACC * nq, Bp))
        for j in range(nq):
            for r in tick.MAX_ROWS:
                acc[j * tick.N_ACC + r] = -np.inf
        end = np.full(Bp, trial.T, dtype=np.int64)
        alive = np.ones(Bp, dtype=np.bool_)
        status = np.zeros(Bp, dtype=np.int8)
        SS = _pad(flatten(sensor.init(B, np.asarray(trial.x0, float)[:, :nq]), B), Bp)
        SP = np.ascontiguousarray(sensor.params_row(), dtype=float)
        Y = np.zeros((3 * nq, Bp))
        UC, UH, UA = np.zeros((m, Bp)), np.zeros((m, Bp)), np.zeros((m, Bp))
        DDQ = np.full((nq, Bp), np.nan)
        G = _pad(np.array(ctrl.gains(B), dtype=float, order="C"), Bp)  # a copy: writable
        # The public arrays are views of the subjects' columns (the kernel's arrays may
        # have dummy columns past them, see padded_batch).
        #: plant states ``(4, B)``, the accumulated metrics, the commands and applied
        #: inputs ``(m, B)``, the measurement rows (q, q', q'') of the last sensed tick
        #: ``(3 nq, B)``, the end tick and status per subject
        self.X, self.acc, self.UC, self.UA, self.Y = (X[:, :B], acc[:, :B], UC[:, :B],
                                                      UA[:, :B], Y[:, :B])
        self.end, self.status = end[:B], status[:B]
        #: the controller's gain rows ``(rows, B)``, read by every tick (writable)
        self.G = G[:, :B]
        self._n_rows = trace_shape(trial, 1)[1]  # states, measured angles, commands, inputs
        if trace_out is not None and (
                not trace_every or trace_out.dtype != np.float64
                or not trace_out.flags.c_contiguous
                or trace_out.shape != trace_shape(trial, trace_every)):
            raise ConfigError("trace_out", "must be a C-contiguous float64 array of shape "
                              f"{trace_shape(trial, max(trace_every, 1))} "
                              "(trace_array(trial, trace_every)), with trace_every > 0")
        self._trace_out = trace_out
        if refs_out is not None and (
                refs_out.dtype != np.float64 or not refs_out.flags.c_contiguous
                or refs_out.ndim != 3 or refs_out.shape[0] != trial.T
                or refs_out.shape[2] != nq):
            raise ConfigError("refs_out", "must be a C-contiguous float64 array of shape "
                              f"({trial.T}, N_DERIV, {nq})")
        self._refs_out = refs_out
        self._scr_rows = max(int(ctrl.scratch_rows), 1)
        self._empty_tr = np.zeros((1, self._n_rows, Bp))
        # every array the tick reads and writes, in its argument order (S set below)
        # The single-subject build takes its parameters as a tuple of scalars, not rows:
        # values the compiler sees as loop-invariant, so what depends on them alone (a
        # reciprocal, sin a0) is computed once per call instead of in every RK4 stage.
        # So are the sensor's (the encoder's filter coefficients, two exps, were computed
        # every tick: about 0.7 ms of the 30 s knee trial's 12 ms kernel, docs/scale.md).
        one = _variant(B, threads) == "one"
        Pk = tuple(float(v) for v in P[:, 0]) if one else P
        SP = tuple(float(v) for v in SP) if one else SP
        self._state = [X, Pk, G, None, SS, SP, Y, UC, UH, UA, DDQ, np.zeros(Bp), dbuf,
                       dsamp, limit, da, dw, dp, acc, end, alive, status, hist, X0,
                       np.zeros((nq, tick.BLOCK)), np.zeros((self._scr_rows, 1))]
        self.k = 0
        self._widx = 0
        # Inputs are prefetched on a second thread unless the caller keeps to one thread
        # (cohort workers: one process per core) or the parallel build uses every core.
        self._prefetch = threads and _variant(B, threads) != "parallel"
        self._next = None  # (k0, k1, future) of the prefetched block
        # With prefetching, the first blocks are short and double up to time_block: only
        # the first block's inputs are computed before the first tick (the 30 s knee
        # trial waited about 1.5 ms for 8,192 ticks of inputs), and each later block's
        # are ready about when the block before it ends.
        step = trace_every or 1
        self._grow = (max(step, (time_block // 8) // step * step) if self._prefetch
                      else time_block)
        # Tick 0 is sensed before the controller's init (RISE keeps e2(0), NN draws weights).
        T0 = min(self._block_len(), trial.T)
        blk = self._block_inputs(0, T0)
        self._state[3] = np.zeros((1, Bp))
        self._call(0, 1, 0, True, blk, self._empty_tr, 0)
        y0 = Measurement.from_rows(self.Y, nq)
        self._state[3] = _pad(flatten(ctrl.init(B, 0.0, y0, blk[1][0]), B), Bp)
        self._blk = (0, T0, blk)

    def _block_len(self) -> int:
        """The length of the next time block (the first ones grow, see __init__)."""
        n = self._grow
        self._grow = min(2 * n, self.time_block)
        return n

    def _block_inputs(self, k0, k1, ahead=False):
        """The time-indexed inputs of ticks k0 .. k1 - 1. ``ahead``: computed on the
        other core while the kernel runs the block before (see :meth:`_touch_trace`)."""
        trial, ctrl, nq = self.trial, self.trial.controller, self.nq
        t = np.arange(k0, k1, dtype=float)  # k dt, in one array (k as a float is exact)
        t *= trial.dt
        refs = np.asarray(trial.reference.sample_many(t), dtype=float)  # (n, 5, nq)
        if refs.shape[2] != nq:
            raise ConfigError("reference", f"has {refs.shape[2]} joints, the plant has {nq}")
        if self._refs_out is not None:
            if refs.shape[1] != self._refs_out.shape[1]:
                raise ConfigError("refs_out", f"must have {refs.shape[1]} rows of derivatives")
            self._refs_out[k0:k1] = refs
        if ahead and self._trace_out is not None:
            self._touch_trace(k0, k1)
        feats = ctrl.features(refs)
        rv = np.ascontiguousarray(np.concatenate([refs.reshape(len(t), -1), feats], axis=1))
        nz = (_pad(self._noise.block(k1 - k0), self._Bp) if self._noise is not None
              else np.zeros((1, nq, self._Bp)))
        return (t, refs, rv, _pulses(trial.stimulation, k0, k1, trial.dt), t >= trial.settle_s,
                np.ascontiguousarray(refs[:, 1, :] > 0), np.ascontiguousarray(refs[:, 1, :] < 0),
                nz)

    def _touch_trace(self, k0, k1):
        """Write one double in each 4 KiB page of the trace rows of ticks k0 .. k1 - 1, so
        that the kernel finds them mapped: the first write to a fresh page faults, and
        the 30 s knee trial's kernel took 10.60 ms with a fresh trace against 10.31 ms
        with one written before (minimum of 20, alternating)."""
        ev = self.trace_every
        rows = self._trace_out[-(-k0 // ev): -(-k1 // ev)].reshape(-1)
        rows[::4096 // rows.itemsize] = 0.0
        if rows.size:
            rows[-1] = 0.0

    def _call(self, k0, k1, kb, sense_only, blk, tr, trace_every):
        """Ticks k0 .. k1 - 1 of the block whose inputs ``blk`` start at tick kb."""
        trial, ctrl = self.trial, self.trial.controller
        lower, upper = self._stim if self._stim is not None else (0.0, 0.0)
        cfg = (float(trial.dt), float(trial.integration_step_s), int(trial.nsub),
               self._stim is not None, lower, upper, int(self._limit_mode), int(self._T_hist),
               bool(ctrl.needs_acceleration), self._noise is not None, sense_only,
               nb.get_num_threads() if self._variant == "parallel" else 1)
        _, _, rv, pulses, ssm, ext, flx, nz = blk
        args = (k0, k1, kb, cfg, (*self._state, tr), rv, pulses, ssm, ext, flx, nz,
                self._widx, trace_every, self._scr_rows)
        # (batch first: numba's ``signatures`` costs about 0.1 ms a call)
        if self.trial.batch == 1 or self._fn.signatures:
            self._fn(*args)
        else:  # the first call compiles (or loads) the batch build
            with jit.batch_vectoriser():
                self._fn(*args)

    def advance(self, k_stop: int | None = None, progress=None) -> Session:
        """Run ticks ``k .. k_stop - 1`` (default: to the end of the trial)."""
        T = self.trial.T
        k_stop = T if k_stop is None else min(int(k_stop), T)
        ev = self.trace_every
        if ev and k_stop < T and k_stop % ev:  # blocks start on traced ticks
            raise ConfigError("advance", f"with trace_every = {ev}, stop on a multiple of it "
                              f"(got {k_stop})")
        while self.k < k_stop:
            kb, kb1, blk = self._blk
            if self.k >= kb1:  # the next time block's inputs, computed once for all calls
                nxt, self._next = self._next, None
                if nxt is not None:
                    kb, kb1, fut = nxt
                    blk = fut.result()
                else:
                    kb = self.k
                    kb1 = min(kb + self._block_len(), T)
                    blk = self._block_inputs(kb, kb1)
                self._blk = (kb, kb1, blk)
            if self._prefetch and self._next is None and kb1 < T:
                # the following block's inputs, computed on the other core while the
                # kernel (which holds no GIL) runs this one
                k2 = min(kb1 + self._block_len(), T)
                self._next = (kb1, k2, _inputs_pool().submit(self._block_inputs, kb1, k2,
                                                             True))
            k0, k1 = self.k, min(k_stop, kb1)
            n_dec = (k1 - k0 + ev - 1) // ev if ev else 0
            if not n_dec:
                tr = self._empty_tr
            elif self._trace_out is not None:  # written in place (k0 is a traced tick)
                tr = self._trace_out[k0 // ev: k0 // ev + n_dec]
            else:
                tr = np.empty((n_dec, self._n_rows, self._Bp))
            self._call(k0, k1, kb, False, blk, tr, ev)
            if n_dec and self.trace_sink is not None:
                sel = slice(k0 - kb, k1 - kb, ev)  # views of this block's inputs
                self.trace_sink(np.arange(k0, k1, ev), blk[0][sel], blk[1][sel],
                                tr[:, :, :self.trial.batch])
            self._widx = (self._widx + (k1 - k0)) % self._L
            self.k = k1
            if progress is not None and (k1 == kb1 or k1 == k_stop):
                progress(k1, T)
        return self

    @property
    def alive(self) -> np.ndarray:
        """Subjects whose trial has not ended early, ``(B,)``."""
        return self.status == tick.OK

    def result(self) -> TrialResult:
        return TrialResult(metrics=finalize(self.acc, self.trial.settle_s, self.nq),
                           status=status_strings(self.status, self.end, self.trial.dt),
                           end_index=self.end,
                           x_final=np.ascontiguousarray(self.X[:self.nx].T))


def trace_shape(trial: Trial, trace_every: int) -> tuple[int, int, int]:
    """The shape of a whole trial's trace: traced ticks, rows (the plant states, the
    measured angles, the commands, the applied inputs), the kernel's columns (the
    subjects first, then any padding: see :func:`padded_batch`)."""
    p = trial.plant
    rows = len(p.state_names) + p.n_q + 2 * p.n_u
    return ((trial.T + trace_every - 1) // trace_every, rows, padded_batch(trial.batch))


def trace_array(trial: Trial, trace_every: int) -> np.ndarray:
    """An array for ``run(..., trace_out=...)``: the kernel writes the traced rows into
    it directly, with no per-block array or copy."""
    return np.empty(trace_shape(trial, trace_every))


def run(trial: Trial, *, trace_every: int = 0, trace_sink=None, time_block: int | None = None,
        threads: bool = True, progress=None, trace_out: np.ndarray | None = None,
        refs_out: np.ndarray | None = None) -> TrialResult:
    """Simulate every subject of ``trial``; metrics stream, traces go to ``trace_sink``.

    ``trace_every``: keep every n-th tick (0: none). ``trace_sink(k, t, refs, traces)`` is
    called per time block with the traced tick indices, times (s), reference samples
    ``(n, N_DERIV, nq)`` and ``traces`` ``(n, rows, B)``: the plant states, the measured
    angles, the commands and the applied inputs, in that order.
    ``progress(k, T)`` is called after each time block. ``trace_out``: an array of
    :func:`trace_array`, filled with the whole trace (the sink then gets views of it).
    ``refs_out``: a ``(T, N_DERIV, nq)`` array, filled with every tick's reference samples
    (on the other core, with the inputs of each block after the first).
    """
    return Session(trial, trace_every=trace_every, trace_sink=trace_sink, time_block=time_block,
                   threads=threads, trace_out=trace_out,
                   refs_out=refs_out).advance(progress=progress).result()


def metric_names(nq: int = 1) -> tuple[str, ...]:
    """The metric keys of a plant with ``nq`` joints (suffixes ``_j1``.. when nq > 1)."""
    if nq == 1:
        return METRIC_NAMES
    return tuple(f"{k}_j{j + 1}" for j in range(nq) for k in METRIC_NAMES)


def finalize(acc: np.ndarray, settle_s: float, nq: int = 1) -> dict:
    """Metric rows ``(B,)`` from the streaming accumulators (joint suffixes if nq > 1)."""
    A = tick
    # the sums of squares and their counts of the six RMS metrics, the three maxima and
    # whether they saw a sample, each as one array operation over all of them
    sums = (A.A_E2, A.A_E2_SS, A.A_U2, A.A_UA2, A.A_E2_EXT, A.A_E2_FLX)
    counts = (A.A_N, A.A_N_SS, A.A_N, A.A_N, A.A_N_EXT, A.A_N_FLX)
    maxima = (A.A_MAXE_SS, A.A_MAXU_SS, A.A_MAXABS_U)
    out = {}
    with np.errstate(invalid="ignore", divide="ignore"):
        for j in range(nq):
            a = acc[j * A.N_ACC: (j + 1) * A.N_ACC]
            n = a[list(counts)]
            rms = np.where(n > 0, np.sqrt(a[list(sums)] / np.where(n > 0, n, 1)), np.nan)
            seen = a[[A.A_N_SS, A.A_N_SS, A.A_N]] > 0
            mx = np.where(seen, a[list(maxima)], np.nan)
            sfx = "" if nq == 1 else f"_j{j + 1}"
            out.update({
                f"rms_error_deg{sfx}": rms[0],
                f"max_steady_state_error_deg{sfx}": mx[0],
                f"rms_steady_state_error_deg{sfx}": rms[1],
                f"rms_input{sfx}": rms[2],
                f"max_steady_state_input{sfx}": mx[1],
                f"max_abs_input{sfx}": mx[2],
                f"settle_s{sfx}": np.full(a.shape[1], float(settle_s)),
                f"rms_applied_input{sfx}": rms[3],
                f"rms_error_extension_deg{sfx}": rms[4],
                f"rms_error_flexion_deg{sfx}": rms[5],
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
