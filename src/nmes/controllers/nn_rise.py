"""NN feedforward + RISE feedback for the knee, ch. 3.4, (3-54)...(3-58).

    V    = f_d^ + mu                                                     (3-54)
    f_d^ = W^T sigma(U^T x_d),  x_d = [1, q_d, q_d', q_d'']              (3-55)
    mu   = (k_s + 1) e2 - (k_s + 1) e2(0) + nu                           (3-56)
    nu'  = (k_s + 1) alpha2 e2 + beta1 sgn(e2),  nu(0) = 0               (3-58)
    W^'  = proj(Gamma1 sigma^' U^T x_d' e2^T)
    U^'  = proj(Gamma2 x_d' (sigma^'^T W^ e2)^T)                         (3-57)

The network sees the desired trajectory only (no acceleration measurement); x_d' =
[0, q_d', q_d'', q_d'''] comes from the reference's analytic derivatives. The feedback
mu is exactly the RISE law (3-17), (3-18) of :class:`nmes.controllers.rise.Rise`, which
this controller runs inside its state, so NN+RISE and RISE with the same k_s, beta,
alpha1, alpha2 share their feedback to the last bit.

The projection keeps ||W^||_F^2 <= W_B and ||U^||_F^2 <= U_B (3-46), (3-47). The update
at t_k uses e2(t_k) and the weights at t_k; the command at t_k uses the weights at t_k
(forward Euler, like the RISE integral).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nmes.controllers import nn
from nmes.controllers.base import LawController, Measurement
from nmes.controllers.rise import Rise, RiseState, rise_law
from nmes.engine.jit import lone_column
from nmes.engine.layout import stack_rows

__inline__ = ("rise_law", "sigmoid", "_norm4", "_unit_terms", "_unit_step")


class NNRiseState(NamedTuple):
    rise: RiseState
    W: np.ndarray  # (B, N2+1, 1)
    U: np.ndarray  # (B, 4, N2)


def desired_input(ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x_d = [1, q_d, q_d', q_d''] of (3-52) and its derivative [0, q_d', q_d'', q_d'''],
    each (4,) for a single joint."""
    xd = np.array([1.0, ref[0, 0], ref[1, 0], ref[2, 0]])
    dxd = np.array([0.0, ref[1, 0], ref[2, 0], ref[3, 0]])
    return xd, dxd


# Gain rows (one each): the RISE gains of rise.py first, then the network's settings.
G_KS, G_BETA, G_ALPHA1, G_ALPHA2, G_GAMMA1, G_GAMMA2, G_WB, G_UB, G_N2 = range(9)
# State rows: nu, e2(0) (RiseState), W (N2 + 1), U (4 N2, row i N2 + j is U[i, j]).
S_W = 2


def sigmoid(z):
    """:func:`nmes.controllers.nn.sigmoid` for one value (both branches use exp(-|z|))."""
    az = z if z >= 0.0 else -z
    e = np.exp(-az)
    return 1.0 / (1.0 + e) if z >= 0.0 else e / (1.0 + e)


def _unit_terms(u0, u1, u2, u3, wj, x1, x2, x3, d1, d2, d3, e2, gamma1, gamma2):
    """Hidden unit j at t_k (column j of U^, weight w_j): sigma_j, the W rate, sigma'_j
    w_j e2, |U_j|^2 and the unit's share of tr(U^T rate)."""
    z = ((u0 + u1 * x1) + u2 * x2) + u3 * x3  # U^T x_d
    s = sigmoid(z)
    ds = s * (1.0 - s)  # sigma'
    utx = (u1 * d1 + u2 * d2) + u3 * d3  # U^T x_d'
    rw = (gamma1 * (ds * utx)) * e2  # Gamma1 sigma' U^T x_d' e2 (3-57)
    swe = (ds * wj) * e2  # sigma'^T W e2
    nu = _norm4(u0, u1, u2, u3)
    iu = (u1 * ((gamma2 * d1) * swe) + u2 * ((gamma2 * d2) * swe)) + u3 * ((gamma2 * d3) * swe)
    return s, rw, swe, nu, iu


def _norm4(u0, u1, u2, u3):
    """|U_j|^2 of one unit's column, summed in a fixed order."""
    return ((u0 * u0 + u1 * u1) + u2 * u2) + u3 * u3


def _unit_step(u0, u1, u2, u3, wj, rw, swe, cw, cu, dt, d1, d2, d3, gamma2):
    """Projected Euler step of unit j's weights (3-57): (w_j, U_j) at t_k+1."""
    wn = wj + dt * (rw - cw * wj)
    v0 = u0 + dt * (0.0 - cu * u0)
    v1 = u1 + dt * ((gamma2 * d1) * swe - cu * u1)
    v2 = u2 + dt * ((gamma2 * d2) * swe - cu * u2)
    v3 = u3 + dt * ((gamma2 * d3) * swe - cu * u3)
    return wn, v0, v1, v2, v3


def nn_rise_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """(3-54)...(3-58) for one joint, subjects [b0, b0 + n).

    The RISE feedback mu (3-56), (3-58) is :func:`nmes.controllers.rise.rise_law` on the
    first rows of G and S; then the feedforward f_d^ = W^T sigma(U^T x_d) (3-55) and the
    projected weight updates (3-57) with the weights at t_k (forward Euler), then the
    pull-back onto the balls ||W||^2 <= W_B, ||U||^2 <= U_B of
    :func:`nmes.controllers.nn.projected_step` (3-46), (3-47). ``scr`` has 5 N2 + 7 rows.

    The per-unit terms (:func:`_unit_terms`, :func:`_unit_step`) are summed over the
    units in order either way the loops run, so a subject's numbers do not depend on it:
    a batch runs one vector lane per subject and adds each unit's terms as it goes; a
    lone subject in columns of one (a single run, the real-time step) runs one lane per
    hidden unit into scratch rows, then sums them in registers. Measured, alternating:
    the single run of nn-rise-dual-period (30 s) 50.0-52.6 -> 28.5-28.8 ms.
    """
    rise_law(b0, n, t, dt, Y, ref, G, S, U, scr)  # U[0] = mu
    N2 = int(G[G_N2, b0])  # the network's size is one for the batch; gains are per member
    SU = S_W + N2 + 1  # first row of U
    x1 = ref[0]  # x_d = [1, q_d, dq_d, ddq_d] (3-55)
    x2 = ref[1]
    x3 = ref[2]
    d1 = ref[1]  # its time derivative [0, dq_d, ddq_d, dddq_d]
    d2 = ref[2]
    d3 = ref[3]
    # scratch rows: sigma, W rate, sigma' W e2, |U_j|^2, U inner terms (N2 each; a batch
    # keeps the W rate and sigma' W e2 only, its scratch stays in the cache), then sums
    RS, RW, RE, RN, RI = 0, N2, 2 * N2, 3 * N2, 4 * N2
    F = 5 * N2
    NW, IW, NU, IU, NW2, NU2 = F + 1, F + 2, F + 3, F + 4, F + 5, F + 6
    lone = n == 1 and S.shape[1] == 1 and scr.shape[1] == 1
    if lone:  # one subject: unit-stride rows, the unit loop vectorises
        S1 = lone_column(S)
        s1 = lone_column(scr)
        e2 = (ref[1] - Y[1, b0]) + G[G_ALPHA1, b0] * (ref[0] - Y[0, b0])  # (3-2)
        gamma1 = G[G_GAMMA1, b0]
        gamma2 = G[G_GAMMA2, b0]
        for j in range(N2):
            r = _unit_terms(S1[SU + j], S1[SU + N2 + j], S1[SU + 2 * N2 + j],
                            S1[SU + 3 * N2 + j], S1[S_W + 1 + j], x1, x2, x3, d1, d2, d3,
                            e2, gamma1, gamma2)
            s1[RS + j] = r[0]
            s1[RW + j] = r[1]
            s1[RE + j] = r[2]
            s1[RN + j] = r[3]
            s1[RI + j] = r[4]
        # then the sums over the units, in order, in registers
        w0 = S1[S_W]
        f, nw, iw, nu, iu = w0, w0 * w0, 0.0, 0.0, 0.0
        for j in range(N2):
            wj = S1[S_W + 1 + j]
            f += wj * s1[RS + j]  # f^ = W^T sigma (3-55)
            nw += wj * wj
            iw += wj * s1[RW + j]
            nu += s1[RN + j]
            iu += s1[RI + j]
        s1[F], s1[NW], s1[IW], s1[NU], s1[IU] = f, nw, iw, nu, iu
    else:  # a batch: one lane per subject, the sums kept per subject as the units go
        # (rows as 1-D views and the subject index unsigned, as in rise_law: LLVM then
        # vectorises the loops over the subjects)
        sw0 = S[S_W]
        f_r, nw_r, iw_r, nu_r, iu_r = scr[F], scr[NW], scr[IW], scr[NU], scr[IU]
        for i in range(n):
            w0 = sw0[np.uint64(b0 + i)]
            f_r[i] = w0
            nw_r[i] = w0 * w0
            iw_r[i] = 0.0
            nu_r[i] = 0.0
            iu_r[i] = 0.0
        q, dq = Y[0], Y[1]
        alpha1, gamma1, gamma2 = G[G_ALPHA1], G[G_GAMMA1], G[G_GAMMA2]
        for j in range(N2):
            # S is only read here: its rows need no views of their own
            rw_r, re_r = scr[RW + j], scr[RE + j]
            for i in range(n):
                b = np.uint64(b0 + i)
                e2 = (ref[1] - dq[b]) + alpha1[b] * (ref[0] - q[b])  # (3-2)
                wj = S[S_W + 1 + j, b]
                r = _unit_terms(S[SU + j, b], S[SU + N2 + j, b], S[SU + 2 * N2 + j, b],
                                S[SU + 3 * N2 + j, b], wj, x1, x2, x3, d1, d2, d3, e2,
                                gamma1[b], gamma2[b])
                rw_r[i] = r[1]
                re_r[i] = r[2]
                f_r[i] += wj * r[0]  # f^ = W^T sigma (3-55)
                nw_r[i] += wj * wj
                iw_r[i] += wj * r[1]
                nu_r[i] += r[3]
                iu_r[i] += r[4]
    sw0 = S[S_W]
    wb_r, ub_r = G[G_WB], G[G_UB]
    f_r, nw_r, iw_r, nu_r, iu_r = scr[F], scr[NW], scr[IW], scr[NU], scr[IU]
    nw2_r, nu2_r = scr[NW2], scr[NU2]
    u_r = U[0]
    for i in range(n):
        b = np.uint64(b0 + i)
        n2 = nw_r[i]
        inner = iw_r[i]
        cw = inner / (n2 if n2 > 0.0 else 1.0) if (n2 >= wb_r[b] and inner > 0.0) else 0.0
        n2 = nu_r[i]
        inner = iu_r[i]
        cu = inner / (n2 if n2 > 0.0 else 1.0) if (n2 >= ub_r[b] and inner > 0.0) else 0.0
        nw_r[i] = cw
        nu_r[i] = cu
        w0 = sw0[b] + dt * (0.0 - cw * sw0[b])
        sw0[b] = w0
        nw2_r[i] = w0 * w0
        nu2_r[i] = 0.0
        u_r[b] = f_r[i] + u_r[b]  # V = f^ + mu (3-54)
    if lone:
        cw = s1[NW]
        cu = s1[NU]
        for j in range(N2):
            r = _unit_step(S1[SU + j], S1[SU + N2 + j], S1[SU + 2 * N2 + j],
                           S1[SU + 3 * N2 + j], S1[S_W + 1 + j], s1[RW + j], s1[RE + j], cw,
                           cu, dt, d1, d2, d3, G[G_GAMMA2, b0])
            S1[S_W + 1 + j] = r[0]
            S1[SU + j] = r[1]
            S1[SU + N2 + j] = r[2]
            S1[SU + 2 * N2 + j] = r[3]
            S1[SU + 3 * N2 + j] = r[4]
        # the norms of the stepped weights, summed over the units in order
        nw = s1[NW2]
        nu = 0.0
        for j in range(N2):
            wn = S1[S_W + 1 + j]
            nw += wn * wn
            nu += _norm4(S1[SU + j], S1[SU + N2 + j], S1[SU + 2 * N2 + j], S1[SU + 3 * N2 + j])
        s1[NW2] = nw
        s1[NU2] = nu
    else:
        gamma2 = G[G_GAMMA2]
        for j in range(N2):
            w_r, u0_r, u1_r, u2_r, u3_r = (S[S_W + 1 + j], S[SU + j], S[SU + N2 + j],
                                           S[SU + 2 * N2 + j], S[SU + 3 * N2 + j])
            rw_r, re_r = scr[RW + j], scr[RE + j]
            for i in range(n):
                b = np.uint64(b0 + i)
                r = _unit_step(u0_r[b], u1_r[b], u2_r[b], u3_r[b], w_r[b], rw_r[i], re_r[i],
                               nw_r[i], nu_r[i], dt, d1, d2, d3, gamma2[b])
                w_r[b] = r[0]
                u0_r[b] = r[1]
                u1_r[b] = r[2]
                u2_r[b] = r[3]
                u3_r[b] = r[4]
                nw2_r[i] += r[0] * r[0]
                nu2_r[i] += _norm4(r[1], r[2], r[3], r[4])
    for i in range(n):
        b = np.uint64(b0 + i)
        W_B = wb_r[b]
        U_B = ub_r[b]
        n2 = nw2_r[i]
        nw2_r[i] = np.sqrt(W_B / (n2 if n2 > 0.0 else 1.0)) if n2 > W_B else 1.0
        n2 = nu2_r[i]
        nu2_r[i] = np.sqrt(U_B / (n2 if n2 > 0.0 else 1.0)) if n2 > U_B else 1.0
    if lone:
        cw = s1[NW2]
        cu = s1[NU2]
        for j in range(N2 + 1):
            S1[S_W + j] = S1[S_W + j] * cw
        for j in range(4 * N2):
            S1[SU + j] = S1[SU + j] * cu
    else:
        for j in range(N2 + 1):
            w_r = S[S_W + j]
            for i in range(n):
                b = np.uint64(b0 + i)
                w_r[b] = w_r[b] * nw2_r[i]
        for j in range(4 * N2):
            u_r = S[SU + j]
            for i in range(n):
                b = np.uint64(b0 + i)
                u_r[b] = u_r[b] * nu2_r[i]


@dataclass(frozen=True, slots=True, kw_only=True)
class NNRise(LawController):
    """NN + RISE voltage controller (3-54)...(3-58) for one joint."""

    ks: float | np.ndarray  # V s/rad, (3-56)
    beta: float | np.ndarray  # V/s, beta1 of (3-58)
    alpha1: float | np.ndarray  # 1/s, (3-2)
    alpha2: float | np.ndarray  # 1/s, (3-3)
    dt: float  # s
    # The gains and bounds may be (B,) / (B, 1) arrays, one per batch member, like the
    # RISE gains (the network's size is one for the batch).
    gamma1: float | np.ndarray = 5.0  # Gamma1 = gamma1 I_(N2+1), (3-57) [tuned on the default knee]
    gamma2: float | np.ndarray = 0.05  # Gamma2 = gamma2 I_4, (3-57) [tuned]
    n_hidden: int = 25  # N2, as in the experiments of ch. 3.4.4 [seed]
    W_B: float | np.ndarray = 5.0e4  # bound of ||W||_F^2 (3-47), V^2 [guess]
    U_B: float | np.ndarray = 100.0  # bound of ||U||_F^2 (3-46) [guess]
    init_scale: float = 1.0  # U^(0) uniform in [-scale, scale]; W^(0) = 0 [guess]
    init_seed: int = 0
    law = staticmethod(nn_rise_law)

    @property
    def scratch_rows(self) -> int:
        return 5 * self.n_hidden + 7

    def feedback(self) -> Rise:
        """The RISE feedback mu of (3-56), (3-58) with this controller's gains."""
        return Rise(ks=self.ks, beta=self.beta, alpha1=self.alpha1, alpha2=self.alpha2, dt=self.dt)

    def gains(self, batch: int) -> np.ndarray:
        names = ("ks", "beta", "alpha1", "alpha2", "gamma1", "gamma2", "W_B", "U_B")
        return stack_rows(self.field_rows(names, batch, 1),
                          np.full((1, batch), float(self.n_hidden)))

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray) -> NNRiseState:
        U0, W0 = nn.initial_weights(3, self.n_hidden, 1, seed=self.init_seed,
                                    scale=self.init_scale, U_B=float(np.min(self.U_B)),
                                    W_B=float(np.min(self.W_B)))
        return NNRiseState(
            rise=self.feedback().init(batch, t0, y0, ref0),
            W=np.broadcast_to(W0, (batch,) + W0.shape).copy(),
            U=np.broadcast_to(U0, (batch,) + U0.shape).copy(),
        )

    def feedforward(self, state: NNRiseState, ref: np.ndarray) -> np.ndarray:
        """f_d^ = W^T sigma(U^T x_d), (3-55), shape (B, 1)."""
        B = state.W.shape[0]
        xd, _ = desired_input(ref)
        return nn.output(state.W, state.U, np.broadcast_to(xd, (B, 4)))

