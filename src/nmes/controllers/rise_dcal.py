"""RISE feedback with desired-compensation adaptation (DCAL) for unknown state delays, ch. 6.

Plant class (6-1): x_n' = f(x) + delta1(x) + g(x_tau) + delta2(x_tau) + d + b u, y = x1,
with b^-1 f = Y1(x) theta1 and b^-1 g = Y2(x) theta2 (Assumption 1).

Errors (note the sign: ch. 6 uses e1 = y - y_d, the opposite of ch. 3 and 5):

    e1 = y - y_d                                   (6-2)
    e2 = e1' + alpha1 e1                           (6-3)
    e_i = e_{i-1}' + alpha_{i-1} e_{i-1} + e_{i-2} (6-4)
    r  = e_n' + alpha_n e_n                        (6-5)   (not measurable)

Control:

    u      = -Y1(x_d) th1^ - Y2(x_d) th2^ - mu                         (6-13)
    mu'    = (k_s + 1) r + beta sgn(e_n),  mu(0) = 0                   (6-14)
    th_i^' = Gamma_i Y_i'^T(x_d) r                                     (6-15a)

r is not available, so both integrals are implemented in the integration-by-parts form
of the text, which needs only e_n:

    mu(t)    = (k_s+1) (e_n(t) - e_n(0)) + int_0^t (k_s+1) alpha_n e_n + beta sgn(e_n)
    th_i^(t) = th_i^(0) + Gamma_i [Y_i'^T(x_d) e_n]_0^t
               - Gamma_i int_0^t (Y_i''^T(x_d) e_n - alpha_n Y_i'^T(x_d) e_n)

The regressors are evaluated on the desired state x_d = [y_d, y_d', ..., y_d^(n-1)] only,
so the update laws never see the unknown delay: the constructor takes no delay.

The integrals use the rectangle rule with the current sample, advanced before the
command is formed. Orders n = 2 and n = 3 are supported (n = 3 reads y'' from
``Measurement.ddq`` and sets ``needs_acceleration``); the regressors' second time
derivative along x_d needs y_d^(n+1), and a reference sample carries four derivatives.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np

from nmes.controllers.base import LawController, Measurement, sgn
from nmes.engine.layout import stack_rows
from nmes.errors import ConfigError


class Regressor(Protocol):
    """A known regression matrix Y(x): state (n*m,) -> (m, p) (Assumption 1 of ch. 6).

    ``x`` stacks [x1 (m), x2 (m), ..., xn (m)]. Implement ``along(ref, n)`` to give
    Y, Y', Y'' along the desired trajectory analytically; otherwise
    :func:`regressor_along` differentiates ``value`` numerically.
    """

    p: int

    def value(self, x: np.ndarray) -> np.ndarray: ...


def desired_state(ref: np.ndarray, n: int, shift: int = 0) -> np.ndarray:
    """x_d = [y_d^(shift), ..., y_d^(n-1+shift)] flattened, from a (5, m) reference sample."""
    return np.asarray(ref[shift : shift + n]).reshape(-1)


def regressor_along(reg, ref: np.ndarray, n: int, h: float = 1e-3):
    """Y(x_d), dY/dt and d2Y/dt2 along the desired trajectory, each (m, p).

    Uses ``reg.along(ref, n)`` when the regressor provides it. Otherwise the time
    derivatives of Y(x_d(t)) are taken by central differences along the Taylor curve
    c(s) = x_d + s x_d' + s^2/2 x_d'', whose first two derivatives at s = 0 equal those
    of x_d(t + s); the error is O(h^2).
    """
    if hasattr(reg, "along"):
        return reg.along(ref, n)
    x0 = desired_state(ref, n)
    x1 = desired_state(ref, n, 1)
    x2 = desired_state(ref, n, 2)

    def c(s):
        return x0 + s * x1 + 0.5 * s * s * x2

    Yp, Y0, Ym = reg.value(c(h)), reg.value(x0), reg.value(c(-h))
    return Y0, (Yp - Ym) / (2 * h), (Yp - 2 * Y0 + Ym) / (h * h)


def _along_many(reg, refs: np.ndarray, n: int) -> list[np.ndarray]:
    """:func:`regressor_along` for every sample of ``refs`` (T, 5, m): Y, Y', Y'' as
    three (T, m p) arrays.

    A regressor's ``along`` is elementwise numpy, so it is evaluated once with the
    samples on a last axis (a 40 s trial's 40,000 samples took 0.5 s one by one); when
    it does not broadcast that way (or there is no ``along``), sample by sample."""
    T = refs.shape[0]
    if hasattr(reg, "along") and T > 1:
        out = [np.asarray(a, dtype=float) for a in reg.along(np.moveaxis(refs, 0, -1), n)]
        if all(a.ndim == 3 and a.shape[-1] == T for a in out):
            return [a.reshape(-1, T).T for a in out]
    per = [regressor_along(reg, r, n) for r in refs]
    return [np.asarray([np.reshape(x[i], -1) for x in per], dtype=float).reshape(T, -1)
            for i in range(3)]


def filtered_error_coefficients(alphas) -> np.ndarray:
    """Coefficients a_j with e_n = sum_j a_j e1^(j), j = 0..n-1, from (6-3), (6-4), (6-6)."""
    n = len(alphas)
    polys = [np.array([1.0])]
    if n >= 2:
        polys.append(np.array([alphas[0], 1.0]))
    for i in range(2, n):
        prev, prev2 = polys[i - 1], polys[i - 2]
        new = np.zeros(i + 1)
        new[1:] += prev  # derivative shifts up
        new[: prev.size] += alphas[i - 1] * prev
        new[: prev2.size] += prev2
        polys.append(new)
    return polys[n - 1]


class DcalState(NamedTuple):
    en0: np.ndarray  # (B, m) e_n(0)
    mu_int: np.ndarray  # (B, m) int_0^t (k_s+1) alpha_n e_n + beta sgn(e_n)
    b1_0: np.ndarray  # (B, p1) Y1'^T(x_d(0)) e_n(0)
    b2_0: np.ndarray  # (B, p2)
    th1_int: np.ndarray  # (B, p1) int_0^t Y1''^T e_n - alpha_n Y1'^T e_n
    th2_int: np.ndarray  # (B, p2)
    theta1: np.ndarray  # (B, p1) current estimate th1^ (Fig. 6-3)
    theta2: np.ndarray  # (B, p2)


def _gain_matrix(G, p: int) -> np.ndarray:
    G = np.asarray(G, dtype=float)
    if G.ndim == 0:
        return G * np.eye(p)
    if G.ndim == 1:
        return np.diag(G)
    return G


# Gain rows: ks, beta, the order n, the coefficients a_0..a_2 of e_n (6-6), alpha_n,
# p1, p2, Gamma1 (p1 p1), Gamma2 (p2 p2), theta1(0) (p1), theta2(0) (p2). State rows:
# the fields of DcalState in order (m = 1). The reference row carries the features
# Y_i, Y_i', Y_i'' along x_d for i = 1, 2 (p_i each), after the 5 derivatives of y_d.
G_KS, G_BETA, G_ORDER, G_A0, G_AN, G_P1, G_P2, G_GAM = 0, 1, 2, 3, 6, 7, 8, 9


def dcal_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """(6-2)...(6-6), (6-13)...(6-15) in the integration-by-parts form (one output)."""
    p1 = int(G[G_P1, b0])
    p2 = int(G[G_P2, b0])
    order = int(G[G_ORDER, b0])
    g2 = G_GAM + p1 * p1
    gt1 = g2 + p2 * p2
    gt2 = gt1 + p1
    # state offsets: en0, mu_int (1 each), then b_i(0), the theta_i integrals and theta_i
    # for i = 1, 2 (p_i each): b1_0 at 2, b2_0, th1_int, th2_int, theta1, theta2
    s_b1, s_b2 = 2, 2 + p1
    s_i1, s_i2 = s_b2 + p2, s_b2 + p2 + p1
    s_t1, s_t2 = s_i2 + p2, s_i2 + p2 + p1
    # feature offsets in ref, after the 5 derivatives: Y1, dY1, ddY1 (p1 each), then Y2,
    # dY2, ddY2 (p2 each)
    f_y1, f_d1, f_dd1 = 5, 5 + p1, 5 + 2 * p1
    f_y2, f_d2, f_dd2 = 5 + 3 * p1, 5 + 3 * p1 + p2, 5 + 3 * p1 + 2 * p2
    for i in range(n):
        b = b0 + i
        en = 0.0 + G[G_A0, b] * (Y[0, b] - ref[0])  # (6-6) with e1 = y - y_d (6-2)
        en = en + G[G_A0 + 1, b] * (Y[1, b] - ref[1])
        if order == 3:
            en = en + G[G_A0 + 2, b] * (Y[2, b] - ref[2])
        an = G[G_AN, b]
        k1 = G[G_KS, b] + 1.0
        mu_int = S[1, b] + dt * (k1 * an * en + G[G_BETA, b] * sgn(en))  # (6-14)
        S[1, b] = mu_int
        mu = k1 * (en - S[0, b]) + mu_int
        u = 0.0
        for p in range(p1):
            S[s_i1 + p, b] = S[s_i1 + p, b] + dt * (en * ref[f_dd1 + p] - an * (en * ref[f_d1 + p]))
        for p in range(p2):
            S[s_i2 + p, b] = S[s_i2 + p, b] + dt * (en * ref[f_dd2 + p] - an * (en * ref[f_d2 + p]))
        for p in range(p1):  # (6-15a) by parts
            th = G[gt1 + p, b]
            for q in range(p1):
                v = (en * ref[f_d1 + q] - S[s_b1 + q, b]) - S[s_i1 + q, b]
                th += v * G[G_GAM + p * p1 + q, b]
            S[s_t1 + p, b] = th
        for p in range(p2):
            th = G[gt2 + p, b]
            for q in range(p2):
                v = (en * ref[f_d2 + q] - S[s_b2 + q, b]) - S[s_i2 + q, b]
                th += v * G[g2 + p * p2 + q, b]
            S[s_t2 + p, b] = th
        y1 = 0.0
        for p in range(p1):
            y1 += S[s_t1 + p, b] * ref[f_y1 + p]
        y2 = 0.0
        for p in range(p2):
            y2 += S[s_t2 + p, b] * ref[f_y2 + p]
        u = (-y1 - y2) - mu  # (6-13)
        U[0, b] = u


__inline__ = ("sgn",)


@dataclass(frozen=True, slots=True, kw_only=True)
class RiseDcal(LawController):
    """RISE + DCAL controller (6-13)...(6-15), constructed without the state delay.

    ``alphas`` = (alpha_1, ..., alpha_n) fixes the order n; Gamma_i may be a float, a
    diagonal (p_i,) or a (p_i, p_i) matrix; theta_i0 are the initial estimates.
    """

    ks: float  # (6-14)
    beta: float  # (6-14)
    alphas: tuple[float, ...]  # (6-3)...(6-5)
    gamma1: float | np.ndarray  # (6-15a)
    gamma2: float | np.ndarray
    regressor1: Regressor
    regressor2: Regressor
    theta1_0: np.ndarray | None = field(default=None)  # (p1,), zeros when omitted
    theta2_0: np.ndarray | None = field(default=None)  # (p2,)
    unit: str = "1"
    law = staticmethod(dcal_law)

    def gains(self, batch: int) -> np.ndarray:
        if self.n_out != 1:
            raise ConfigError("controller.n_out", "the RISE + DCAL law is written for one output")
        p1, p2 = self.regressor1.p, self.regressor2.p
        a = np.zeros(3)
        a[: self.order] = filtered_error_coefficients(self.alphas)
        t1 = np.zeros(p1) if self.theta1_0 is None else np.asarray(self.theta1_0, float)
        t2 = np.zeros(p2) if self.theta2_0 is None else np.asarray(self.theta2_0, float)
        col = np.concatenate([[self.order], a, [self.alphas[-1], p1, p2],
                              _gain_matrix(self.gamma1, p1).reshape(-1),
                              _gain_matrix(self.gamma2, p2).reshape(-1), t1, t2])
        # ks and beta may differ per subject (a gain search over a population)
        return stack_rows(self.field_rows(("ks", "beta"), batch),
                          np.repeat(col[:, None], batch, axis=1))

    def features(self, refs: np.ndarray) -> np.ndarray:
        """Y_i, Y_i', Y_i'' along x_d (i = 1, 2), each flattened, per reference sample."""
        n = self.order
        parts = [*_along_many(self.regressor1, refs, n), *_along_many(self.regressor2, refs, n)]
        return np.ascontiguousarray(np.concatenate(parts, axis=1), dtype=float)

    def __post_init__(self):
        n = len(self.alphas)
        if n not in (2, 3):
            raise ConfigError("controller.alphas", f"order n must be 2 or 3 (got {n})")
        if n == 3 and not self.needs_acceleration:
            object.__setattr__(self, "needs_acceleration", True)

    @property
    def order(self) -> int:
        return len(self.alphas)

    def e_n(self, y: Measurement, ref: np.ndarray) -> np.ndarray:
        """The measurable e_n of (6-6) from y, y', (y'') and the reference."""
        derivs = [y.q - ref[0], y.dq - ref[1]]
        if self.order == 3:
            derivs.append(y.ddq - ref[2])
        a = filtered_error_coefficients(self.alphas)
        return sum(a[j] * derivs[j] for j in range(self.order))

    def _along(self, ref):
        n = self.order
        return regressor_along(self.regressor1, ref, n), regressor_along(self.regressor2, ref, n)

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray) -> DcalState:
        m = self.n_out
        en0 = np.broadcast_to(self.e_n(y0, ref0), (batch, m)).copy()
        (_, dY1, _), (_, dY2, _) = self._along(ref0)
        p1, p2 = self.regressor1.p, self.regressor2.p
        t1 = np.zeros(p1) if self.theta1_0 is None else np.asarray(self.theta1_0, float)
        t2 = np.zeros(p2) if self.theta2_0 is None else np.asarray(self.theta2_0, float)
        return DcalState(
            en0=en0,
            mu_int=np.zeros((batch, m)),
            b1_0=en0 @ dY1,
            b2_0=en0 @ dY2,
            th1_int=np.zeros((batch, p1)),
            th2_int=np.zeros((batch, p2)),
            theta1=np.broadcast_to(t1, (batch, p1)).copy(),
            theta2=np.broadcast_to(t2, (batch, p2)).copy(),
        )
