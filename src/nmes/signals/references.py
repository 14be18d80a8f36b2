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
    # the derivatives 1..4 of p, the constant ones as scalars (the same products)
    dp = [-3 * c * tt**2, -6 * c * tt, -6 * c, 0.0]
    g = [np.exp(-c * tt**3)]
    for n in range(N_DERIV - 1):
        g.append(sum(comb(n, j) * dp[j] * g[n - j] for j in range(n + 1)))
    out[0] = 1.0 - g[0]
    for k in range(1, N_DERIV):
        out[k] = -g[k]
    return out


def _per_joint(y: np.ndarray, n: int) -> np.ndarray:
    """``(T, 5, n)`` from the derivatives ``(5, T)`` shared by the n joints (one copy;
    np.repeat over the last axis took four times as long)."""
    return np.ascontiguousarray(np.broadcast_to(y.T[:, :, None], (y.shape[1], N_DERIV, n)))


_BINOM = np.array([[comb(k, j) for j in range(N_DERIV)] for k in range(N_DERIV)], dtype=float)


def _leibniz(w: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Derivatives 0..4 of w*f from those of w and f, each (5, T):
    (w f)^(k) = sum_j C(k, j) w^(j) f^(k-j), summed in the order of j.

    The j-th terms of every order k >= j are added at once (five numpy operations of
    three, not fifteen): the same products, added to each order in the same order."""
    out = np.zeros_like(f)
    for j in range(N_DERIV):
        out[j:] += (_BINOM[j:, j, None] * w[j]) * f[:N_DERIV - j]
    return out


class _SmoothStart:
    """q_d = q0 + w(t) (f(t) - q0) with the window w of :func:`_window_derivs`; a
    reference gives ``_f(t)`` (f - q0 and its derivatives, (5, T)), ``start`` (q0),
    ``window_c`` and ``n``."""

    __slots__ = ()

    def sample_many(self, ts) -> np.ndarray:
        t = np.atleast_1d(np.asarray(ts, dtype=float))
        y = self._f(t)
        c = self.window_c
        # Where exp(-c t^3) underflows to 0 (c t^3 >= 750), w = 1 and its derivatives
        # are 0 exactly, and the product rule returns f to the last bit: the window is
        # evaluated where it is still open only (the 30 s knee trial: t < 18.2 s). Past
        # c t^3 = 745 exp is already below the smallest double, so the bound is taken
        # as a time (no cube per sample), and sorted times (every trial's) as a slice.
        live = t < (750.0 / c) ** (1.0 / 3.0) if c > 0.0 else np.ones(t.size, bool)
        n_live = int(np.count_nonzero(live))
        if n_live == t.size:
            y = _leibniz(_window_derivs(t, c), y)
        elif n_live and live[n_live - 1] and not live[n_live:].any():
            y[:, :n_live] = _leibniz(_window_derivs(t[:n_live], c), y[:, :n_live])
        elif n_live:
            y[:, live] = _leibniz(_window_derivs(t[live], c), y[:, live])
        y[0] += self.start
        return _per_joint(y, self.n)

    def sample(self, t: float) -> np.ndarray:
        return self.sample_many(np.array([t]))[0]


@dataclass(frozen=True, slots=True, kw_only=True)
class SumOfSines(_SmoothStart):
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



# Degree-9 smoothstep: S(0)=0, S(1)=1, derivatives 1..4 vanish at both ends.
SMOOTHSTEP9 = np.polynomial.Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
_S9 = SMOOTHSTEP9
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
        return _per_joint(y, self.n)

    def sample(self, t: float) -> np.ndarray:
        return self.sample_many(np.array([t]))[0]


# Antiderivative of the smoothstep, I(x) = int_0^x S9; I(1) = 1/2 (S9 is point-symmetric).
_S9_INT = _S9.integ()


@dataclass(frozen=True, slots=True, kw_only=True)
class CycleSequence(_SmoothStart):
    """Successive full cycles of different periods: q_d = q0 + w(t)(offset - A cos phi(t) - q0).

    Read from ch. 3.3.2's "triple periodic trajectory with cycles of 2, 4, and 6 seconds"
    (Table 3-3: "Triple periodic (6, 4, 2) sec."): one cycle of each period in turn,
    each spanning the whole range offset +- A and starting at its bottom, repeating
    every sum(periods). The angular rate phi' steps from 2 pi / T_k to 2 pi / T_k+1 at
    each cycle boundary through a degree-9 smoothstep of width ``blend_s`` centred on
    the boundary, so q_d is C^4 (3-16); the blend is point-symmetric, so the phase
    still advances by exactly 2 pi per cycle on average and the extremes stay at
    offset +- A. w(t) is the smooth start of :class:`SumOfSines`.
    """

    offset: float  # rad
    amplitude: float  # rad
    periods: tuple[float, ...]  # s, in the order they are run
    blend_s: float = 0.5
    start: float = 0.0  # rad, q0
    window_c: float = 0.0  # 1/s^3
    n: int = 1

    def __post_init__(self):
        if not self.periods or any(not p > 0 for p in self.periods):
            raise ValueError("reference: periods must be a non-empty list of values > 0")
        if not 0 < self.blend_s <= min(self.periods):
            raise ValueError(f"reference.blend_s: must be in (0, {min(self.periods):g}] s, "
                             f"the shortest cycle (got {self.blend_s:g})")

    def _phase(self, t: np.ndarray) -> np.ndarray:
        """phi and its derivatives 1..4, shape (5, T)."""
        om = [2.0 * np.pi / p for p in self.periods]
        ph = np.zeros((N_DERIV, t.size))
        ph[0] = om[0] * t
        ph[1] = om[0]
        t_max = max(float(t.max(initial=0.0)), 0.0)
        n_super = int(np.ceil(t_max / sum(self.periods))) + 1
        w, tb = self.blend_s, 0.0
        for _ in range(n_super):
            for i in range(len(om)):
                tb += self.periods[i]
                jump = om[(i + 1) % len(om)] - om[i]
                if jump == 0.0:
                    continue
                if tb - w / 2 > t_max:  # this blend and every later one start after t
                    return ph
                x = (t - (tb - w / 2)) / w
                # int of the rate step: w I(x) inside, w/2 + (t - tb - w/2) after.
                if x.min(initial=1.0) >= 1.0:  # past the blend at every t: the same sums
                    ph[0] += jump * ((x - 1.0) * w + 0.5 * w)
                    ph[1] += jump * _S9(1.0)
                    continue
                xc = np.clip(x, 0.0, 1.0)
                inside = (x > 0.0) & (x < 1.0)
                ph[0] += jump * np.where(x >= 1.0, (x - 1.0) * w + 0.5 * w, w * _S9_INT(xc))
                ph[1] += jump * _S9(xc)
                for d in range(2, N_DERIV):
                    ph[d] += np.where(inside, jump * _S9_DERIVS[d - 1](xc) / w ** (d - 1), 0.0)
        return ph

    def _f(self, t: np.ndarray) -> np.ndarray:
        p = self._phase(t)
        a = self.amplitude
        s, c = np.sin(p[0]), np.cos(p[0])
        g1, g2, g3, g4 = a * s, a * c, -a * s, -a * c  # derivatives of -A cos(phi)
        f = np.zeros((N_DERIV, t.size))
        f[0] = self.offset - self.start - a * c
        f[1] = g1 * p[1]
        f[2] = g2 * p[1] ** 2 + g1 * p[2]
        f[3] = g3 * p[1] ** 3 + 3 * g2 * p[1] * p[2] + g1 * p[3]
        f[4] = (g4 * p[1] ** 4 + 6 * g3 * p[1] ** 2 * p[2]
                + g2 * (3 * p[2] ** 2 + 4 * p[1] * p[3]) + g1 * p[4])
        return f



def periods_to_omegas(periods_s) -> tuple[float, ...]:
    return tuple(2.0 * np.pi / float(p) for p in periods_s)
