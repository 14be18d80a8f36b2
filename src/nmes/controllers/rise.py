"""RISE feedback: Robust Integral of the Sign of the Error, (3-17), (3-18)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nmes.controllers.base import LawController, Measurement, sgn, tracking_errors

__inline__ = ("sgn",)


class RiseState(NamedTuple):
    nu: np.ndarray  # (B, n) the integral nu of (3-18), nu(0) = 0
    e2_0: np.ndarray  # (B, n) e2(0), subtracted in (3-17) so that V(0) = 0


# Gain rows (n each): ks, beta, alpha1, alpha2. State rows (n each): nu, e2(0).
G_KS, G_BETA, G_ALPHA1, G_ALPHA2 = range(4)
S_NU, S_E20 = range(2)


def rise_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """(3-1), (3-2), (3-17), (3-18) for subjects [b0, b0 + n), every channel.

    V_k = (ks + 1)(e2_k - e2(0)) + nu_k;  nu_{k+1} = nu_k + dt [(ks + 1) alpha2 e2_k +
    beta sgn(e2_k)] (forward Euler: V_k uses e2 up to t_k and nu up to t_{k-1}).
    """
    m = U.shape[0]
    for j in range(m):
        # each row a 1-D view and the subject index unsigned: the addresses are affine in
        # the subject, and LLVM vectorises a batch's loop (rows of one array at a distance
        # known at run time only are "unsafe dependent memory operations" to it)
        q, dq = Y[j], Y[m + j]
        ks, beta = G[G_KS * m + j], G[G_BETA * m + j]
        alpha1, alpha2 = G[G_ALPHA1 * m + j], G[G_ALPHA2 * m + j]
        nu_row, e2_0 = S[S_NU * m + j], S[S_E20 * m + j]
        u_row = U[j]
        qd, dqd = ref[j], ref[m + j]
        for i in range(n):
            b = np.uint64(b0 + i)
            e1 = qd - q[b]  # (3-1)
            e2 = (dqd - dq[b]) + alpha1[b] * e1  # (3-2)
            k1 = ks[b] + 1.0
            nu = nu_row[b]
            u_row[b] = k1 * (e2 - e2_0[b]) + nu  # (3-17)
            nu_row[b] = nu + dt * (k1 * alpha2[b] * e2 + beta[b] * sgn(e2))  # (3-18)


@dataclass(frozen=True, slots=True, kw_only=True)
class Rise(LawController):
    """RISE voltage controller of ch. 3.3.

        V(t)  = (ks + 1) e2(t) - (ks + 1) e2(0) + nu(t)                 (3-17)
        nu'   = (ks + 1) alpha2 e2(t) + beta sgn(e2(t)),  nu(0) = 0      (3-18)

    with e1 = q_d - q (3-1) and e2 = e1' + alpha1 e1 (3-2). It uses only the measured
    q, q' and the reference, never the model. In discrete time nu is integrated by the
    forward-Euler rule nu_{k+1} = nu_k + dt_k [(ks + 1) alpha2 e2_k + beta sgn(e2_k)],
    so V_k depends on e2 up to t_k and on nu up to t_{k-1}: exactly what a real-time
    loop can compute at t_k. Theorem 1's conditions: beta by (3-20), ks "sufficiently
    large" (see :mod:`nmes.analysis.gains`).
    """

    ks: float | np.ndarray  # V rad^-1 s, gain k_s of (3-17)
    beta: float | np.ndarray  # V/s, gain beta of (3-18)
    alpha1: float | np.ndarray  # 1/s, of (3-2)
    alpha2: float | np.ndarray  # 1/s, of (3-3)
    law = staticmethod(rise_law)
    gain_fields = ("ks", "beta", "alpha1", "alpha2")

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray) -> RiseState:
        _, _, e2 = tracking_errors(y0, ref0, self.alpha1)
        e2 = np.broadcast_to(np.asarray(e2, dtype=float), (batch, self.n_out))
        return RiseState(nu=np.zeros((batch, self.n_out)), e2_0=e2.copy())
