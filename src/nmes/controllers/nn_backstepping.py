"""NN-based backstepping controller for the fatiguing muscle, ch. 4.

Model seen by the controller (best guesses w^, T_f^, T_r^ of the true w, T_f, T_r):

    2 x^'  = -w^ x^ + w^ sat[V]                                          (4-16)
    phi^'  = (phi_min - phi^) x^ / T_f^ + (1 - phi^)(1 - x^) / T_r^       (4-15)

Errors and control:

    e   = q_d - q                                    (4-8)
    r   = e' + alpha e                               (4-9)
    y   = [1, q, q', q_d'', e, r, x^]                (4-25)
    S^  = W^T sigma(U^T y)                           (4-29)
    x_d = phi^^-1 (S^ + k_s r)                       (4-28)  virtual control
    e_x = x^ - x_d                                   (4-33)
    V   = (V_max - V_min) (w^/2)^-1 (x_d' + w^/2 x^ + phi^ r - k e_x) + V_min   (4-41)
    W^' = proj(Gamma1 sigma^ r^T),  U^' = proj(Gamma2 y (sigma^'^T W^ r)^T)    (4-30)

x_d' is formed analytically from the rates of every signal in (4-28). It contains
r' = q_d'' - q'' + alpha e', so the controller needs the measured joint acceleration
(``needs_acceleration = True``): run it with a sensor that provides ``Measurement.ddq``
(in simulation, the plant's own q''; on hardware, a differentiating filter). This is the
dependence the dissertation names as the obstacle to experiments (ch. 4.6).

(4-41) inverts the linear part of the recruitment curve (4-6) and assumes the command
stays below V_max, as the text does; the command is not clipped here (limits belong to
the stimulation wrapper). V_min, V_max are the controller's estimates of (4-6).

Any gain may be a ``(B, 1)`` array (one setting per batch member; the projection bounds
W_B, U_B per member too), so a grid of gain settings runs in one simulation.

Discretisation: x^ and phi^ are advanced with the exact solution of their linear ODEs
over one sample with the command and x^ held, which keeps x^ in [0, 1] and phi^ in
[phi_min, 1] for any sample period. Weights are advanced with the projected Euler step of
:func:`nmes.controllers.nn.projected_step`; the command at t_k uses the weights and
estimates at t_k, then the state moves on to t_{k+1}.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nmes.controllers import nn
from nmes.controllers.base import LawController, Measurement
from nmes.engine.jit import flat_view, lone_column
from nmes.engine.layout import stack_rows

N_IN = 6  # y has 7 entries with the leading 1


NORMS_UNKNOWN = np.full((1, 2), np.nan)
NORMS_UNKNOWN.setflags(write=False)  # a shared default: nobody may fill it in


class NNBackState(NamedTuple):
    x_hat: np.ndarray  # (B, 1) estimated activation, in [0, 1]
    phi_hat: np.ndarray  # (B, 1) estimated fatigue, in [phi_min, 1]
    W: np.ndarray  # (B, N2+1, 1)
    U: np.ndarray  # (B, 7, N2)
    #: (B, 2) ||W||_F^2 and ||U||_F^2 as the last step summed them, so that the next
    #: sample's projection does not sum them again; NaN: sum afresh (set it so when W or
    #: U is replaced)
    norms: np.ndarray = NORMS_UNKNOWN


# Gain rows (one each): alpha, ks, k, gamma1, gamma2, W_B, U_B (per member), then
# w_hat, T_f_hat, T_r_hat, phi_min, V_min, V_max, N2. State rows: x^, phi^, W (N2 + 1),
# U (7 N2, row i N2 + j is U[i, j]), ||W||^2, ||U||^2. Scratch: sigma (N2), sigma' (N2),
# the projected W rate (N2 + 1), the projected U rate (7 N2), y and y' (7 each).
(G_ALPHA, G_KS, G_K, G_GAMMA1, G_GAMMA2, G_WB, G_UB, G_WHAT, G_TF, G_TR, G_PHIMIN, G_VMIN,
 G_VMAX, G_N2) = range(14)  # fmt: skip
S_XH, S_PH, S_W = range(3)


def _norm2(Sv, s0, size):
    """||theta||^2 of theta = Sv[s0: s0 + size] as four partial sums over j mod 4, added
    (p0 + p1) + (p2 + p3). Four chains of 18 dependent additions instead of one of 70
    for U: nn-backstepping-fatigue-6s 60.7-65.8 -> 56.2-56.5 ms (alternating runs). The
    order differs from a plain sum only in the last bits, and matters only where a bound
    acts (the decision n2 >= bound, the projection's scale)."""
    p0 = 0.0
    p1 = 0.0
    p2 = 0.0
    p3 = 0.0
    j = 0
    while j + 4 <= size:
        a = Sv[np.uint64(s0 + j)]
        b = Sv[np.uint64(s0 + j + 1)]
        c = Sv[np.uint64(s0 + j + 2)]
        d = Sv[np.uint64(s0 + j + 3)]
        p0 += a * a
        p1 += b * b
        p2 += c * c
        p3 += d * d
        j += 4
    if j < size:
        a = Sv[np.uint64(s0 + j)]
        p0 += a * a
    if j + 1 < size:
        b = Sv[np.uint64(s0 + j + 1)]
        p1 += b * b
    if j + 2 < size:
        c = Sv[np.uint64(s0 + j + 2)]
        p2 += c * c
    return (p0 + p1) + (p2 + p3)


def _project(Sv, s0, size, sv, r0, bound, n2):
    """proj of the rate in sv[r0: r0 + size] for theta = Sv[s0: s0 + size] with
    ||theta||^2 = n2, in place: the operator of :func:`nmes.controllers.nn.projection`
    (3-46), (3-47). ``Sv``, ``sv`` are one subject's state and scratch columns. Inside
    the ball (n2 < bound) the rate is left as it is, and theta^T rate is not summed."""
    # Unsigned indices: numba then emits no negative-index wrap-around test per access,
    # and these loops over the 70-odd weights compile tighter (NN backstepping's law:
    # 1.2 us -> 0.8 us per tick, measured).
    if n2 >= bound:
        inner = 0.0
        for j in range(size):
            inner += Sv[np.uint64(s0 + j)] * sv[np.uint64(r0 + j)]
        if inner > 0.0:
            corr = inner / (n2 if n2 > 0.0 else 1.0)
            for j in range(size):
                ju = np.uint64(r0 + j)
                sv[ju] = sv[ju] - corr * Sv[np.uint64(s0 + j)]


def _step_onto_ball(Sv, s0, size, sv, r0, bound, dt):
    """The rest of :func:`nmes.controllers.nn.projected_step` of theta = Sv[s0: s0 + size]
    once its rate in sv[r0:] has been projected (:func:`_project`; the law projects the
    rates first, for x_d'): the Euler step, then the pull-back onto the ball. Projecting
    again here would change nothing: proj is idempotent (theta^T proj(rate) = 0 where
    the bound is active). Returns ||theta||^2 of the new theta (:func:`_norm2`), so that
    the next sample need not sum it again (the same bits as summing afresh)."""
    for j in range(size):
        ju = np.uint64(s0 + j)
        Sv[ju] = Sv[ju] + dt * sv[np.uint64(r0 + j)]
    n2 = _norm2(Sv, s0, size)
    if n2 > bound:
        sc = np.sqrt(bound / (n2 if n2 > 0.0 else 1.0))
        for j in range(size):
            ju = np.uint64(s0 + j)
            Sv[ju] = Sv[ju] * sc
        n2 = _norm2(Sv, s0, size)
    return n2


def nn_backstepping_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """(4-8), (4-9), (4-15), (4-16), (4-25), (4-28)...(4-30), (4-41) for one joint.

    x_d' is formed analytically from the rates of every signal in (4-28); it depends on
    x^' (the last NN input) affinely, x_d' = a + (g / phi^) x^', and with (4-41) in the
    linear region of sat, x^' = x_d' + phi^ r - k e_x, so the pair is solved exactly:
    x^' = (a + phi^ r - k e_x) / (1 - g / phi^) (|1 - g / phi^| kept >= 1e-3).

    Each subject runs :func:`_subject` on its own state and scratch columns: views of the
    batch's rows, or, for a lone subject in columns of one, the rows themselves as
    unit-stride vectors (the same source compiled for both, the same numbers; the single
    run of nn-backstepping-fatigue-2s, 60 s, measured 102 -> 86-92 ms). The sums that
    form the command keep their order (they stay chains of dependent additions); the
    weight norms are summed in four partial sums (:func:`_norm2`). Measured and left:
    every loop over the hidden units innermost (84-92 -> 82-84 ms, but the kernel's
    first compile 12.6 -> 21.9 s; now only U^T y is, 12.3 -> 12.8 s), the same for the
    rate terms of x_d' and for Gamma2 y (sigma'^T W r)^T (no gain, 59.6-63.1 against
    59.8-60.3 ms), and eight interleaved partial sums in the projection (the trial
    78-81 against 82-89 ms; other numbers in the last bits).
    """
    if n == 1 and S.shape[1] == 1 and scr.shape[1] == 1:
        _subject(b0, ref, G, Y, U, lone_column(S), lone_column(scr), dt)
    else:
        # A batch: each subject's state column is copied into a unit-stride vector (the
        # block's scratch holds it after the subject's scratch rows: scr has at least two
        # columns of at least as many rows as S), run as a lone subject and copied back,
        # so the loops over the hidden units vectorise as in a single run (columns of
        # the batch's rows are B items apart).
        ns = S.shape[0]
        nsc = scr.shape[0]
        flat = flat_view(scr)
        if flat.shape[0] < nsc + ns:
            raise ValueError("nn_backstepping_law: a batch needs scratch of at least two "
                             "columns")
        sv = flat[:nsc]
        Sv = flat[nsc:nsc + ns]
        for i in range(n):
            b = b0 + i
            for r in range(ns):
                Sv[r] = S[r, b]
            _subject(b, ref, G, Y, U, Sv, sv, dt)
            for r in range(ns):
                S[r, b] = Sv[r]


def _subject(b, ref, G, Y, U, Sv, sv, dt):
    """:func:`nn_backstepping_law` for subject b, its state column ``Sv`` and scratch
    column ``sv``.

    The offsets into the columns depend on N2, read at run time, so LLVM cannot prove
    them non-negative and numba would test every access for a negative index; they are
    unsigned instead, as in :func:`_project` (the law alone, one subject: 436-461 ->
    372-379 ns per call, the same bits)."""
    N2 = int(G[G_N2, b])
    NI = N_IN + 1
    SU = S_W + N2 + 1
    RS, RD, RW, RU = 0, N2, 2 * N2, 3 * N2 + 1
    RY = RU + NI * N2
    RDY = RY + NI
    a = G[G_ALPHA, b]
    ks = G[G_KS, b]
    kk = G[G_K, b]
    e = ref[0] - Y[0, b]  # (4-8)
    de = ref[1] - Y[1, b]
    r = de + a * e  # (4-9)
    dr = (ref[2] - Y[2, b]) + a * de
    xh = Sv[S_XH]
    ph = Sv[S_PH]
    sv[np.uint64(RY)] = 1.0  # y of (4-25) and its rate
    sv[np.uint64(RY + 1)] = Y[0, b]
    sv[np.uint64(RY + 2)] = Y[1, b]
    sv[np.uint64(RY + 3)] = ref[2]
    sv[np.uint64(RY + 4)] = e
    sv[np.uint64(RY + 5)] = r
    sv[np.uint64(RY + 6)] = xh
    sv[np.uint64(RDY)] = 0.0
    sv[np.uint64(RDY + 1)] = Y[1, b]
    sv[np.uint64(RDY + 2)] = Y[2, b]
    sv[np.uint64(RDY + 3)] = ref[3]
    sv[np.uint64(RDY + 4)] = de
    sv[np.uint64(RDY + 5)] = dr
    sv[np.uint64(RDY + 6)] = 0.0  # x^' enters linearly (g below)
    S_hat = Sv[S_W]  # W^T sigma with sigma_0 = 1 (4-29)
    g1 = G[G_GAMMA1, b]
    g2 = G[G_GAMMA2, b]
    sv[np.uint64(RW)] = (g1 * 1.0) * r
    # U^T y, then the sigmoids, then W^T sigma, each a loop of its own: the sigmoids'
    # exps are independent and vectorise over the hidden units (the default scenarios
    # 65.4 -> 60.3 ms per 60 s, the same bits; fused, each unit's exp waited on its sum)
    for j in range(N2):
        sv[np.uint64(RS + j)] = 0.0
    for k in range(NI):
        yk = sv[np.uint64(RY + k)]
        for j in range(N2):
            sv[np.uint64(RS + j)] += Sv[np.uint64(SU + k * N2 + j)] * yk
    for j in range(N2):
        z = sv[np.uint64(RS + j)]
        az = z if z >= 0.0 else -z
        ez = np.exp(-az)
        s = 1.0 / (1.0 + ez) if z >= 0.0 else ez / (1.0 + ez)
        sv[np.uint64(RS + j)] = s
        sv[np.uint64(RD + j)] = s * (1.0 - s)
    for j in range(N2):
        s = sv[np.uint64(RS + j)]
        S_hat += Sv[np.uint64(S_W + 1 + j)] * s
        sv[np.uint64(RW + 1 + j)] = (g1 * s) * r  # Gamma1 sigma r (4-30)
    for j in range(N2):
        swr = (sv[np.uint64(RD + j)] * Sv[np.uint64(S_W + 1 + j)]) * r  # sigma'^T W r
        for k in range(NI):
            sv[np.uint64(RU + k * N2 + j)] = (g2 * sv[np.uint64(RY + k)]) * swr  # Gamma2 y (.)^T
    SN = SU + NI * N2  # ||W||^2, ||U||^2 as the last step left them
    nw = Sv[np.uint64(SN)] if Sv[np.uint64(SN)] >= 0.0 else _norm2(Sv, S_W, N2 + 1)
    nu = Sv[np.uint64(SN + 1)] if Sv[np.uint64(SN + 1)] >= 0.0 else _norm2(Sv, SU, NI * N2)
    _project(Sv, S_W, N2 + 1, sv, RW, G[G_WB, b], nw)
    _project(Sv, SU, NI * N2, sv, RU, G[G_UB, b], nu)
    x_d = (S_hat + ks * r) / ph  # (4-28)
    e_x = xh - x_d  # (4-33)
    dph = (G[G_PHIMIN, b] - ph) * xh / G[G_TF, b] + (1.0 - ph) * (1.0 - xh) / G[G_TR, b]
    dS = 0.0
    gx = 0.0
    for j in range(N2 + 1):
        dS += sv[np.uint64(RW + j)] * (1.0 if j == 0 else sv[np.uint64(RS + j - 1)])
    for j in range(N2):
        duy = 0.0
        for k in range(NI):
            duy += sv[np.uint64(RU + k * N2 + j)] * sv[np.uint64(RY + k)]
        for k in range(NI):
            duy += Sv[np.uint64(SU + k * N2 + j)] * sv[np.uint64(RDY + k)]
        wd = Sv[np.uint64(S_W + 1 + j)] * sv[np.uint64(RD + j)]
        dS += wd * duy
        gx += wd * Sv[np.uint64(SU + N_IN * N2 + j)]
    a0 = (dS + ks * dr) / ph - dph * (S_hat + ks * r) / (ph * ph)
    den = 1.0 - gx / ph
    small = (den if den >= 0.0 else -den) < 1e-3
    den = (-1e-3 if den < 0 else 1e-3) if small else den
    dxh = (a0 + ph * r - kk * e_x) / den
    dxd = a0 + (gx / ph) * dxh
    hw = 0.5 * G[G_WHAT, b]
    vmin = G[G_VMIN, b]
    vmax = G[G_VMAX, b]
    V = (vmax - vmin) * (dxd + hw * xh + ph * r - kk * e_x) / hw + vmin  # (4-41)
    U[0, b] = V
    sat = (V - vmin) / (vmax - vmin)  # (4-6), the controller's estimate
    sat = 0.0 if sat < 0.0 else (1.0 if sat > 1.0 else sat)
    Sv[S_XH] = sat + (xh - sat) * np.exp(-0.5 * G[G_WHAT, b] * dt)  # exact (4-16)
    tf = G[G_TF, b]
    tr = G[G_TR, b]
    c = xh / tf + (1.0 - xh) / tr  # exact (4-15) with x^ held
    phs = (G[G_PHIMIN, b] * xh / tf + (1.0 - xh) / tr) / c
    Sv[S_PH] = phs + (ph - phs) * np.exp(-c * dt)
    Sv[np.uint64(SN)] = _step_onto_ball(Sv, S_W, N2 + 1, sv, RW, G[G_WB, b], dt)
    Sv[np.uint64(SN + 1)] = _step_onto_ball(Sv, SU, NI * N2, sv, RU, G[G_UB, b], dt)


__inline__ = ("_norm2", "_project", "_step_onto_ball", "_subject")


@dataclass(frozen=True, slots=True, kw_only=True)
class NNBackstepping(LawController):
    """NN backstepping fatigue controller (4-15), (4-16), (4-28)...(4-30), (4-41)."""

    # Gains tuned by grid search on the ch. 4 subject, 2 s and 6 s periods
    # (docs/parameters.md, "Chapter 4"); ks and the NN output are in activation units,
    # so they do not depend on the stimulation variable's unit.
    alpha: float | np.ndarray = 10.0  # 1/s, (4-9) [tuned]
    ks: float | np.ndarray = 0.75  # activation per rad/s, (4-28) [tuned]
    k: float | np.ndarray = 10.0  # 1/s, backstepping gain of (4-41) [tuned]
    gamma1: float | np.ndarray = 3.0  # Gamma1 = gamma1 I, (4-30) [tuned]
    gamma2: float | np.ndarray = 0.05  # Gamma2 = gamma2 I, (4-30) [tuned; insensitive]
    n_hidden: int = 10  # hidden neurons N2 [guess; not reported]
    W_B: float = 4.0  # bound of ||W||_F^2, (3-47) [guess]
    U_B: float = 50.0  # bound of ||U||_F^2, (3-46) [guess]
    init_scale: float = 0.5  # U^(0) uniform in [-scale, scale] [guess]
    init_seed: int = 0
    w_hat: float = 18.0  # rad/s, best guess of w (true 25, -28 %) [guess]
    T_f_hat: float = 40.0  # s, best guess of T_f (true 30, +33 %) [guess]
    T_r_hat: float = 35.0  # s, best guess of T_r (true 50, -30 %) [guess]
    phi_min: float = 0.2  # known minimum fatigue, (4-15) [code]
    phi0: float = 1.0  # phi^(0) in (0, 1], (4-15)
    x0: float = 0.0  # x^(0) in [0, 1]
    V_min: float = 15.0  # V, controller's recruitment threshold (4-6) [guess]
    V_max: float = 200.0  # V, controller's recruitment saturation (4-6) [guess]
    needs_acceleration: bool = True
    law = staticmethod(nn_backstepping_law)

    @property
    def scratch_rows(self) -> int:
        return 10 * self.n_hidden + 1 + 2 * (N_IN + 1)

    def gains(self, batch: int) -> np.ndarray:
        names = ("alpha", "ks", "k", "gamma1", "gamma2", "W_B", "U_B", "w_hat", "T_f_hat",
                 "T_r_hat", "phi_min", "V_min", "V_max")
        return stack_rows(self.field_rows(names, batch, 1),
                          np.full((1, batch), float(self.n_hidden)))

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray) -> NNBackState:
        U0, W0 = nn.initial_weights(
            N_IN,
            self.n_hidden,
            1,
            seed=self.init_seed,
            scale=self.init_scale,
            U_B=float(np.min(self.U_B)),
            W_B=float(np.min(self.W_B)),
        )
        return NNBackState(
            x_hat=np.full((batch, 1), float(self.x0)),
            phi_hat=np.full((batch, 1), float(self.phi0)),
            W=np.broadcast_to(W0, (batch,) + W0.shape).copy(),
            U=np.broadcast_to(U0, (batch,) + U0.shape).copy(),
            norms=np.full((batch, 2), np.nan),  # summed by the first sample
        )
