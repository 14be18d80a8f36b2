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
from oracle.rise import Rise, RiseState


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
        mu, rise_state = self.feedback().step(state.rise, t, dt, y, ref)
        _, _, e2 = tracking_errors(y, ref, self.alpha1)
        fn = None  # the oracle runs the numpy form only
        if fn is None:
            f_hat, W, U = update_numpy(
                state.W, state.U, ref, e2, dt, self.gamma1, self.gamma2, self.W_B, self.U_B
            )
        else:
            B = state.W.shape[0]
            e2 = np.ascontiguousarray(np.broadcast_to(e2, (B, 1)), dtype=float)
            f_hat, W, U = fn(
                state.W,
                state.U,
                np.ascontiguousarray(ref, dtype=float),
                e2,
                float(dt),
                float(self.gamma1),
                float(self.gamma2),
                float(self.W_B),
                float(self.U_B),
            )
        V = f_hat + mu
        return V, NNRiseState(rise=rise_state, W=W, U=U)

    def _compilable(self, state: NNRiseState) -> bool:
        """The compiled update takes float64 weights and scalar learning settings."""
        return (
            state.W.dtype == np.float64
            and state.U.dtype == np.float64
            and state.W.ndim == 3
            and state.U.ndim == 3
            and all(np.ndim(v) == 0 for v in (self.gamma1, self.gamma2, self.W_B, self.U_B))
        )


def update_numpy(W, U, ref, e2, dt, gamma1, gamma2, W_B, U_B):
    """f_d^ (3-55) and the projected weight updates (3-57), numpy reference.

    Returns ``(f_hat (B, 1), W (B, N2+1, 1), U (B, 4, N2))`` with the weights at t_k
    used throughout (forward Euler); ``e2`` is e2(t_k), ``(B, 1)`` or broadcastable.
    """
    B = W.shape[0]
    xd, dxd = desired_input(ref)
    X = np.broadcast_to(xd, (B, 4))
    dX = np.broadcast_to(dxd, (B, 4))
    f_hat = nn.output(W, U, X)
    e2 = np.broadcast_to(e2, (B, 1))
    dsig = nn.hidden_jacobian(U, X)  # (B, N2+1, N2)
    Utx = np.einsum("bij,bi->bj", U, dX)  # U^T x_d', (B, N2)
    sUx = np.einsum("bij,bj->bi", dsig, Utx)  # sigma' U^T x_d', (B, N2+1)
    rate_W = gamma1 * sUx[:, :, None] * e2[:, None, :]
    sWe = np.einsum("bij,bik,bk->bj", dsig, W, e2)  # sigma'^T W e2, (B, N2)
    rate_U = gamma2 * dX[:, :, None] * sWe[:, None, :]
    W_new = nn.projected_step(W, rate_W, dt, W_B)
    U_new = nn.projected_step(U, rate_U, dt, U_B)
    return f_hat, W_new, U_new


def update_loops(W, U, ref, e2, dt, gamma1, gamma2, W_B, U_B):
    """:func:`update_numpy` written as loops over the weights, compiled by numba.

    The same arithmetic term by term (only the summation order of the dot products may
    differ, in the last bits); the zero first row of sigma' and the zero first entry of
    x_d' are kept as products so that NaN propagates as in the numpy form. Pure: new
    arrays are returned, the inputs are not written.
    """
    B = W.shape[0]
    N2 = U.shape[2]
    x = (1.0, ref[0, 0], ref[1, 0], ref[2, 0])  # x_d (3-55)
    d = (0.0, ref[1, 0], ref[2, 0], ref[3, 0])  # x_d'
    f_hat = np.empty((B, 1))
    W_new = np.empty((B, N2 + 1, 1))
    U_new = np.empty((B, 4, N2))
    rate_W = np.empty(N2 + 1)
    rate_U = np.empty((4, N2))
    for b in range(B):
        e = e2[b, 0]
        f = W[b, 0, 0]  # the bias unit, sigma_0 = 1
        rate_W[0] = (gamma1 * (0.0 * e)) * e
        for j in range(N2):
            z = U[b, 0, j] * x[0] + U[b, 1, j] * x[1] + U[b, 2, j] * x[2] + U[b, 3, j] * x[3]
            if z >= 0.0:
                s = 1.0 / (1.0 + np.exp(-z))
            else:
                ez = np.exp(z)
                s = ez / (1.0 + ez)
            ds = s * (1.0 - s)  # sigma'
            f += W[b, j + 1, 0] * s  # W^T sigma (3-55)
            utx = U[b, 0, j] * d[0] + U[b, 1, j] * d[1] + U[b, 2, j] * d[2] + U[b, 3, j] * d[3]
            rate_W[j + 1] = (gamma1 * (ds * utx)) * e  # Gamma1 sigma' U^T x_d' e2
            swe = (ds * W[b, j + 1, 0]) * e  # sigma'^T W e2
            for i in range(4):
                rate_U[i, j] = (gamma2 * d[i]) * swe  # Gamma2 x_d' (sigma'^T W e2)^T
        f_hat[b, 0] = f
        _projected_step(W[b, :, 0], rate_W, dt, W_B, W_new[b, :, 0])
        _projected_step(U[b].ravel(), rate_U.ravel(), dt, U_B, U_new[b].ravel())
    return f_hat, W_new, U_new


def _projected_step(theta, rate, dt, bound, out):
    """:func:`nmes.controllers.nn.projected_step` for one flattened weight matrix."""
    n2 = 0.0
    inner = 0.0
    for i in range(theta.size):
        n2 += theta[i] * theta[i]
        inner += theta[i] * rate[i]
    corr = inner / (n2 if n2 > 0.0 else 1.0) if (n2 >= bound and inner > 0.0) else 0.0
    n2 = 0.0
    for i in range(theta.size):
        v = theta[i] + dt * (rate[i] - corr * theta[i])
        out[i] = v
        n2 += v * v
    scale = np.sqrt(bound / (n2 if n2 > 0.0 else 1.0)) if n2 > bound else 1.0
    for i in range(theta.size):
        out[i] = out[i] * scale


_COMPILED: list = []  # [compiled update_loops or None], filled on first use


def _compiled_update():
    """numba's compilation of :func:`update_loops` (cached on disk), or None without numba.

    Compiled (or loaded from numba's cache) on first use: :meth:`NNRise.init` triggers
    it, so the first ``step`` of a real-time loop does not pay for it.
    """
    if not _COMPILED:
        try:
            import numba
        except ImportError:  # pragma: no cover - exercised where numba is absent
            _COMPILED.append(None)
        else:
            jit = numba.njit(cache=True, nogil=True, error_model="numpy")
            g = dict(globals())
            g["_projected_step"] = jit(_projected_step)
            fn = type(update_loops)(update_loops.__code__, g, "update_loops")
            _COMPILED.append(jit(fn))
    return _COMPILED[0]
