"""A constant command (zero by default): the open-loop reference point for metrics.

Its gain rows are the commands themselves, one row per channel, so the same law also
applies an action set from outside between ticks (:class:`nmes.engine.build.Session`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nmes.controllers.base import LawController


def constant_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """U_j = G_j: channel j commands gain row j (no feedback)."""
    for j in range(U.shape[0]):
        for i in range(n):
            U[j, b0 + i] = G[j, b0 + i]


@dataclass(frozen=True, slots=True, kw_only=True)
class Constant(LawController):
    """Commands ``value`` on every channel at every sample (no feedback)."""

    value: float = 0.0
    law = staticmethod(constant_law)

    def gains(self, batch: int) -> np.ndarray:
        v = np.broadcast_to(np.asarray(self.value, dtype=float).reshape(-1), (batch,))
        return np.ascontiguousarray(np.broadcast_to(v, (self.n_out, batch)))

    def init(self, batch, t0, y0, ref0):
        return np.zeros((batch, 0))
