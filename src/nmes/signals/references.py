"""Desired trajectories with analytic derivatives up to the 4th.

RISE's analysis needs q_d''' and q_d'''' bounded (3-16), the NN feedforward takes
q_d'' as an input (3-54), and DCAL needs y_d up to its (n+2)-th derivative (Assumption
4 of ch. 6), so every reference returns exact derivatives 0..4, never finite
differences. ``sample(t)`` returns an array ``(5, n)``: row k is the k-th derivative
(rad/s^k); ``sample_many(ts)`` returns ``(T, 5, n)``.

Every knee reference starts smoothly from rest: q_d(0) is the start angle and
q_d'(0) = q_d''(0) = 0, so the controller starts from zero error.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb

import numpy as np

N_DERIV = 5


def _window_derivs(t: np.ndarray, c: float) -> np.ndarray:
    """Derivatives 0..4 of w(t) = 1 - exp(-c t^3), shape (5, T).

    With g = exp(p), p = -c t^3, g^(n+1) = sum_j C(n, j) p^(j+1) g^(n-j).
    c = 0 means no window (w = 1).
    """
    out = np.zeros((N_DERIV, t.size))
    if c == 0.0:
        out[0] = 1.0
        return out
    tt = np.maximum(t, 0.0)
    dp = [-3 * c * tt**2, -6 * c * tt, -6 * c * np.ones_like(tt), np.zeros_like(tt)]
    g = [np.exp(-c * tt**3)]
    for n in range(N_DERIV - 1):
        g.append(sum(comb(n, j) * dp[j] * g[n - j] for j in range(n + 1)))
    out[0] = 1.0 - g[0]
    for k in range(1, N_DERIV):
        out[k] = -g[k]
    return out


def _leibniz(w: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Derivatives 0..4 of w*f from those of w and f, each (5, T)."""
    out = np.zeros_like(f)
    for k in range(N_DERIV):
        out[k] = sum(comb(k, j) * w[j] * f[k - j] for j in range(k + 1))
    return out


@dataclass(frozen=True, slots=True, kw_only=True)
class SumOfSines:
    """q_d = q0 + w(t) (offset + sum_i A_i sin(omega_i t + phase_i) - q0) on n joints.

    w(t) = 1 - exp(-c t^3) starts the motion smoothly from q0 (c = 0: no window).
    The robot's 20 sin(1.5 t)(1 - exp(-0.01 t^3)) deg of ch. 5.4 is q0 = offset = 0,
    A = 20 deg, omega = 1.5 rad/s, c = 0.01 1/s^3.
    """

    offset: float  # rad
    amplitudes: tuple[float, ...]  # rad
    omegas: tuple[float, ...]  # rad/s
    phases: tuple[float, ...] = ()
    start: float = 0.0  # rad, q0
    window_c: float = 0.0  # 1/s^3
    n: int = 1

    def __post_init__(self):
        if len(self.amplitudes) != len(self.omegas):
            raise ValueError("reference: amplitudes and periods must have the same length")
        if self.phases and len(self.phases) != len(self.omegas):
            raise ValueError("reference: phases must match the periods in length")

    def _f(self, t: np.ndarray) -> np.ndarray:
        f = np.zeros((N_DERIV, t.size))
        f[0] = self.offset - self.start
        phases = self.phases or (0.0,) * len(self.omegas)
        for a, om, ph in zip(self.amplitudes, self.omegas, phases, strict=True):
            arg = om * t + ph
            s, c = np.sin(arg), np.cos(arg)
            f[0] += a * s
            f[1] += a * om * c
            f[2] -= a * om**2 * s
            f[3] -= a * om**3 * c
            f[4] += a * om**4 * s
        return f

    def sample_many(self, ts) -> np.ndarray:
        t = np.atleast_1d(np.asarray(ts, dtype=float))
        y = _leibniz(_window_derivs(t, self.window_c), self._f(t))
        y[0] += self.start
        return np.repeat(y.T[:, :, None], self.n, axis=2)

    def sample(self, t: float) -> np.ndarray:
        return self.sample_many(np.array([t]))[0]


# Degree-9 smoothstep: S(0)=0, S(1)=1, derivatives 1..4 vanish at both ends.
_S9 = np.polynomial.Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
_S9_DERIVS = [_S9.deriv(k) if k else _S9 for k in range(N_DERIV)]


@dataclass(frozen=True, slots=True, kw_only=True)
class SmoothSteps:
    """Steps from ``start`` of heights ``steps`` beginning at ``times`` (rad, s).

    Each step is a degree-9 smoothstep lasting ``rise_s``, so q_d is C^4 as RISE
    requires (3-16); used for the step and load-change trials of Fig. 3-6 / Table 3-6.
    """

    start: float
    steps: tuple[float, ...]
    times: tuple[float, ...]
    rise_s: float = 1.0
    n: int = 1

    def __post_init__(self):
        if len(self.steps) != len(self.times):
            raise ValueError("reference: steps and times must have the same length")
        if not self.rise_s > 0:
            raise ValueError("reference.rise_s: must be > 0")

    def sample_many(self, ts) -> np.ndarray:
        t = np.atleast_1d(np.asarray(ts, dtype=float))
        y = np.zeros((N_DERIV, t.size))
        y[0] = self.start
        for h, t0 in zip(self.steps, self.times, strict=True):
            x = np.clip((t - t0) / self.rise_s, 0.0, 1.0)
            inside = (t > t0) & (t < t0 + self.rise_s)
            y[0] += h * _S9_DERIVS[0](x)
            for k in range(1, N_DERIV):
                y[k] += np.where(inside, h * _S9_DERIVS[k](x) / self.rise_s**k, 0.0)
        return np.repeat(y.T[:, :, None], self.n, axis=2)

    def sample(self, t: float) -> np.ndarray:
        return self.sample_many(np.array([t]))[0]


def periods_to_omegas(periods_s) -> tuple[float, ...]:
    return tuple(2.0 * np.pi / float(p) for p in periods_s)
