"""The playback sequence, in numpy: sample min(round(t / dt), N - 1) of the values, 0 from
the first sample at which an angle has risen ``stop_rise`` above its start."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True, kw_only=True)
class Playback:
    values: np.ndarray
    dt: float
    stop_rise: float = np.inf
    n_out: int = 1
    unit: str = "V"
    needs_acceleration: bool = False

    def init(self, batch, t0, y0, ref0):
        return (np.array(np.broadcast_to(y0.q, (batch, np.shape(y0.q)[-1]))),
                np.zeros(batch, dtype=bool))

    def step(self, state, t, dt, y, ref):
        q0, stopped = state
        stopped = stopped | np.any(y.q - q0 >= self.stop_rise, axis=1)
        v = np.asarray(self.values, float)
        k = min(max(int(round(t / self.dt)), 0), v.shape[-1] - 1)
        col = v[..., k] if v.ndim == 2 else np.full(y.q.shape[0], v[k])
        col = np.where(stopped, 0.0, col)
        return np.repeat(np.reshape(col, (-1, 1)), self.n_out, axis=1), (q0, stopped)
