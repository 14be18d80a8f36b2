"""Predictor-based controllers for input-delayed Euler-Lagrange systems, ch. 5.

Both controllers compensate a known constant input delay tau with a finite integral of
their own past commands. That history lives in the controller state (a ring of the last
``delay_samples`` commands); the delay the controller *assumes* (``delay_s``) is its own
parameter, independent of the physical delay line owned by the simulator, so a
delay-mismatch study (Table 5-3) is a change of one argument.

The commands are held between samples (zero-order hold), so on (t_{k-1}, t_k] the
applied command is u_{k-1} and, with d = round(tau / dt), the delayed one u_{k-1-d}.
A delay that is not a multiple of the sample period is rounded to the nearest sample,
as on the hardware.

Gains broadcast against the ``(B, n)`` error arrays (float, ``(n,)`` per channel, or
``(B, 1)`` for a batch of gain settings). The proofs take k_a and k_b scalar; a
per-channel gain is a diagonal gain matrix. The assumed delay may also be one per batch
member (``(B,)``), and PDCompensated's B one matrix per member (``(B, n, n)``), so a
whole mismatch study (Tables 5-2, 5-3) runs as one batch; the history is then as long
as the longest assumed delay and each member reads its own part of it.

Discretisation (``discretisation``, a field of both controllers). ``"explicit"`` (the
default) is the printed law with the finite integral over the held commands, which
excludes the command being computed: per eigenvalue c of K = k_b B dt (PD) or
k_a M^-1 dt (PID) the predictor's own loop is u_k + c (u_{k-1} + ... + u_{k-d}) = ...,
characteristic polynomial p(z) = z^d + c (z^{d-1} + ... + 1). For real c > 0 its roots
lie inside the unit circle iff c < 1 (at c = 1 they are the (d+1)-th roots of unity
other than 1; at c = 1.279, d = 100 the largest modulus is 1.00567); p(1) = 1 + c d, so
z = 1 is never a root of the PD law (it is one of the PID law's accumulated form, the
integral action). ``"implicit"`` is the trapezoid rule over (t - tau, t] including the
command u_k being formed, solved for u_k: (I + K/2) u_k = ..., own-loop polynomial
(1 + c/2) z^d + c (z^{d-1} + ... + z) + c/2, whose roots stay inside the unit circle
for every c > 0 (checked to c = 20 at d = 100). Initialising the explicit form with
lambda_max(K) >= 1 warns (:class:`ExplicitSumUnstable`), naming the field.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nmes.controllers.base import Measurement
from nmes.errors import ConfigError

FORMS = ("explicit", "implicit")


class ExplicitSumUnstable(UserWarning):
    """The explicit past-input sum's own loop has a root on or outside the unit circle."""


def _check_form(form: str) -> None:
    if form not in FORMS:
        raise ConfigError("controller.discretisation", f"must be one of {', '.join(FORMS)} "
                          f"(got {form!r})")


def own_loop_gain(k, inv_inertia: np.ndarray, dt: float) -> float:
    """lambda_max(diag(k) X dt) over the batch, X = B or M^-1 (n, n) or (B, n, n).

    The explicit past-input sum is stable in its own loop iff this is < 1.
    """
    X = np.asarray(inv_inertia, dtype=float)
    X = X[None] if X.ndim == 2 else X
    n = X.shape[-1]
    kk = np.asarray(k, dtype=float)
    kk = np.broadcast_to(kk.reshape(-1, 1) if kk.ndim == 2 and kk.shape[1] == 1 else kk,
                         (max(X.shape[0], kk.shape[0] if kk.ndim == 2 else 1), n))
    K = kk[:, :, None] * X * dt
    return float(np.max(np.abs(np.linalg.eigvals(K))))


def _warn_explicit(field: str, lam: float, delayed: bool) -> None:
    if delayed and lam >= 1.0:
        warnings.warn(f"{field}: lambda_max = {lam:.3g} >= 1, the explicit past-input sum "
                      "is unstable in its own loop; lower the gain or set "
                      "controller.discretisation = \"implicit\"", ExplicitSumUnstable,
                      stacklevel=3)


def _solve(K: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """u from (I + K/2) u = rhs, K (B or 1, n, n), rhs (B, n)."""
    n = rhs.shape[-1]
    A = np.eye(n) + 0.5 * np.broadcast_to(K, (rhs.shape[0], n, n))
    return np.linalg.solve(A, rhs[:, :, None])[:, :, 0]


def delay_samples(delay_s: float, dt: float) -> int:
    """Number of samples d = round(tau / dt) in the assumed delay."""
    if delay_s < 0:
        raise ConfigError("controller.delay_s", f"must be >= 0 (got {delay_s})")
    return int(round(delay_s / dt))


def member_delays(delay_s, dt: float) -> np.ndarray | int:
    """d = round(tau / dt): an int for one assumed delay, an int array for one per member."""
    d = np.asarray(delay_s, dtype=float)
    if d.ndim == 0:
        return delay_samples(float(d), dt)
    if d.ndim != 1 or not np.all(np.isfinite(d)) or np.any(d < 0):
        raise ConfigError("controller.delay_s", "must be a number >= 0 or one per batch "
                          f"member, shape (B,) (got {delay_s!r})")
    return np.rint(d / dt).astype(np.int64)


def _check_batch(d, batch: int):
    if np.ndim(d) == 1 and d.shape[0] != batch:
        raise ConfigError("controller.delay_s", f"one assumed delay per batch member needs "
                          f"shape ({batch},) (got {d.shape})")


class PIDCompState(NamedTuple):
    e2_0: np.ndarray  # (B, n) e2 at the first sample, rad/s
    integral: np.ndarray  # (B, n) int_0^t [alpha2 e2 + M^-1 (u_tau - u)] dtheta
    history: np.ndarray  # (B, d+1, n) commands u_{k-1}, ..., u_{k-1-d}
    prev: np.ndarray | None = None  # (B, n) integrand at t_{k-1} (used by the implicit form)


@dataclass(frozen=True, slots=True, kw_only=True)
class PIDCompensated:
    """PID with delay compensation for a known inertia matrix, (5-5), (5-6), (5-8).

    e2 = e1' + alpha1 e1                                                     (5-5)
    u  = k_a (e2 + int_0^t alpha2 e2 + M^-1(q) (u(theta - tau) - u(theta)) dtheta)
         - k_a e2(0)                                                         (5-8)

    The auxiliary signal r of (5-6) is not computed (it needs q''); its integral is,
    since r = e2' + alpha2 e2 + M^-1 (u_tau - u). ``inverse_inertia(q) -> (B, n, n)``
    is the known M^-1(q). Discretisation: the integral is advanced over
    (t_{k-1}, t_k] with e2 at t_k, M^-1(q(t_k)) and the held commands u_{k-1},
    u_{k-1-d} (``discretisation="explicit"``, the default). ``"implicit"``: the trapezoid
    rule over (t_{k-1}, t_k] with the integrand alpha2 e2 + M^-1 (u_{k-d} - u_k) at t_k,
    solved for u_k: (I + k_a dt/2 M^-1) u_k = k_a (e2 + I_{k-1} + dt/2 (alpha2 e2 +
    M^-1 u_{k-d} + f_{k-1})) - k_a e2(0), f_{k-1} the integrand at t_{k-1}. With
    ``delay_s = 0`` either form is the traditional PID of
    :func:`nmes.controllers.baseline.pid_like_compensated` (up to its constant; the
    rectangle rule for the explicit form).
    """

    k_a: float | np.ndarray  # N m s/rad (command per e2), k_a = k_a1 + k_a2 + 1 (5-9)
    alpha1: float | np.ndarray  # 1/s, (5-5)
    alpha2: float | np.ndarray  # 1/s, (5-6)
    delay_s: float | np.ndarray  # s, the delay the predictor assumes (not the plant's)
    inverse_inertia: Callable[[np.ndarray], np.ndarray]  # q (B, n) -> M^-1(q) (B, n, n)
    dt: float = 1e-3  # s
    n_out: int = 2
    unit: str = "N m"
    needs_acceleration: bool = False
    discretisation: str = "explicit"  # or "implicit" (trapezoid, solved for u_k)

    def __post_init__(self):
        _check_form(self.discretisation)

    @property
    def delay_samples(self) -> int:
        """The longest assumed delay in samples (the history length is this + 1)."""
        return int(np.max(member_delays(self.delay_s, self.dt)))

    def _e2(self, y: Measurement, ref: np.ndarray):
        e1 = ref[0] - y.q
        return (ref[1] - y.dq) + np.asarray(self.alpha1) * e1

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray) -> PIDCompState:
        n = self.n_out
        d = member_delays(self.delay_s, self.dt)
        _check_batch(d, batch)
        if self.discretisation == "explicit":  # checked at the initial posture
            lam = own_loop_gain(self.k_a, self.inverse_inertia(np.asarray(y0.q, float)),
                                self.dt)
            _warn_explicit("controller.k_a", lam, bool(np.max(d) > 0))
        e2_0 = np.broadcast_to(self._e2(y0, ref0), (batch, n)).copy()
        return PIDCompState(
            e2_0=e2_0,
            integral=np.zeros((batch, n)),
            history=np.zeros((batch, self.delay_samples + 1, n)),
            prev=np.zeros((batch, n)),
        )

    def step(self, state: PIDCompState, t: float, dt: float, y: Measurement, ref: np.ndarray):
        e2 = self._e2(y, ref)
        minv = self.inverse_inertia(y.q)
        d = member_delays(self.delay_s, self.dt)
        k_a = np.asarray(self.k_a)
        a2e2 = np.asarray(self.alpha2) * e2
        if self.discretisation == "implicit":
            return self._step_implicit(state, dt, e2, a2e2, minv, d, k_a)
        if np.ndim(d) == 0:
            u_tau = state.history[:, -1, :]
        else:  # each member's own u_{k-1-d_b}
            u_tau = state.history[np.arange(d.shape[0]), d, :]
        du = u_tau - state.history[:, 0, :]  # u_{k-1-d} - u_{k-1}
        comp = np.einsum("bij,bj->bi", minv, du)
        integral = state.integral + dt * (a2e2 + comp)
        u = k_a * (e2 + integral) - k_a * state.e2_0
        history = np.concatenate([u[:, None, :], state.history[:, :-1, :]], axis=1)
        return u, PIDCompState(e2_0=state.e2_0, integral=integral, history=history,
                               prev=state.prev)

    def _step_implicit(self, state, dt, e2, a2e2, minv, d, k_a):
        B, n = e2.shape
        # u_{k-d}: the history holds u_{k-1} ... u_{k-1-d}, so index d - 1; with d = 0 the
        # compensating integrand M^-1 (u_k - u_k) vanishes (weight w = 0).
        dd = np.broadcast_to(np.asarray(d), (B,))
        u_kd = state.history[np.arange(B), np.maximum(dd - 1, 0), :]
        w = (dd > 0).astype(float)[:, None]
        kvec = np.broadcast_to(k_a, (B, n))
        K = kvec[:, :, None] * minv * dt * w[:, :, None]  # k_a dt M^-1 (0 without delay)
        known = a2e2 + w * np.einsum("bij,bj->bi", minv, u_kd)  # integrand less -M^-1 u_k
        rhs = kvec * (e2 + state.integral + 0.5 * dt * (known + state.prev)) \
            - kvec * state.e2_0
        u = _solve(K, rhs)
        f_k = known - w * np.einsum("bij,bj->bi", minv, u)
        integral = state.integral + 0.5 * dt * (f_k + state.prev)
        history = np.concatenate([u[:, None, :], state.history[:, :-1, :]], axis=1)
        return u, PIDCompState(e2_0=state.e2_0, integral=integral, history=history, prev=f_k)


class PDCompState(NamedTuple):
    history: np.ndarray  # (B, d, n) commands u_{k-1}, ..., u_{k-d}


@dataclass(frozen=True, slots=True, kw_only=True)
class PDCompensated:
    """PD with delay compensation for an unknown inertia matrix, (5-37), (5-42).

    e2 = e1' + alpha e1 - B int_{t-tau}^t u(theta) dtheta                    (5-37)
    u  = k_b e2                                                              (5-42)

    B is a constant symmetric positive definite approximation of M^-1 (Remark 1 asks
    ||B - M^-1(q)||_inf < 1 / (2 m2)); a float is B times the identity (the scalar B of
    the knee, ch. 5.5.2). With ZOH commands the finite integral at t_k is exactly
    dt * (u_{k-1} + ... + u_{k-d}). With ``delay_s = 0`` or B = 0 this is the
    traditional PD u = k_b (e1' + alpha e1).

    Two options for stimulated muscle (ch. 5.5.2); their defaults leave (5-37), (5-42)
    exactly as printed (the robot):

    - ``bias`` u_0: a constant command added to (5-42), u = u_0 + k_b e2, as the knee's
      PD baseline has its resting voltage. The predictor integrates u - u_0: for the
      plant J q'' = f(q, q') + Omega u(t - tau), this is (5-37) for the input u - u_0,
      with the holding term Omega u_0 moved into f, where it nearly cancels gravity.
      Integrating the whole voltage instead would subtract B tau u_0 (about 2 rad/s for
      a 30 V holding voltage and the knee's 76 ms delay) from e2 at all times, a bias
      the PD must then hold with a steady-state error. The integral starts empty (the
      history starts at u_0), as it does for the robot (u_0 = 0).
    - ``u_min``, ``u_max``: the limits the stimulator clamps the command to (the 10 V
      lower limit of Fig. 5-10). The finite integral of (5-37) is over the input the
      plant receives, so the history is integrated clamped to these limits.

    ``discretisation="implicit"``: the finite integral by the trapezoid rule over
    (t_k - tau, t_k], dt (u_k/2 + u_{k-1} + ... + u_{k-d+1} + u_{k-d}/2), solved for u_k:
    (I + K/2) (u_k - u_0) = k_b (e2' - B dt S), K = k_b B dt, e2' the error without the
    predictor term and S the sum of the past terms. The u_k term is the command as
    computed (unclamped); the past terms are clamped as above.
    """

    k_b: float | np.ndarray  # command per rad/s, k_b = k_b1 + k_b2 + k_b3 (5-43)
    alpha: float | np.ndarray  # 1/s
    B: float | np.ndarray  # scalar, (n, n) or (B, n, n); rad/s^2 per command unit (~ M^-1)
    delay_s: float | np.ndarray  # s, the delay the predictor assumes; scalar or (B,)
    bias: float | np.ndarray = 0.0  # command unit, constant u_0 added to (5-42)
    u_min: float = -np.inf  # command unit, lower limit of the delivered input
    u_max: float = np.inf  # command unit, upper limit of the delivered input
    dt: float = 1e-3
    n_out: int = 2
    unit: str = "N m"
    needs_acceleration: bool = False
    discretisation: str = "explicit"  # or "implicit" (trapezoid, solved for u_k)

    def __post_init__(self):
        _check_form(self.discretisation)

    @property
    def delay_samples(self) -> int:
        """The longest assumed delay in samples (the history length)."""
        return int(np.max(member_delays(self.delay_s, self.dt)))

    def own_loop_gain(self) -> float:
        """lambda_max(k_b B dt): the explicit form's own loop is stable iff it is < 1."""
        return own_loop_gain(self.k_b, self._B(), self.dt)

    def _B(self) -> np.ndarray:
        B = np.asarray(self.B, dtype=float)
        return B * np.eye(self.n_out) if B.ndim == 0 else B

    def _mask(self):
        """(B, D, 1) weights of each member's own d_b most recent commands (or a scalar).

        Explicit: 1 on u_{k-1} ... u_{k-d_b}. Implicit (trapezoid): u_{k-d_b} has 1/2."""
        d = member_delays(self.delay_s, self.dt)
        if self.discretisation == "explicit" and np.ndim(d) == 0:
            return 1.0
        dd = np.atleast_1d(d)
        i = np.arange(int(dd.max()))[None, :]
        w = (i < dd[:, None]).astype(float)
        if self.discretisation == "implicit":
            w[i == dd[:, None] - 1] = 0.5
        return w[:, :, None]

    def _half_gain(self, batch: int) -> np.ndarray:
        """K/2 = k_b B dt / 2 per member (B, n, n), zero where the assumed delay is 0."""
        d = np.broadcast_to(np.asarray(member_delays(self.delay_s, self.dt)), (batch,))
        kb = np.broadcast_to(np.asarray(self.k_b, dtype=float), (batch, self.n_out))
        B = self._B()
        K = kb[:, :, None] * (B if B.ndim == 3 else B[None]) * self.dt
        return 0.5 * K * (d > 0)[:, None, None]

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray) -> PDCompState:
        d = member_delays(self.delay_s, self.dt)
        _check_batch(d, batch)
        B = self._B()
        if B.ndim == 3 and B.shape[0] != batch:
            raise ConfigError("controller.B", f"one B per batch member needs shape "
                              f"({batch}, {self.n_out}, {self.n_out}) (got {B.shape})")
        if self.discretisation == "explicit":
            _warn_explicit("controller.k_b", self.own_loop_gain(), bool(np.max(d) > 0))
        # The finite integral starts empty: the history holds u_0 (zero deviation).
        shape = (batch, self.delay_samples, self.n_out)
        u0 = np.asarray(self.bias, dtype=float)
        u0 = u0.reshape(-1, 1, 1) if u0.ndim == 2 else u0
        return PDCompState(history=np.broadcast_to(u0, shape).astype(float))

    def predictor_term(self, state: PDCompState) -> np.ndarray:
        """B int_{t-tau}^t (u - u_0), the delay-compensating part of e2 (Fig. 5-2), (B, n).

        u is the delivered input: the stored commands clamped to [u_min, u_max].
        """
        u0 = np.asarray(self.bias, dtype=float)
        u0 = u0[:, :, None] if u0.ndim == 2 else u0  # a (B, 1) bias is one per member
        dev = np.clip(state.history, self.u_min, self.u_max) - u0
        ez = self.dt * (dev * self._mask()).sum(axis=1)
        B = self._B()
        return np.einsum("bij,bj->bi", B, ez) if B.ndim == 3 else ez @ B.T

    def step(self, state: PDCompState, t: float, dt: float, y: Measurement, ref: np.ndarray):
        e1 = ref[0] - y.q
        e2 = (ref[1] - y.dq) + np.asarray(self.alpha) * e1 - self.predictor_term(state)
        v = np.broadcast_to(np.asarray(self.k_b) * e2, e1.shape).astype(float)
        if self.discretisation == "implicit":  # the u_k/2 term moved to the left side
            n = e1.shape[1]
            A = np.eye(n) + self._half_gain(e1.shape[0])
            v = np.linalg.solve(A, v[:, :, None])[:, :, 0]
        u = np.broadcast_to(np.asarray(self.bias) + v, e1.shape).astype(float)
        history = np.concatenate([u[:, None, :], state.history[:, :-1, :]], axis=1)
        history = history[:, : self.delay_samples, :]
        return u, PDCompState(history=history)
