"""Delay line: the physical electromechanical delay, owned by the simulator (ch. 5.5)."""

from __future__ import annotations

import numpy as np


class DelayLine:
    """A ring buffer delaying a ``(B, m)`` signal by exactly ``d`` samples.

    ``push(u)`` stores the newest sample and returns the one pushed ``d`` calls ago
    (``initial`` before that), so ``d = 0`` is the identity. The buffer is owned by one
    simulation run; the simulator creates a fresh one per run.
    """

    def __init__(self, d: int, shape: tuple[int, ...], initial: float = 0.0):
        if d < 0:
            raise ValueError(f"delay: must be >= 0 samples (got {d})")
        self.d = d
        self._buf = np.full((d + 1, *shape), initial, dtype=float)
        self._i = 0

    def push(self, u: np.ndarray) -> np.ndarray:
        self._buf[self._i] = u
        out = self._buf[(self._i - self.d) % (self.d + 1)]
        self._i = (self._i + 1) % (self.d + 1)
        return out


def delay_samples(delay_s: float, dt: float) -> int:
    """Delay in whole control samples (rounded to the nearest: 76.4 ms at 1 kHz -> 76)."""
    if not (np.isfinite(delay_s) and delay_s >= 0):
        raise ValueError(f"sim.input_delay_s: must be a finite number >= 0 (got {delay_s})")
    return int(round(delay_s / dt))
