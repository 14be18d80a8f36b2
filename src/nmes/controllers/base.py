"""The one controller interface shared by the simulator, cohorts and the real-time loop.

A controller holds only gains (a frozen dataclass). Its state is a small NamedTuple of
arrays created by ``init`` and threaded through ``step``; nothing is mutated. Arrays
carry the batch axis first: measurements are ``(B, n)``, commands ``(B, m)``.

The reference sample handed to a controller is an array ``(N_DERIV, n)``: row k is the
k-th time derivative of the desired trajectory at the sample time (k = 0..4), shared
by every member of the batch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from nmes.engine import jit
from nmes.engine.layout import cached_gains, flatten, leaves, rows, stack_rows, unflatten
from nmes.measurement import N_DERIV, Measurement

__all__ = ["N_DERIV", "Measurement", "Controller", "LawController", "law_step",
           "reference_row", "no_features", "tracking_errors", "check_controller", "sgn",
           "forwarded"]


@runtime_checkable
class Controller(Protocol):
    """Discrete-time controller.

    Attributes:
        dt: nominal sample period in seconds.
        n_out: number of command channels.
        unit: unit of the command ("V", "N m", "us").
        needs_acceleration: True when ``Measurement.ddq`` must be finite.
        law: the control law, ``law(b0, n, t, dt, Y, ref, G, S, U, scr)``: one pure
            function over packed rows for subjects [b0, b0 + n) (``Y`` the measurement
            rows of :meth:`Measurement.rows`, ``ref`` :func:`reference_row`, ``G``
            :meth:`gains`, ``S`` the packed state, updated in place, ``U`` the command
            rows, ``scr`` scratch of ``scratch_rows`` rows). The engine compiles it into
            its tick; ``step`` runs it through :func:`law_step`.
        scratch_rows: rows of scratch the law needs.
    """

    dt: float
    n_out: int
    unit: str
    needs_acceleration: bool
    scratch_rows: int

    def gains(self, batch: int) -> np.ndarray:
        """The law's parameters as ``(rows, B)`` (gains, settings, per subject)."""
        ...

    def features(self, refs: np.ndarray) -> np.ndarray:
        """Extra reference-derived inputs ``(T, k)`` for reference samples ``refs``
        ``(T, N_DERIV, n)`` (regressors along the desired trajectory); ``(T, 0)`` when
        the law needs none (:func:`no_features`)."""
        ...

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray) -> Any:
        """State at the first sample (t0), before the first ``step``."""
        ...

    def step(
        self, state: Any, t: float, dt: float, y: Measurement, ref: np.ndarray
    ) -> tuple[np.ndarray, Any]:
        """One sample: the command ``(B, n_out)`` and the new state.

        ``dt`` is the interval since the previous sample: the nominal period in
        simulation, the measured one (monotonic clock) in the real-time loop.
        """
        ...


def sgn(x):
    """numpy.sign for one value (0 at 0, NaN for NaN), for the compiled laws."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else x * 0.0)


def no_features(refs: np.ndarray) -> np.ndarray:
    """No reference-derived inputs: ``(T, 0)``."""
    return np.zeros((refs.shape[0], 0))


def reference_row(ctrl, ref: np.ndarray) -> np.ndarray:
    """The law's reference input: the ``(N_DERIV, n)`` sample flattened (entry i n + j is
    the i-th derivative for joint j), then the controller's features."""
    ref = np.asarray(ref, dtype=float)
    if ctrl.features is no_features:
        return np.ascontiguousarray(ref.reshape(-1))
    f = ctrl.features(ref[None])[0]
    return np.ascontiguousarray(np.concatenate([ref.reshape(-1), f]))


def law_step(ctrl, state, t: float, dt: float, y: Measurement, ref: np.ndarray):
    """``step`` of any controller: its compiled law on the batch, from Python.

    Pure: the state is packed into new rows, the law updates those, and a new state of
    the same structure is returned.
    """
    B = np.shape(y.q)[0]
    S = flatten(state, B)
    U = np.empty((ctrl.n_out, B))
    scr = np.empty((max(ctrl.scratch_rows, 1), B))
    jit.compiled(ctrl.law)(0, B, float(t), float(dt), y.rows(), reference_row(ctrl, ref),
                           cached_gains(ctrl, B), S, U, scr)
    return U.T.copy(), unflatten(S, state)


@dataclass(frozen=True, slots=True, kw_only=True)
class LawController:
    """The members every compiled-law controller shares; a controller subclasses it
    (``@dataclass(frozen=True, slots=True, kw_only=True)`` again) and adds its gains, its
    ``law`` and ``init``.

    ``gains`` stacks the rows of the fields named in ``gain_fields``, each broadcast to
    ``n_out`` rows per subject (a float, one value per channel, or one per subject);
    a controller with other rows overrides it. A subclass may redeclare ``unit`` or
    ``n_out`` with its own default, and make ``scratch_rows`` a property.
    """

    dt: float  # s, sample period
    n_out: int = 1
    unit: str = "V"
    needs_acceleration: bool = False
    scratch_rows = 0
    law: ClassVar[Any] = None
    features = staticmethod(no_features)
    gain_fields: ClassVar[tuple[str, ...]] = ()

    def field_rows(self, names, batch: int, width: int | None = None) -> np.ndarray:
        """The named fields as ``(len(names) * width, batch)`` rows (``width`` defaults
        to ``n_out``), each checked and named ``controller.<field>`` in an error."""
        w = self.n_out if width is None else width
        vals = [getattr(self, k) for k in names]
        if all(type(v) in (float, int) for v in vals):  # plain numbers: no per-field numpy
            out = np.empty((len(vals) * w, batch))
            out[:] = np.repeat(np.array(vals, dtype=float), w)[:, None]
            return out
        return stack_rows(*(rows(v, batch, w, f"controller.{k}") for k, v in zip(names, vals)))

    def gains(self, batch: int) -> np.ndarray:
        return self.field_rows(self.gain_fields, batch)

    def step(self, state, t: float, dt: float, y: Measurement, ref: np.ndarray):
        return law_step(self, state, t, dt, y, ref)


def forwarded(inner: str, name: str) -> property:
    """A read-only property giving ``self.<inner>.<name>``: the interface members a
    wrapping controller takes from the controller it wraps."""
    return property(lambda self: getattr(getattr(self, inner), name),
                    doc=f"``{inner}.{name}``")


def tracking_errors(y: Measurement, ref: np.ndarray, alpha1):
    """e1 = q_d - q (3-1) and e2 = e1' + alpha1 e1 (3-2), from measured q, q'."""
    e1 = ref[0] - y.q
    de1 = ref[1] - y.dq
    return e1, de1, de1 + alpha1 * e1


def check_controller(ctrl: Controller, *, batch: int = 3, n: int | None = None, steps: int = 5):
    """Conformance check for any controller: shapes, finiteness, purity.

    Raises AssertionError naming the first violated property. Used by the tests on
    every built-in controller and offered to users writing their own.
    """
    n = ctrl.n_out if n is None else n
    rng = np.random.default_rng(0)
    q = rng.normal(0.3, 0.1, (batch, n))
    y = Measurement(q, rng.normal(0, 0.5, (batch, n)), rng.normal(0, 0.5, (batch, n)))
    ref = rng.normal(0, 0.3, (N_DERIV, n))
    y_copy = Measurement(*(a.copy() for a in y))
    ref_copy = ref.copy()
    s0 = ctrl.init(batch, 0.0, y, ref)
    s0_leaves = [np.array(a, copy=True) for a in leaves(s0)]
    u1, s1 = ctrl.step(s0, ctrl.dt, ctrl.dt, y, ref)
    assert isinstance(u1, np.ndarray), "command must be an ndarray"
    assert u1.shape == (batch, ctrl.n_out), f"command shape {u1.shape} != {(batch, ctrl.n_out)}"
    assert np.all(np.isfinite(u1)), "command must be finite for finite input"
    for a, b in zip(y, y_copy, strict=True):
        assert np.array_equal(a, b, equal_nan=True), "step mutated the measurement"
    assert np.array_equal(ref, ref_copy), "step mutated the reference"
    for a, b in zip(leaves(s0), s0_leaves, strict=True):
        assert np.array_equal(np.asarray(a), b, equal_nan=True), "step mutated its input state"
    u1b, _ = ctrl.step(s0, ctrl.dt, ctrl.dt, y, ref)
    assert np.array_equal(u1, u1b), "step is not a pure function of its arguments"
    s = s1
    for k in range(2, steps + 1):
        u, s = ctrl.step(s, k * ctrl.dt, ctrl.dt, y, ref)
        assert u.shape == (batch, ctrl.n_out)
    return True
