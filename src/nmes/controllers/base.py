"""The one controller interface shared by the simulator, cohorts and the real-time loop.

A controller holds only gains (a frozen dataclass). Its state is a small NamedTuple of
arrays created by ``init`` and threaded through ``step``; nothing is mutated. Arrays
carry the batch axis first: measurements are ``(B, n)``, commands ``(B, m)``.

The reference sample handed to a controller is an array ``(N_DERIV, n)``: row k is the
k-th time derivative of the desired trajectory at the sample time (k = 0..4), shared
by every member of the batch.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

N_DERIV = 5  # rows of a reference sample: q_d, q_d', q_d'', q_d''', q_d''''


class Measurement(NamedTuple):
    """What a controller may see at a sample time.

    q, dq: measured joint angle (rad) and velocity (rad/s), each ``(B, n)``.
    ddq: measured acceleration (rad/s^2), ``(B, n)``; NaN unless the sensor model is
    asked for it (only the fatigue backstepping controller of ch. 4 needs it).
    """

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray


@runtime_checkable
class Controller(Protocol):
    """Discrete-time controller.

    Attributes:
        dt: nominal sample period in seconds.
        n_out: number of command channels.
        unit: unit of the command ("V", "N m", "us").
        needs_acceleration: True when ``Measurement.ddq`` must be finite.
    """

    dt: float
    n_out: int
    unit: str
    needs_acceleration: bool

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
    s0_leaves = [np.array(a, copy=True) for a in _leaves(s0)]
    u1, s1 = ctrl.step(s0, ctrl.dt, ctrl.dt, y, ref)
    assert isinstance(u1, np.ndarray), "command must be an ndarray"
    assert u1.shape == (batch, ctrl.n_out), f"command shape {u1.shape} != {(batch, ctrl.n_out)}"
    assert np.all(np.isfinite(u1)), "command must be finite for finite input"
    for a, b in zip(y, y_copy, strict=True):
        assert np.array_equal(a, b, equal_nan=True), "step mutated the measurement"
    assert np.array_equal(ref, ref_copy), "step mutated the reference"
    for a, b in zip(_leaves(s0), s0_leaves, strict=True):
        assert np.array_equal(np.asarray(a), b, equal_nan=True), "step mutated its input state"
    u1b, _ = ctrl.step(s0, ctrl.dt, ctrl.dt, y, ref)
    assert np.array_equal(u1, u1b), "step is not a pure function of its arguments"
    s = s1
    for k in range(2, steps + 1):
        u, s = ctrl.step(s, k * ctrl.dt, ctrl.dt, y, ref)
        assert u.shape == (batch, ctrl.n_out)
    return True


def _leaves(state) -> list:
    if isinstance(state, tuple):
        out = []
        for s in state:
            out.extend(_leaves(s))
        return out
    return [state]
