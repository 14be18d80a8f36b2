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
from nmes.controllers.base import Measurement, tracking_errors
from nmes.controllers.rise import Rise, RiseState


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


@dataclass(frozen=True, slots=True, kw_only=True)
class NNRise:
    """NN + RISE voltage controller (3-54)...(3-58) for one joint."""

    ks: float | np.ndarray  # V s/rad, (3-56)
    beta: float | np.ndarray  # V/s, beta1 of (3-58)
    alpha1: float | np.ndarray  # 1/s, (3-2)
    alpha2: float | np.ndarray  # 1/s, (3-3)
    dt: float  # s
    gamma1: float = 5.0  # Gamma1 = gamma1 I_(N2+1), (3-57) [tuned on the default knee]
    gamma2: float = 0.05  # Gamma2 = gamma2 I_4, (3-57) [tuned]
    n_hidden: int = 25  # N2, as in the experiments of ch. 3.4.4 [seed]
    W_B: float = 5.0e4  # bound of ||W||_F^2 (3-47), V^2 [guess]
    U_B: float = 100.0  # bound of ||U||_F^2 (3-46) [guess]
    init_scale: float = 1.0  # U^(0) uniform in [-scale, scale]; W^(0) = 0 [guess]
    init_seed: int = 0
    n_out: int = 1
    unit: str = "V"
    needs_acceleration: bool = False

    def feedback(self) -> Rise:
        """The RISE feedback mu of (3-56), (3-58) with this controller's gains."""
        return Rise(ks=self.ks, beta=self.beta, alpha1=self.alpha1, alpha2=self.alpha2, dt=self.dt)

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray) -> NNRiseState:
        U0, W0 = nn.initial_weights(
            3,
            self.n_hidden,
            1,
            seed=self.init_seed,
            scale=self.init_scale,
            U_B=self.U_B,
            W_B=self.W_B,
        )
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

    def step(self, state: NNRiseState, t: float, dt: float, y: Measurement, ref: np.ndarray):
        B = state.W.shape[0]
        mu, rise_state = self.feedback().step(state.rise, t, dt, y, ref)
        xd, dxd = desired_input(ref)
        X = np.broadcast_to(xd, (B, 4))
        dX = np.broadcast_to(dxd, (B, 4))
        f_hat = nn.output(state.W, state.U, X)
        _, _, e2 = tracking_errors(y, ref, self.alpha1)
        e2 = np.broadcast_to(e2, (B, 1))
        dsig = nn.hidden_jacobian(state.U, X)  # (B, N2+1, N2)
        Utx = np.einsum("bij,bi->bj", state.U, dX)  # U^T x_d', (B, N2)
        sUx = np.einsum("bij,bj->bi", dsig, Utx)  # sigma' U^T x_d', (B, N2+1)
        rate_W = self.gamma1 * sUx[:, :, None] * e2[:, None, :]
        sWe = np.einsum("bij,bik,bk->bj", dsig, state.W, e2)  # sigma'^T W e2, (B, N2)
        rate_U = self.gamma2 * dX[:, :, None] * sWe[:, None, :]
        W = nn.projected_step(state.W, rate_W, dt, self.W_B)
        U = nn.projected_step(state.U, rate_U, dt, self.U_B)
        V = f_hat + mu
        return V, NNRiseState(rise=rise_state, W=W, U=U)
