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

from dataclasses import dataclass, field

import numpy as np

from nmes.engine import jit

N_DERIV = 5
# The longest time a reference is sampled at (s, 11.6 days): within it the engine's sine
# is accurate to about an ulp for any rate below 100 rad/s (its argument below 1e8).
T_MAX_S = 1e6


def window_law(t, c, f0, f1, f2, f3, f4):
    """Derivatives 0..4 of w f from those of f, with w(t) = 1 - exp(-c t^3).

    The window's derivatives follow from g = exp(p), p = -c t^3:
    g^(n+1) = sum_j C(n, j) p^(j+1) g^(n-j), and w = 1 - g, w^(k) = -g^(k) (k >= 1);
    the product by the rule of Leibniz, (w f)^(k) = sum_j C(k, j) w^(j) f^(k-j).
    Where exp(-c t^3) is 0 (c t^3 > 745.2) w = 1, its derivatives are 0 and f comes
    back to the last bit. Before t = 0 the window is closed (q_d = q0).
    """
    tt = np.maximum(t, 0.0)
    p1 = -3.0 * c * tt * tt  # the derivatives 1..3 of p (the 4th is 0)
    p2 = -6.0 * c * tt
    p3 = -6.0 * c
    g0 = np.exp(-c * (tt * tt * tt))
    g1 = p1 * g0
    g2 = p1 * g1 + p2 * g0
    g3 = p1 * g2 + 2.0 * p2 * g1 + p3 * g0
    g4 = p1 * g3 + 3.0 * p2 * g2 + 3.0 * p3 * g1
    w0 = 1.0 - g0
    return (w0 * f0,
            w0 * f1 - g1 * f0,
            w0 * f2 - 2.0 * g1 * f1 - g2 * f0,
            w0 * f3 - 3.0 * g1 * f2 - 3.0 * g2 * f1 - g3 * f0,
            w0 * f4 - 4.0 * g1 * f3 - 6.0 * g2 * f2 - 4.0 * g3 * f1 - g4 * f0)


def window_into(t, c, y):
    """:func:`window_law` applied in place to the derivatives ``y`` (5, T) at times t."""
    for i in range(t.shape[0]):
        r = window_law(t[i], c, y[0, i], y[1, i], y[2, i], y[3, i], y[4, i])
        y[0, i] = r[0]
        y[1, i] = r[1]
        y[2, i] = r[2]
        y[3, i] = r[3]
        y[4, i] = r[4]
    return 0


def sines_into(t, base, coef, omegas, phases, y):
    """Derivatives 0..4 of base + sum_j A_j sin(omega_j t + phase_j) into ``y`` (5, T);
    ``coef`` (J, 5) holds A_j omega_j^k. The samples are the inner loop, so it
    vectorises (a sample's sine and cosine share their range reduction)."""
    n = t.shape[0]
    for i in range(n):
        y[0, i] = base
        y[1, i] = 0.0
        y[2, i] = 0.0
        y[3, i] = 0.0
        y[4, i] = 0.0
    for j in range(omegas.shape[0]):
        om = omegas[j]
        ph = phases[j]
        a0, a1, a2, a3, a4 = coef[j, 0], coef[j, 1], coef[j, 2], coef[j, 3], coef[j, 4]
        for i in range(n):
            arg = om * t[i] + ph
            s = np.sin(arg)
            co = np.cos(arg)
            y[0, i] += a0 * s
            y[1, i] += a1 * co
            y[2, i] -= a2 * s
            y[3, i] -= a3 * co
            y[4, i] += a4 * s
    return 0


__inline__ = ("window_law",)


def _per_joint(y: np.ndarray, n: int) -> np.ndarray:
    """``(T, 5, n)`` from the derivatives ``(5, T)`` shared by the n joints (one copy;
    np.repeat over the last axis took four times as long, and for one joint a plain
    transposed copy takes 0.6 x the time of a broadcast one)."""
    if n == 1:
        return np.ascontiguousarray(y.T)[:, :, None]
    return np.ascontiguousarray(np.broadcast_to(y.T[:, :, None], (y.shape[1], N_DERIV, n)))


class _SmoothStart:
    """q_d = q0 + w(t) (f(t) - q0) with the window w of :func:`window_law`; a reference
    gives ``_f(t)`` (f - q0 and its derivatives, (5, T)), ``start`` (q0), ``window_c``
    and ``n``.

    The window and the sums of sines are compiled (:func:`nmes.engine.jit.compiled`,
    with the engine's sine, cosine and exponential), so every caller (the engine's
    inputs, a plot, the real-time loop) gets the same samples, fast.
    """

    __slots__ = ()

    def sample_many(self, ts) -> np.ndarray:
        t = np.ascontiguousarray(np.atleast_1d(np.asarray(ts, dtype=float)))
        if t.ndim != 1:
            raise ValueError(f"reference: times must be a number or a 1-D array (got shape "
                             f"{t.shape})")
        if t.size and not np.abs(t).max() <= T_MAX_S:  # NaN fails the test as well
            raise ValueError(f"reference: times must be finite and within +-{T_MAX_S:g} s "
                             f"(got {t[~(np.abs(t) <= T_MAX_S)][0]:g})")
        y = self._f(t)
        if self.window_c != 0.0:
            jit.compiled(window_into)(t, float(self.window_c), y)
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
    # (omega, phase, A omega^k) as read-only arrays, made once (they were made for every
    # time block)
    _arrays: tuple = field(default=(), init=False, repr=False, compare=False)

    def __post_init__(self):
        if len(self.amplitudes) != len(self.omegas):
            raise ValueError("reference: amplitudes and periods must have the same length")
        if self.phases and len(self.phases) != len(self.omegas):
            raise ValueError("reference: phases must match the periods in length")
        om = np.array(self.omegas, dtype=float)
        ph = np.array(self.phases or (0.0,) * len(self.omegas), dtype=float)
        coef = np.array([[a * w**k for k in range(N_DERIV)]
                         for a, w in zip(self.amplitudes, self.omegas, strict=True)],
                        dtype=float).reshape(len(self.omegas), N_DERIV)
        for a in (om, ph, coef):
            a.flags.writeable = False
        object.__setattr__(self, "_arrays", (om, ph, coef))

    def _f(self, t: np.ndarray) -> np.ndarray:
        om, ph, coef = self._arrays
        f = np.empty((N_DERIV, t.size))
        jit.compiled(sines_into)(t, float(self.offset - self.start), coef, om, ph, f)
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
