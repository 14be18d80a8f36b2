"""Predictor-based controllers for input-delayed Euler-Lagrange systems, ch. 5.

Both controllers compensate a known constant input delay tau with a finite integral of
their own past commands. That history lives in the controller state (a ring of the last
``input_delay_samples`` commands); the delay the controller *assumes* (``delay_s``) is its own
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
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nmes.controllers.base import LawController, Measurement
from nmes.engine.layout import rows, stack_rows
from nmes.errors import ConfigError
from nmes.units import whole_samples

FORMS = ("explicit", "implicit")


class ExplicitSumUnstable(UserWarning):
    """The explicit past-input sum's own loop has a root on or outside the unit circle."""


def _check_form(form: str) -> None:
    if form not in FORMS:
        raise ConfigError("controller.discretisation", f"must be one of {', '.join(FORMS)} "
                          f"(got {form!r})")


def _check_nonempty(ctrl, names) -> None:
    """Gains read at init (the own-loop check) before ``gains`` shapes them: an empty
    list is refused here, in words (numpy's broadcasting error before)."""
    for k in names:
        if np.size(getattr(ctrl, k)) == 0:
            raise ConfigError(f"controller.{k}", "must be a number, one per channel or one "
                              "per subject (got an empty list)")


def check_B(B, n: int) -> None:
    """B of (5-37): a number, an (n, n) matrix or one (n, n) matrix per member, finite."""
    try:
        a = np.asarray(B, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is None or not (a.ndim == 0 or a.shape[-2:] == (n, n) and a.ndim in (2, 3)):
        got = "rows of unequal length" if a is None else f"shape {a.shape}"
        raise ConfigError("controller.B", f"must be a number, a {n} x {n} matrix (the plant "
                          f"has {n} input{'s' if n > 1 else ''}) or one per member (B, {n}, "
                          f"{n}); got {got}")
    if not np.all(np.isfinite(a)):
        raise ConfigError("controller.B", "must be finite")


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
    with np.errstate(over="ignore", invalid="ignore"):
        K = kk[:, :, None] * X * dt
    if not np.all(np.isfinite(K)):  # a gain or inertia near the float range: no eigvals
        return np.inf
    return float(np.max(np.abs(np.linalg.eigvals(K))))


def _warn_explicit(field: str, lam: float, delayed: bool) -> None:
    if delayed and lam >= 1.0:
        warnings.warn(f"{field}: lambda_max = {lam:.3g} >= 1, the explicit past-input sum "
                      "is unstable in its own loop; lower the gain or set "
                      "controller.discretisation = \"implicit\"", ExplicitSumUnstable,
                      stacklevel=3)


def member_delays(delay_s, dt: float) -> np.ndarray | int:
    """d = round(tau / dt) of the assumed delay: an int for one, an int array for one per
    member."""
    try:
        return whole_samples(delay_s, dt, "controller.delay_s")
    except ValueError as exc:
        raise ConfigError("", str(exc)) from None


def _check_batch(d, batch: int):
    if np.ndim(d) == 1 and d.shape[0] != batch:
        raise ConfigError("controller.delay_s", f"one assumed delay per batch member needs "
                          f"shape ({batch},) (got {d.shape})")


__inline__ = ("known_inverse_inertia", "solve_small")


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


def solve_small(a00, a01, a10, a11, r0, r1, m):
    """x with A x = r for the m x m (m = 1 or 2) matrix A = [[a00, a01], [a10, a11]]."""
    if m == 1:
        return r0 / a00, 0.0
    det = a00 * a11 - a01 * a10
    return (a11 * r0 - a01 * r1) / det, (a00 * r1 - a10 * r0) / det


# PID + compensator: gain rows k_a, alpha1, alpha2 (m each), the known inertia (3 rows),
# the member's assumed delay d, the history length L = D + 1 and the form (1: implicit);
# state rows e2(0) (m), the integral (m), the history ring of the last L commands (slot s
# in rows s m + c), the ring slot of u_{k-1} (1 row) and the integrand at t_{k-1} (m,
# implicit form). A ring, not a shift register: a command is written once, not moved
# d times (measured: the 100 ms robot trial ran at about 890 x real time with the shift,
# 1,270 x with the ring).
def pid_comp_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """(5-5), (5-8): u_k = k_a (e2 + I_k) - k_a e2(0). Explicit (the printed sum):
    I_k = I_{k-1} + dt (alpha2 e2 + M^-1(q) (u_{k-1-d} - u_{k-1})). Implicit: the
    trapezoid rule with the integrand alpha2 e2 + M^-1 (u_{k-d} - u_k) at t_k, solved
    for u_k: (I + k_a dt/2 M^-1) u_k = k_a (e2 + I_{k-1} + dt/2 (alpha2 e2 + M^-1 u_{k-d}
    + f_{k-1})) - k_a e2(0)."""
    m = U.shape[0]
    gi = 3 * m
    gd = gi + 3
    L = int(G[gd + 1, b0])  # history rows per channel: D + 1
    implicit = G[gd + 2, b0] != 0.0
    SI = m
    SH = 2 * m
    SHEAD = SH + L * m
    SP = SHEAD + 1
    for i in range(n):
        b = b0 + i
        d = int(G[gd, b])
        hd = int(S[SHEAD, b])  # slot of u_{k-1}; u_{k-1-j} is in slot (hd - j) mod L
        sd = hd - d
        sd = sd + L if sd < 0 else sd  # slot of u_{k-1-d}
        a00, a01, a10, a11 = known_inverse_inertia(Y[0, b], Y[m - 1, b], G, b, gi, m)
        for c in range(m):
            e1 = ref[c] - Y[c, b]
            scr[c, i] = (ref[m + c] - Y[m + c, b]) + G[m + c, b] * e1  # e2 (5-5)
        if not implicit:
            du0 = S[SH + sd * m, b] - S[SH + hd * m, b]  # u_{k-1-d} - u_{k-1}
            du1 = S[SH + sd * m + m - 1, b] - S[SH + hd * m + m - 1, b]
            for c in range(m):
                comp = (a00 * du0 + a01 * du1 if c == 0 else a10 * du0 + a11 * du1) if m == 2 \
                    else a00 * du0
                integral = S[SI + c, b] + dt * (G[2 * m + c, b] * scr[c, i] + comp)
                S[SI + c, b] = integral
                k_a = G[c, b]
                scr[m + c, i] = k_a * (scr[c, i] + integral) - k_a * S[c, b]  # (5-8)
        else:
            w = 1.0 if d > 0 else 0.0
            jd = hd - (d - 1 if d > 0 else 0)
            jd = jd + L if jd < 0 else jd  # slot of u_{k-d}
            v0 = S[SH + jd * m, b]
            v1 = S[SH + jd * m + m - 1, b]
            for c in range(m):
                mv = (a00 * v0 + a01 * v1 if c == 0 else a10 * v0 + a11 * v1) if m == 2 \
                    else a00 * v0
                known = G[2 * m + c, b] * scr[c, i] + w * mv
                scr[2 * m + c, i] = known
                k_a = G[c, b]
                scr[3 * m + c, i] = (k_a * (scr[c, i] + S[SI + c, b]
                                            + 0.5 * dt * (known + S[SP + c, b]))
                                     - k_a * S[c, b])
            h0 = 0.5 * dt * w * G[0, b]
            h1 = 0.5 * dt * w * G[m - 1, b]
            x0, x1 = solve_small(1.0 + h0 * a00, h0 * a01, h1 * a10, 1.0 + h1 * a11,
                                 scr[3 * m, i], scr[4 * m - 1, i], m)
            for c in range(m):
                u = x0 if c == 0 else x1
                mu = (a00 * x0 + a01 * x1 if c == 0 else a10 * x0 + a11 * x1) if m == 2 \
                    else a00 * x0
                f_k = scr[2 * m + c, i] - w * mu
                S[SI + c, b] = S[SI + c, b] + 0.5 * dt * (f_k + S[SP + c, b])
                S[SP + c, b] = f_k
                scr[m + c, i] = u
        ns = hd + 1
        ns = 0 if ns == L else ns  # u_k overwrites the oldest command, u_{k-1-D}
        S[SHEAD, b] = float(ns)
        for c in range(m):
            S[SH + ns * m + c, b] = scr[m + c, i]
            U[c, b] = scr[m + c, i]


@dataclass(frozen=True, slots=True, kw_only=True)
class _Compensated(LawController):
    """What the two delay-compensating controllers share: two links in N m by default,
    the discretisation of the past-input integral and the assumed delay ``delay_s``."""

    n_out: int = 2
    unit: str = "N m"
    discretisation: str = "explicit"  # or "implicit" (trapezoid, solved for u_k)

    @property
    def assumed_delay_samples(self) -> int:
        """The longest assumed delay in samples (the PD's history length; the PID's is
        this + 1)."""
        return int(np.max(member_delays(self.delay_s, self.dt)))


class PIDCompState(NamedTuple):
    e2_0: np.ndarray  # (B, n) e2 at the first sample, rad/s
    integral: np.ndarray  # (B, n) int_0^t [alpha2 e2 + M^-1 (u_tau - u)] dtheta
    history: np.ndarray  # (B, D+1, n) the last D + 1 commands, a ring (see ``head``)
    head: np.ndarray  # (B,) the ring slot of u_{k-1}; u_{k-1-j} is at (head - j) mod (D+1)
    prev: np.ndarray  # (B, n) integrand at t_{k-1} (used by the implicit form)


@dataclass(frozen=True, slots=True, kw_only=True)
class PIDCompensated(_Compensated):
    """PID with delay compensation for a known inertia matrix, (5-5), (5-6), (5-8).

    e2 = e1' + alpha1 e1                                                     (5-5)
    u  = k_a (e2 + int_0^t alpha2 e2 + M^-1(q) (u(theta - tau) - u(theta)) dtheta)
         - k_a e2(0)                                                         (5-8)

    The auxiliary signal r of (5-6) is not computed (it needs q''); its integral is,
    since r = e2' + alpha2 e2 + M^-1 (u_tau - u). ``inertia`` gives the known M(q).
    Discretisation: the integral is advanced over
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
    # The known inertia: (p1, p2, p3) of the two-link M(q) of (5-1), kg m^2 (an object
    # with those attributes, e.g. TwoLinkParams), or for one joint the constant M.
    inertia: object
    law = staticmethod(pid_comp_law)

    def __post_init__(self):
        _check_form(self.discretisation)
        _check_nonempty(self, ("k_a", "alpha1", "alpha2"))

    @property
    def scratch_rows(self) -> int:
        return 4 * self.n_out

    def _inertia_rows(self, batch: int) -> np.ndarray:
        if self.n_out == 1:
            return stack_rows(rows(self.inertia, batch, 1, "controller.inertia"),
                              np.zeros((2, batch)))
        return stack_rows(*(rows(getattr(self.inertia, k), batch, 1, f"controller.{k}")
                            for k in ("p1", "p2", "p3")))

    def gains(self, batch: int) -> np.ndarray:
        d = member_delays(self.delay_s, self.dt)
        return stack_rows(self.field_rows(("k_a", "alpha1", "alpha2"), batch),
                          self._inertia_rows(batch),
                          _member_rows(d, batch),
                          np.full((1, batch), float(self.assumed_delay_samples + 1)),
                          np.full((1, batch), float(self.discretisation == "implicit")))

    def inverse_inertia(self, q: np.ndarray) -> np.ndarray:
        """The known M^-1(q), (B, n, n), for the analysis of the gain conditions."""
        B = q.shape[0]
        G = self._inertia_rows(B)
        out = np.empty((B, self.n_out, self.n_out))
        for b in range(B):
            a = known_inverse_inertia(q[b, 0], q[b, -1], G, b, 0, self.n_out)
            out[b] = np.asarray(a[: self.n_out ** 2]).reshape(self.n_out, self.n_out)
        return out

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
            history=np.zeros((batch, self.assumed_delay_samples + 1, n)),
            head=np.zeros(batch),
            prev=np.zeros((batch, n)),
        )


# PD + compensator: gain rows k_b (m), alpha (m), B (m m, row-major), bias u_0 (m), the
# member's assumed delay d, u_min, u_max, the history length D and the form (1:
# implicit); state rows the history ring of the last D commands (slot s in rows s m + c),
# the ring slot of u_{k-1} (1 row) and the running sums of the member's window (m rows).
def pd_comp_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """(5-37), (5-42) with the bias and the delivered-input clamp of :class:`PDCompensated`:
    e2 = e1' + alpha e1 - B dt sum_{j<d} w_j (clip(u_{k-1-j}) - u_0), u = u_0 + k_b e2;
    w_j = 1 (explicit), or the trapezoid weights with u_k moved to the left side and
    solved for (implicit): (I + k_b B dt / 2)(u - u_0) = k_b e2.

    The sum over the window is kept as a running sum (the command entering added, the
    one leaving subtracted), summed afresh from the ring, newest first as written above,
    at every tick k = t / dt that is a multiple of d, so its rounding never builds up
    over more than d updates (in the real-time loop t is the measured time: about every
    d ticks): O(1) per tick instead of O(d) (the 200 ms robot trial: d = 200 per
    channel).

    Each subject reads the ring at its own slot (a gather) and writes it at its own (a
    scatter, which AVX2 lacks), so those run in scalar loops of their own, before and
    after the arithmetic, whose loops over the subjects (channels outside, rows as 1-D
    views, the subject index unsigned) vectorise. Scratch rows: the commands (m), dt
    times the window sums (m), the oldest commands of the windows (m), the predictor
    term of one channel (1).
    """
    m = U.shape[0]
    gB = 2 * m
    g0 = gB + m * m
    gd = g0 + m
    D = int(G[gd + 3, b0])
    implicit = G[gd + 4, b0] != 0.0
    SHEAD = D * m
    SSUM = SHEAD + 1
    R_EZ, R_OLD, R_PRED = m, 2 * m, 3 * m
    k = int(t / dt + 0.5)
    if D > 0:  # u_{k-d} of each channel: the ring's slot (hd - (d - 1)) mod D
        for i in range(n):
            b = b0 + i
            so = int(S[SHEAD, b]) - (int(G[gd, b]) - 1)
            so = so + D if so < 0 else so
            for c in range(m):
                scr[R_OLD + c, i] = S[so * m + c, b]
    dd, lo_r, hi_r = G[gd], G[gd + 1], G[gd + 2]  # the member's d and the input's limits
    for c in range(m):
        ssum, u0, old, ezr = S[SSUM + c], G[g0 + c], scr[R_OLD + c], scr[R_EZ + c]
        for i in range(n):
            b = np.uint64(b0 + i)
            ez = ssum[b]
            if implicit and dd[b] > 0.0:  # u_{k-d}'s trapezoid weight is 1/2
                u = old[i]
                u = lo_r[b] if u < lo_r[b] else (hi_r[b] if u > hi_r[b] else u)
                ez -= 0.5 * (u - u0[b])
            ezr[i] = dt * ez
    pred = scr[R_PRED]
    for c in range(m):
        for i in range(n):
            pred[i] = 0.0
        for kk in range(m):
            bck, ezk = G[gB + c * m + kk], scr[R_EZ + kk]
            for i in range(n):
                pred[i] += bck[np.uint64(b0 + i)] * ezk[i]
        q, dq, kb, al, cmd = Y[c], Y[m + c], G[c], G[m + c], scr[c]
        for i in range(n):
            b = np.uint64(b0 + i)
            e1 = ref[c] - q[b]
            e2 = ((ref[m + c] - dq[b]) + al[b] * e1) - pred[i]  # (5-37)
            cmd[i] = kb[b] * e2  # k_b e2 (5-42)
    if implicit:
        c0, c1, kb0, kb1 = scr[0], scr[m - 1], G[0], G[m - 1]
        a00, a01, a10, a11 = G[gB], G[gB + 1], G[gB + m * m - 2], G[gB + m * m - 1]
        for i in range(n):
            b = np.uint64(b0 + i)
            if dd[b] > 0.0:
                h0 = 0.5 * dt * kb0[b]
                h1 = 0.5 * dt * kb1[b]
                x0, x1 = solve_small(1.0 + h0 * a00[b], h0 * a01[b], h1 * a10[b],
                                     1.0 + h1 * a11[b], c0[i], c1[i], m)
                c0[i] = x0
                if m == 2:
                    c1[i] = x1
    for c in range(m):
        cmd, u0, ur = scr[c], G[g0 + c], U[c]
        for i in range(n):
            b = np.uint64(b0 + i)
            v = u0[b] + cmd[i]  # u_0 + ...
            cmd[i] = v
            ur[b] = v
    if D > 0:
        for c in range(m):  # u_k enters the window, u_{k-d} leaves it
            ssum, u0, cmd, old = S[SSUM + c], G[g0 + c], scr[c], scr[R_OLD + c]
            for i in range(n):
                b = np.uint64(b0 + i)
                if dd[b] > 0.0:
                    lo, hi = lo_r[b], hi_r[b]
                    un = cmd[i]
                    un = lo if un < lo else (hi if un > hi else un)
                    uo = old[i]
                    uo = lo if uo < lo else (hi if uo > hi else uo)
                    ssum[b] += (un - u0[b]) - (uo - u0[b])
        head = S[SHEAD]
        for i in range(n):
            b = np.uint64(b0 + i)
            ns = int(head[b]) + 1
            head[b] = float(0 if ns == D else ns)  # u_k overwrites the oldest, u_{k-D}
        for i in range(n):
            b = b0 + i
            ns = int(S[SHEAD, b])
            for c in range(m):
                S[ns * m + c, b] = scr[c, i]
            d = int(G[gd, b])
            if d > 0 and k % d == 0:
                lo = G[gd + 1, b]
                hi = G[gd + 2, b]
                for c in range(m):
                    ez = 0.0
                    for j in range(d):
                        sj = ns - j
                        sj = sj + D if sj < 0 else sj
                        u = S[sj * m + c, b]
                        u = lo if u < lo else (hi if u > hi else u)
                        ez += u - G[g0 + c, b]
                    S[SSUM + c, b] = ez


class PDCompState(NamedTuple):
    history: np.ndarray  # (B, D, n) the last D commands, a ring (see ``head``)
    head: np.ndarray  # (B,) the ring slot of u_{k-1}; u_{k-1-j} is at (head - j) mod D
    window_sum: np.ndarray  # (B, n) sum over the member's d newest of (clip(u) - u_0)


@dataclass(frozen=True, slots=True, kw_only=True)
class PDCompensated(_Compensated):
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
    law = staticmethod(pd_comp_law)

    def __post_init__(self):
        _check_form(self.discretisation)
        _check_nonempty(self, ("k_b", "alpha"))
        check_B(self.B, self.n_out)

    def own_loop_gain(self) -> float:
        """lambda_max(k_b B dt): the explicit form's own loop is stable iff it is < 1."""
        return own_loop_gain(self.k_b, self._B(), self.dt)

    @property
    def scratch_rows(self) -> int:
        return 3 * self.n_out + 1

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
                          np.full((1, batch), float(self.assumed_delay_samples)),
                          np.full((1, batch), float(self.discretisation == "implicit")))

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

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray) -> PDCompState:
        d = member_delays(self.delay_s, self.dt)
        _check_batch(d, batch)
        B = self._B()
        if B.ndim == 3 and B.shape[0] != batch:
            raise ConfigError("controller.B", f"one B per batch member needs shape "
                              f"({batch}, {self.n_out}, {self.n_out}) (got {B.shape})")
        if self.discretisation == "explicit":
            _warn_explicit("controller.k_b", self.own_loop_gain(), bool(np.max(d) > 0))
        # The finite integral starts empty: the history holds u_0 (zero deviation, unless
        # u_0 lies outside the delivered-input limits).
        shape = (batch, self.assumed_delay_samples, self.n_out)
        u0 = np.asarray(self.bias, dtype=float)
        u0 = u0.reshape(-1, 1, 1) if u0.ndim == 2 else u0
        history = np.broadcast_to(u0, shape).astype(float)
        dev = np.broadcast_to(np.clip(u0, self.u_min, self.u_max) - u0, shape)
        dd = np.broadcast_to(np.asarray(d, dtype=float).reshape(-1), (batch,))
        return PDCompState(history=history, head=np.zeros(batch),
                           window_sum=dev[:, 0, :] * dd[:, None] if shape[1] else
                           np.zeros((batch, self.n_out)))

    def newest_first(self, state: PDCompState) -> np.ndarray:
        """The history as ``(B, D, n)`` commands u_{k-1}, ..., u_{k-D} (unrolled ring)."""
        D = state.history.shape[1]
        j = (np.asarray(state.head, dtype=int)[:, None] - np.arange(D)[None, :]) % max(D, 1)
        return np.take_along_axis(state.history, j[:, :, None], axis=1)

    def predictor_term(self, state: PDCompState) -> np.ndarray:
        """B int_{t-tau}^t (u - u_0), the delay-compensating part of e2 (Fig. 5-2), (B, n).

        u is the delivered input: the stored commands clamped to [u_min, u_max].
        """
        u0 = np.asarray(self.bias, dtype=float)
        u0 = u0[:, :, None] if u0.ndim == 2 else u0  # a (B, 1) bias is one per member
        dev = np.clip(self.newest_first(state), self.u_min, self.u_max) - u0
        ez = self.dt * (dev * self._mask()).sum(axis=1)
        B = self._B()
        return np.einsum("bij,bj->bi", B, ez) if B.ndim == 3 else ez @ B.T
