"""The playback sequence, in numpy: sample min(round(t / dt), N - 1) of the values."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True, kw_only=True)
class Playback:
    values: np.ndarray
    dt: float
    n_out: int = 1
    unit: str = "V"
    needs_acceleration: bool = False

    def init(self, batch, t0, y0, ref0):
        return np.zeros((batch, self.n_out))

    def step(self, state, t, dt, y, ref):
        v = np.asarray(self.values, float)
        k = min(max(int(round(t / self.dt)), 0), v.shape[-1] - 1)
        col = v[..., k] if v.ndim == 2 else np.full(y.q.shape[0], v[k])
        return np.repeat(np.reshape(col, (-1, 1)), self.n_out, axis=1), state
