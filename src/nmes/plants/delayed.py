"""Uncertain nonlinear systems with an unknown constant state delay, (6-1), and (6-43).

    x_1' = x_2, ..., x_{n-1}' = x_n
    x_n' = f(x) + delta1(x) + g(x_tau) + delta2(x_tau) + d(t) + b u + w      (6-1)
    y    = x_1

Each x_i is in R^m; the state row is [x_1 (m), x_2 (m), ..., x_n (m)], so with n >= 2
the first m columns are the "angles" and the next m the "velocities" of the plant
interface. ``w`` is the simulator's additive disturbance on x_n' (zero by default).

The simulator supplies x(t - tau); before t = 0 it calls :meth:`StateDelayedPlant.history`,
a given function (the constant initial state unless another is passed).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from nmes.errors import ConfigError


class DelayedDynamics(Protocol):
    """The functions of (6-1); states are (B, n*m), outputs (B, m)."""

    n: int
    m: int
    b: float

    def f(self, x: np.ndarray) -> np.ndarray: ...
    def delta1(self, x: np.ndarray) -> np.ndarray: ...
    def g(self, x: np.ndarray, x_tau: np.ndarray) -> np.ndarray: ...
    def delta2(self, x_tau: np.ndarray) -> np.ndarray: ...
    def d(self, t: float) -> np.ndarray: ...


# Packed parameter rows of Example643 (the engine's plant law reads them by index).
FIELDS_643 = ("a_f", "a_g1", "a_g2", "d_amp", "b")
AF, AG1, AG2, DAMP, BU = range(len(FIELDS_643))


__inline__ = ("f_643", "delta1_643", "g_643", "delta2_643")


def f_643(x1, p):
    """f(x) = a_f sin x1 of (6-43)."""
    return p[AF] * np.sin(x1)


def delta1_643(x2):
    """delta1(x) = sin(5 x2) of (6-43)."""
    return np.sin(5.0 * x2)


def g_643(d1, x2, p):
    """g = a_g1 x1(t - tau)^2 + a_g2 cos x2(t) of (6-43) (the cosine not delayed)."""
    return p[AG1] * d1 * d1 + p[AG2] * np.cos(x2)


def delta2_643(d1):
    """delta2 = 0.5 x1(t - tau)^2 sin(2 x1(t - tau)) of (6-43)."""
    return 0.5 * d1 * d1 * np.sin(2.0 * d1)


def rhs_643(t, x1, x2, x3, x4, u, u1, w, d1, d2, d3, d4, p):
    """(6-1) with the functions of (6-43): x1' = x2, x2' = f + delta1 + g + delta2 + d +
    b u + w, with d1 = x1(t - tau) (see :class:`Example643`)."""
    top = ((((f_643(x1, p) + delta1_643(x2)) + g_643(d1, x2, p)) + delta2_643(d1))
           + p[DAMP] * np.sin(t)) + p[BU] * u + w
    return x2, top, 0.0 * x3, 0.0 * x4


@dataclass(frozen=True, slots=True, kw_only=True)
class Example643:
    """The simulation example (6-43) of ch. 6.5, with the readings of parameters.md.

    f = a_f sin x1; g = a_g1 x1(t - tau)^2 + a_g2 cos x2(t) (the cosine is not delayed
    as printed); delta1 = sin(5 x2); delta2 = 0.5 x1(t - tau)^2 sin(2 x1(t - tau)) (the
    printed "x^2" read as x1^2); d = 0.1 sin t; b = 1. The text calls the plant first
    order; it is second order (n = 2, m = 1). All values [seed].

    With Y1 = sin x1 and Y2 = [x1^2, cos x2] (Assumption 1), the true parameters are
    theta1 = a_f / b and theta2 = [a_g1, a_g2] / b (:meth:`theta`).
    """

    n: int = 2
    m: int = 1
    a_f: float = 0.5  # f coefficient [seed]
    a_g1: float = 0.2  # delayed quadratic coefficient of g [seed]
    a_g2: float = 2.0  # cosine coefficient of g [seed]
    d_amp: float = 0.1  # disturbance amplitude [seed]
    b: float = 1.0  # input gain [seed]

    engine_rhs = staticmethod(rhs_643)

    def packed(self, batch: int) -> np.ndarray:
        """Rows of :data:`FIELDS_643`, ``(5, B)``; each field a float or a (B,) array."""
        return np.stack([np.broadcast_to(np.asarray(getattr(self, k), dtype=float).reshape(-1),
                                         (batch,)) for k in FIELDS_643]).astype(float)

    # The terms for a batch of states (B, n m), from the functions the engine compiles.
    def _p(self, x):
        return self.packed(x.shape[0])[:, :, None]

    def f(self, x):
        return f_643(x[:, 0:1], self._p(x))

    def delta1(self, x):
        return delta1_643(x[:, 1:2])

    def g(self, x, x_tau):
        return g_643(x_tau[:, 0:1], x[:, 1:2], self._p(x))

    def delta2(self, x_tau):
        return delta2_643(x_tau[:, 0:1])

    def d(self, t):
        return np.array([[self.d_amp * np.sin(t)]])

    def theta(self) -> tuple[np.ndarray, np.ndarray]:
        """True (theta1, theta2) for the regressors :class:`SinX1` and :class:`X1SqCosX2`."""
        return np.array([self.a_f / self.b]), np.array([self.a_g1, self.a_g2]) / self.b


@dataclass(frozen=True, slots=True)
class SinX1:
    """Y1(x) = [sin x1] for (6-43), with analytic derivatives along x_d (m = 1, p = 1)."""

    p: int = 1

    def value(self, x):
        return np.array([[np.sin(x[0])]])

    def along(self, ref, n):
        yd, dyd, ddyd = ref[0, 0], ref[1, 0], ref[2, 0]
        Y = np.array([[np.sin(yd)]])
        dY = np.array([[np.cos(yd) * dyd]])
        ddY = np.array([[-np.sin(yd) * dyd**2 + np.cos(yd) * ddyd]])
        return Y, dY, ddY


@dataclass(frozen=True, slots=True)
class X1SqCosX2:
    """Y2(x) = [x1^2, cos x2] for (6-43), with analytic derivatives along x_d (p = 2)."""

    p: int = 2

    def value(self, x):
        return np.array([[x[0] ** 2, np.cos(x[1])]])

    def along(self, ref, n):
        y0, y1, y2, y3 = ref[0, 0], ref[1, 0], ref[2, 0], ref[3, 0]
        Y = np.array([[y0**2, np.cos(y1)]])
        dY = np.array([[2 * y0 * y1, -np.sin(y1) * y2]])
        ddY = np.array([[2 * y1**2 + 2 * y0 * y2, -np.cos(y1) * y2**2 - np.sin(y1) * y3]])
        return Y, dY, ddY


@dataclass(frozen=True, slots=True, kw_only=True)
class StateDelayedPlant:
    """A plant of the family (6-1) with a constant state delay ``tau_s`` (unknown to the
    controller). ``x0`` is the initial state (n*m,); ``history_fn(t) -> (n*m,)`` gives
    the state for t < 0 (default: the constant x0)."""

    dynamics: DelayedDynamics = field(default_factory=Example643)
    tau_s: float = 3.0  # s, the state delay [seed: 3 s and 10 s]
    x0: tuple[float, ...] | None = None  # initial state, zeros when omitted [guess]
    history_fn: Callable[[float], np.ndarray] | None = None

    def __post_init__(self):
        if self.dynamics.n < 2:
            raise ConfigError("plant.n", "the plant interface needs order n >= 2")
        if self.tau_s < 0:
            raise ConfigError("plant.tau_s", f"must be >= 0 (got {self.tau_s})")

    @property
    def n_q(self) -> int:
        return self.dynamics.m

    @property
    def n_u(self) -> int:
        return self.dynamics.m

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(
            f"x{i + 1}[{j}]" for i in range(self.dynamics.n) for j in range(self.dynamics.m)
        )

    input_unit: str = "1"

    @property
    def state_delay_s(self) -> float:
        return self.tau_s

    def _x0(self) -> np.ndarray:
        nx = self.dynamics.n * self.dynamics.m
        return np.zeros(nx) if self.x0 is None else np.asarray(self.x0, dtype=float)

    def initial_state(self, batch: int) -> np.ndarray:
        return np.tile(self._x0(), (batch, 1))

    def history(self, t: float, batch: int = 1) -> np.ndarray:
        """The given state before t = 0, shape (B, n*m)."""
        h = self._x0() if self.history_fn is None else np.asarray(self.history_fn(t), float)
        return np.broadcast_to(h, (batch, h.shape[-1])).copy()

    @property
    def engine_rhs(self):
        """The engine's plant law (only dynamics with a compiled form, e.g. (6-43)); the
        history before t = 0 is then the constant initial state."""
        if self.history_fn is not None:
            raise ConfigError("plant.history_fn", "the engine holds the initial state before "
                              "t = 0; a history function is not supported")
        if not hasattr(self.dynamics, "engine_rhs"):
            raise ConfigError("plant.dynamics", f"{type(self.dynamics).__name__} has no "
                              "compiled form (engine_rhs, packed)")
        return self.dynamics.engine_rhs

    def packed(self, batch: int) -> np.ndarray:
        return self.dynamics.packed(batch)

    def derivative(self, t, x, u, w, x_delayed):
        """(6-1): a chain of integrators driven by the delayed nonlinearities."""
        dyn = self.dynamics
        m = dyn.m
        xd = np.broadcast_to(x_delayed, x.shape)
        if hasattr(dyn, "engine_rhs"):  # the law the engine compiles, with numpy
            B, nx = x.shape
            z = np.zeros(B)
            c = [x[:, i] if i < nx else z for i in range(4)]
            dc = [xd[:, i] if i < nx else z for i in range(4)]
            f = dyn.engine_rhs(t, *c, u[:, 0], u[:, 0], w[:, 0], *dc, dyn.packed(B))
            return np.stack([np.broadcast_to(f[i], (B,)) for i in range(nx)], axis=1)
        top = dyn.f(x) + dyn.delta1(x) + dyn.g(x, xd) + dyn.delta2(xd) + dyn.d(t) + dyn.b * u + w
        return np.concatenate([x[:, m:], top], axis=1)
