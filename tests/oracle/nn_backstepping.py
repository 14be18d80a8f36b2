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
from nmes.controllers.base import Measurement

N_IN = 6  # y has 7 entries with the leading 1


class NNBackState(NamedTuple):
    x_hat: np.ndarray  # (B, 1) estimated activation, in [0, 1]
    phi_hat: np.ndarray  # (B, 1) estimated fatigue, in [phi_min, 1]
    W: np.ndarray  # (B, N2+1, 1)
    U: np.ndarray  # (B, 7, N2)


def _per_matrix(g):
    """A gain as a factor of (B, i, j) arrays: a (B, 1) or (B,) gain becomes (B, 1, 1)."""
    g = np.asarray(g, dtype=float)
    return g.reshape(-1, 1, 1) if g.ndim else g


def _per_member(g):
    """A bound compared with per-member norms (B,): a (B, 1) bound becomes (B,)."""
    g = np.asarray(g, dtype=float)
    return g.reshape(-1) if g.ndim else g


def recruitment(V, V_min, V_max):
    """sat[V] of (4-6), the controller's estimate."""
    return np.clip((V - V_min) / (V_max - V_min), 0.0, 1.0)


def step_activation(x_hat, sat, w_hat, dt):
    """Exact step of (4-16) with sat held: a convex combination, so x^ stays in [0, 1]."""
    a = np.exp(-0.5 * w_hat * dt)
    return sat + (x_hat - sat) * a


def fatigue_rate(phi, x, phi_min, T_f, T_r):
    """Right-hand side of (4-15)/(4-7)."""
    return (phi_min - phi) * x / T_f + (1.0 - phi) * (1.0 - x) / T_r


def step_fatigue(phi, x, phi_min, T_f, T_r, dt):
    """Exact step of (4-15) with x^ held: phi^ relaxes towards its equilibrium
    phi* = (phi_min x / T_f + (1 - x) / T_r) / (x / T_f + (1 - x) / T_r) in
    [phi_min, 1], so it stays in [phi_min, 1] (and > 0)."""
    c = x / T_f + (1.0 - x) / T_r
    phi_star = (phi_min * x / T_f + (1.0 - x) / T_r) / c
    return phi_star + (phi - phi_star) * np.exp(-c * dt)


@dataclass(frozen=True, slots=True, kw_only=True)
class NNBackstepping:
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
    dt: float = 1e-3
    n_out: int = 1
    unit: str = "V"
    needs_acceleration: bool = True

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
        )

    def signals(self, state: NNBackState, y: Measurement, ref: np.ndarray) -> dict:
        """Every intermediate signal of the law at one sample (for tests and plots)."""
        a = self.alpha
        e = ref[0] - y.q
        de = ref[1] - y.dq
        r = de + a * e
        dr = ref[2] - y.ddq + a * de
        xh, ph = state.x_hat, state.phi_hat
        one = np.ones_like(e)
        yv = np.concatenate([one, y.q, y.dq, np.broadcast_to(ref[2], e.shape), e, r, xh], axis=1)
        sig = nn.hidden(state.U, yv)
        dsig = nn.hidden_jacobian(state.U, yv)
        S_hat = np.einsum("bij,bi->bj", state.W, sig)
        g1, g2 = _per_matrix(self.gamma1), _per_matrix(self.gamma2)
        W_B, U_B = _per_member(self.W_B), _per_member(self.U_B)
        rate_W = nn.projection(state.W, g1 * sig[:, :, None] * r[:, None, :], W_B)
        sWr = np.einsum("bij,bik,bk->bj", dsig, state.W, r)  # sigma'^T W r, (B, N2)
        rate_U = nn.projection(state.U, g2 * yv[:, :, None] * sWr[:, None, :], U_B)
        x_d = (S_hat + self.ks * r) / ph
        e_x = xh - x_d
        dph = fatigue_rate(ph, xh, self.phi_min, self.T_f_hat, self.T_r_hat)
        return dict(
            e=e,
            de=de,
            r=r,
            dr=dr,
            y=yv,
            sig=sig,
            dsig=dsig,
            S_hat=S_hat,
            rate_W=rate_W,
            rate_U=rate_U,
            x_d=x_d,
            e_x=e_x,
            dphi=dph,
        )

    def _xd_dot(self, state, s, y, ref, dxh):
        """x_d' from (4-28) given x^' (y' contains x^')."""
        dy = np.concatenate(
            [
                np.zeros_like(s["e"]),
                y.dq,
                y.ddq,
                np.broadcast_to(ref[3], s["e"].shape),
                s["de"],
                s["dr"],
                dxh,
            ],
            axis=1,
        )
        dUy = np.einsum("bij,bi->bj", s["rate_U"], s["y"]) + np.einsum("bij,bi->bj", state.U, dy)
        dS = np.einsum("bij,bi->bj", s["rate_W"], s["sig"]) + np.einsum(
            "bij,bik,bk->bj", state.W, s["dsig"], dUy
        )
        ph = state.phi_hat
        return (dS + self.ks * s["dr"]) / ph - s["dphi"] * (s["S_hat"] + self.ks * s["r"]) / ph**2

    def step(self, state: NNBackState, t: float, dt: float, y: Measurement, ref: np.ndarray):
        s = self.signals(state, y, ref)
        xh, ph = state.x_hat, state.phi_hat
        hw = 0.5 * self.w_hat
        # (4-41) in the linear region of sat: sat[V] = x^ + (x_d' + phi^ r - k e_x) / (w^/2),
        # hence x^' = x_d' + phi^ r - k e_x, i.e. (4-42) e_x' = phi^ r - k e_x. x_d' itself
        # depends on x^' (the last NN input), affinely: x_d' = a + (g / phi^) x^' with
        # g = W^T sigma' U^T[row of x^]. The pair is solved exactly:
        # x^' = (a + phi^ r - k e_x) / (1 - g / phi^).
        a = self._xd_dot(state, s, y, ref, np.zeros_like(xh))
        g = np.einsum("bij,bik,bk->bj", state.W, s["dsig"], state.U[:, N_IN, :])
        den = 1.0 - g / ph
        den = np.where(np.abs(den) < 1e-3, np.where(den < 0, -1e-3, 1e-3), den)
        dxh = (a + ph * s["r"] - self.k * s["e_x"]) / den
        dxd = a + (g / ph) * dxh
        V = (self.V_max - self.V_min) * (dxd + hw * xh + ph * s["r"] - self.k * s["e_x"]) / hw
        V = V + self.V_min
        sat = recruitment(V, self.V_min, self.V_max)
        x_new = step_activation(xh, sat, self.w_hat, dt)
        phi_new = step_fatigue(ph, xh, self.phi_min, self.T_f_hat, self.T_r_hat, dt)
        W_new = nn.projected_step(state.W, s["rate_W"], dt, _per_member(self.W_B))
        U_new = nn.projected_step(state.U, s["rate_U"], dt, _per_member(self.U_B))
        return V, NNBackState(x_hat=x_new, phi_hat=phi_new, W=W_new, U=U_new)
