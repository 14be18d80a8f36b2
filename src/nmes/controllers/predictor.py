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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nmes.controllers.base import Measurement, law_step, no_features
from nmes.engine.layout import rows, stack_rows
from nmes.errors import ConfigError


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


__inline__ = ("known_inverse_inertia",)


def _member_rows(d, batch: int) -> np.ndarray:
    """Each member's assumed delay in samples as one float row (1, B)."""
    return np.broadcast_to(np.asarray(d, dtype=float).reshape(-1), (batch,))[None, :].copy()


def known_inverse_inertia(q1, q2, G, b, g0, m):
    """Entries (a, b, c, d) of the known M^-1(q) row-major for subject b: the two-link
    M(q) of (5-1) from the rows g0.. (p1, p2, p3), or 1 / M for one joint."""
    if m == 1:
        return 1.0 / G[g0, b], 0.0, 0.0, 0.0
    c2 = np.cos(q2)
    m11 = G[g0, b] + 2.0 * G[g0 + 2, b] * c2
    m12 = G[g0 + 1, b] + G[g0 + 2, b] * c2
    m22 = G[g0 + 1, b]
    det = m11 * m22 - m12 * m12
    return m22 / det, -m12 / det, -m12 / det, m11 / det


# PID + compensator: gain rows k_a, alpha1, alpha2 (m each), the known inertia (3 rows),
# the member's assumed delay d and the history length D + 1; state rows e2(0) (m),
# integral (m), history u_{k-1}, ..., u_{k-1-D} ((D + 1) m, row j m + c).
def pid_comp_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """(5-5), (5-8): u_k = k_a (e2 + I_k) - k_a e2(0) with
    I_k = I_{k-1} + dt (alpha2 e2 + M^-1(q) (u_{k-1-d} - u_{k-1}))."""
    m = U.shape[0]
    gi = 3 * m
    gd = gi + 3
    L = int(G[gd + 1, b0])  # history rows per channel: D + 1
    SI = m
    SH = 2 * m
    for i in range(n):
        b = b0 + i
        d = int(G[gd, b])
        a00, a01, a10, a11 = known_inverse_inertia(Y[0, b], Y[m - 1, b], G, b, gi, m)
        du0 = S[SH + d * m, b] - S[SH, b]
        du1 = S[SH + d * m + m - 1, b] - S[SH + m - 1, b]
        for c in range(m):
            e1 = ref[c] - Y[c, b]
            e2 = (ref[m + c] - Y[m + c, b]) + G[m + c, b] * e1  # (5-5)
            comp = a00 * du0 + a01 * du1 if c == 0 else a10 * du0 + a11 * du1
            if m == 1:
                comp = a00 * du0
            integral = S[SI + c, b] + dt * (G[2 * m + c, b] * e2 + comp)
            S[SI + c, b] = integral
            k_a = G[c, b]
            scr[c, i] = k_a * (e2 + integral) - k_a * S[c, b]  # (5-8)
        for j in range(L - 1, 0, -1):
            for c in range(m):
                S[SH + j * m + c, b] = S[SH + (j - 1) * m + c, b]
        for c in range(m):
            S[SH + c, b] = scr[c, i]
            U[c, b] = scr[c, i]


class PIDCompState(NamedTuple):
    e2_0: np.ndarray  # (B, n) e2 at the first sample, rad/s
    integral: np.ndarray  # (B, n) int_0^t [alpha2 e2 + M^-1 (u_tau - u)] dtheta
    history: np.ndarray  # (B, d+1, n) commands u_{k-1}, ..., u_{k-1-d}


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
    u_{k-1-d}. With ``delay_s = 0`` this is exactly the traditional PID of
    :func:`nmes.controllers.baseline.pid_like_compensated` (up to its constant).
    """

    k_a: float | np.ndarray  # N m s/rad (command per e2), k_a = k_a1 + k_a2 + 1 (5-9)
    alpha1: float | np.ndarray  # 1/s, (5-5)
    alpha2: float | np.ndarray  # 1/s, (5-6)
    delay_s: float | np.ndarray  # s, the delay the predictor assumes (not the plant's)
    # The known inertia: (p1, p2, p3) of the two-link M(q) of (5-1), kg m^2 (an object
    # with those attributes, e.g. TwoLinkParams), or for one joint the constant M.
    inertia: object
    dt: float = 1e-3  # s
    n_out: int = 2
    unit: str = "N m"
    needs_acceleration: bool = False
    scratch_rows = 2
    law = staticmethod(pid_comp_law)
    features = staticmethod(no_features)

    def _inertia_rows(self, batch: int) -> np.ndarray:
        if self.n_out == 1:
            return stack_rows(rows(self.inertia, batch, 1, "controller.inertia"),
                              np.zeros((2, batch)))
        return stack_rows(*(rows(getattr(self.inertia, k), batch, 1, f"controller.{k}")
                            for k in ("p1", "p2", "p3")))

    def gains(self, batch: int) -> np.ndarray:
        m = self.n_out
        d = member_delays(self.delay_s, self.dt)
        return stack_rows(*(rows(getattr(self, k), batch, m, f"controller.{k}")
                            for k in ("k_a", "alpha1", "alpha2")), self._inertia_rows(batch),
                          _member_rows(d, batch), np.full((1, batch),
                                                          float(self.delay_samples + 1)))

    def inverse_inertia(self, q: np.ndarray) -> np.ndarray:
        """The known M^-1(q), (B, n, n), for the analysis of the gain conditions."""
        B = q.shape[0]
        G = self._inertia_rows(B)
        out = np.empty((B, self.n_out, self.n_out))
        for b in range(B):
            a = known_inverse_inertia(q[b, 0], q[b, -1], G, b, 0, self.n_out)
            out[b] = np.asarray(a[: self.n_out ** 2]).reshape(self.n_out, self.n_out)
        return out

    @property
    def delay_samples(self) -> int:
        """The longest assumed delay in samples (the history length is this + 1)."""
        return int(np.max(member_delays(self.delay_s, self.dt)))

    def _e2(self, y: Measurement, ref: np.ndarray):
        e1 = ref[0] - y.q
        return (ref[1] - y.dq) + np.asarray(self.alpha1) * e1

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray) -> PIDCompState:
        n = self.n_out
        _check_batch(member_delays(self.delay_s, self.dt), batch)
        e2_0 = np.broadcast_to(self._e2(y0, ref0), (batch, n)).copy()
        return PIDCompState(
            e2_0=e2_0,
            integral=np.zeros((batch, n)),
            history=np.zeros((batch, self.delay_samples + 1, n)),
        )

    def step(self, state: PIDCompState, t: float, dt: float, y: Measurement, ref: np.ndarray):
        return law_step(self, state, t, dt, y, ref)


# PD + compensator: gain rows k_b (m), alpha (m), B (m m, row-major), bias u_0 (m), the
# member's assumed delay d, u_min, u_max, the history length D; state rows the history
# u_{k-1}, ..., u_{k-D} (D m, row j m + c).
def pd_comp_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """(5-37), (5-42) with the bias and the delivered-input clamp of :class:`PDCompensated`:
    e2 = e1' + alpha e1 - B dt sum_{j<d} (clip(u_{k-1-j}) - u_0), u = u_0 + k_b e2."""
    m = U.shape[0]
    gB = 2 * m
    g0 = gB + m * m
    gd = g0 + m
    D = int(G[gd + 3, b0])
    for i in range(n):
        b = b0 + i
        d = int(G[gd, b])
        lo = G[gd + 1, b]
        hi = G[gd + 2, b]
        for c in range(m):
            ez = 0.0
            for j in range(d):
                u = S[j * m + c, b]
                u = lo if u < lo else (hi if u > hi else u)
                ez += u - G[g0 + c, b]
            scr[m + c, i] = dt * ez
        for c in range(m):
            pred = 0.0
            for k in range(m):
                pred += G[gB + c * m + k, b] * scr[m + k, i]
            e1 = ref[c] - Y[c, b]
            e2 = ((ref[m + c] - Y[m + c, b]) + G[m + c, b] * e1) - pred  # (5-37)
            scr[c, i] = G[g0 + c, b] + G[c, b] * e2  # (5-42) with the bias u_0
        for j in range(D - 1, 0, -1):
            for c in range(m):
                S[j * m + c, b] = S[(j - 1) * m + c, b]
        for c in range(m):
            if D > 0:
                S[c, b] = scr[c, i]
            U[c, b] = scr[c, i]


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
    law = staticmethod(pd_comp_law)
    features = staticmethod(no_features)

    @property
    def scratch_rows(self) -> int:
        return 2 * self.n_out

    def gains(self, batch: int) -> np.ndarray:
        m = self.n_out
        B = self._B()
        Bm = (np.broadcast_to(B.reshape(-1, m * m), (batch, m * m)).T if B.ndim == 3
              else np.repeat(B.reshape(m * m, 1), batch, axis=1))
        d = member_delays(self.delay_s, self.dt)
        return stack_rows(rows(self.k_b, batch, m, "controller.k_b"),
                          rows(self.alpha, batch, m, "controller.alpha"), Bm,
                          rows(self.bias, batch, m, "controller.bias"), _member_rows(d, batch),
                          np.full((1, batch), float(self.u_min)),
                          np.full((1, batch), float(self.u_max)),
                          np.full((1, batch), float(self.delay_samples)))

    @property
    def delay_samples(self) -> int:
        """The longest assumed delay in samples (the history length)."""
        return int(np.max(member_delays(self.delay_s, self.dt)))

    def _B(self) -> np.ndarray:
        B = np.asarray(self.B, dtype=float)
        return B * np.eye(self.n_out) if B.ndim == 0 else B

    def _mask(self):
        """(B, D, 1) weights selecting each member's own d_b most recent commands, or 1."""
        d = member_delays(self.delay_s, self.dt)
        if np.ndim(d) == 0:
            return 1.0
        return (np.arange(int(d.max()))[None, :] < d[:, None])[:, :, None].astype(float)

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray) -> PDCompState:
        _check_batch(member_delays(self.delay_s, self.dt), batch)
        B = self._B()
        if B.ndim == 3 and B.shape[0] != batch:
            raise ConfigError("controller.B", f"one B per batch member needs shape "
                              f"({batch}, {self.n_out}, {self.n_out}) (got {B.shape})")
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
        return law_step(self, state, t, dt, y, ref)
