"""A numpy delay line (reference for the engine's ring buffer)."""

from __future__ import annotations

import numpy as np


class DelayLine:
    """A ring buffer delaying a ``(B, m)`` signal by ``d`` samples, per subject.

    ``d`` is an int or a ``(B,)`` integer array (subjects with different
    electromechanical delays). ``push(u)`` stores the newest sample and returns, for each
    subject b, the one pushed ``d[b]`` calls ago (``initial`` before that), so ``d = 0``
    is the identity. The buffer is owned by one simulation run.
    """

    def __init__(self, d, shape: tuple[int, ...], initial: float = 0.0):
        d_arr = np.asarray(d)
        if d_arr.dtype.kind not in "iu" or np.any(d_arr < 0):
            raise ValueError(f"delay: must be whole samples >= 0 (got {d})")
        self.d = d_arr
        self.n = int(d_arr.max()) + 1
        self._buf = np.full((self.n, *shape), initial, dtype=float)
        self._i = 0
        self._uniform = d_arr.ndim == 0
        if not self._uniform:
            self._rows = np.arange(shape[0])

    def push(self, u: np.ndarray) -> np.ndarray:
        self._buf[self._i] = u
        if self._uniform:
            out = self._buf[(self._i - int(self.d)) % self.n]
        else:
            out = self._buf[(self._i - self.d) % self.n, self._rows]
        self._i = (self._i + 1) % self.n
        return out
