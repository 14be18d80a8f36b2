"""A constant command (zero by default): the open-loop reference point for metrics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True, kw_only=True)
class Constant:
    """Commands ``value`` on every channel at every sample (no feedback)."""

    value: float = 0.0
    dt: float
    n_out: int = 1
    unit: str = "V"
    needs_acceleration: bool = False

    def init(self, batch, t0, y0, ref0):
        return np.zeros((batch, self.n_out))

    def step(self, state, t, dt, y, ref):
        return np.full((y.q.shape[0], self.n_out), float(self.value)), state
