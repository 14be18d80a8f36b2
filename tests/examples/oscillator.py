"""A worked example of a user plant and a user controller (docs/extending.md).

The plant is a damped oscillator driven by a torque, x'' = -k x - c x' + u + w; the
controller is a proportional law with a constant offset, u = kp (q_d - q) + u_0. Each is a
frozen dataclass that declares its law (one function over packed rows) and the
parameters the law reads; the engine compiles them into its tick, and ``step`` runs the
same law from Python.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nmes.controllers.base import LawController
from nmes.engine.layout import rows, stack_rows

K, C = 0, 1  # packed parameter rows of the plant


def oscillator_rhs(t, x, v, x2, x3, u, u1, w, d0, d1, d2, d3, p):
    """(x', v') of x'' = -k x - c x' + u + w; the unused states stay 0."""
    return v, -p[K] * x - p[C] * v + u + w, 0.0 * x2, 0.0 * x3


@dataclass(frozen=True, slots=True, kw_only=True)
class Oscillator:
    k: float | np.ndarray = 4.0  # 1/s^2, stiffness per unit inertia
    c: float | np.ndarray = 0.4  # 1/s, damping per unit inertia
    x0: float = 1.0  # initial position
    n_q: int = 1
    n_u: int = 1
    state_names: tuple = ("x", "v")
    input_unit: str = "1"
    state_delay_s: float = 0.0
    engine_rhs = staticmethod(oscillator_rhs)

    def packed(self, batch: int) -> np.ndarray:
        return stack_rows(rows(self.k, batch, 1, "plant.k"), rows(self.c, batch, 1, "plant.c"))

    def initial_state(self, batch: int) -> np.ndarray:
        x = np.zeros((batch, 2))
        x[:, 0] = self.x0
        return x

    def derivative(self, t, x, u, w, x_delayed):
        B = x.shape[0]
        f = oscillator_rhs(t, x[:, 0], x[:, 1], 0.0, 0.0, u[:, 0], u[:, 0], w[:, 0], 0, 0, 0, 0,
                           self.packed(B))
        return np.stack([f[0], f[1]], axis=1)


class OffsetPState(NamedTuple):
    n: np.ndarray  # (B, 1) samples taken (a state the law updates)


def offset_p_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """u = kp (q_d - q) + u_0 for subjects [b0, b0 + n); G rows kp, u_0; S the counter."""
    for i in range(n):
        b = b0 + i
        U[0, b] = G[0, b] * (ref[0] - Y[0, b]) + G[1, b]
        S[0, b] += 1.0


@dataclass(frozen=True, slots=True, kw_only=True)
class OffsetP(LawController):
    kp: float | np.ndarray  # command per rad
    u0: float | np.ndarray = 0.0  # constant offset
    law = staticmethod(offset_p_law)
    gain_fields = ("kp", "u0")  # the rows G the law reads, in order

    def init(self, batch, t0, y0, ref0):
        return OffsetPState(n=np.zeros((batch, 1)))
