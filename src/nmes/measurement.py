"""What a controller sees at a sample time, shared by sensors, controllers and hardware."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

N_DERIV = 5  # rows of a reference sample: q_d, q_d', q_d'', q_d''', q_d''''


class Measurement(NamedTuple):
    """What a controller may see at a sample time.

    q, dq: measured joint angle (rad) and velocity (rad/s), each ``(B, n)``.
    ddq: measured acceleration (rad/s^2), ``(B, n)``; NaN unless the sensor model is
    asked for it (only the fatigue backstepping controller of ch. 4 needs it).
    """

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray

    def rows(self) -> np.ndarray:
        """The engine's packed form ``(3 n, B)``: q rows, then q', then q''."""
        return np.ascontiguousarray(np.concatenate(
            [np.asarray(a, dtype=float).T for a in self], axis=0))

    @classmethod
    def from_rows(cls, Y: np.ndarray, n: int) -> Measurement:
        return cls(Y[:n].T.copy(), Y[n: 2 * n].T.copy(), Y[2 * n: 3 * n].T.copy())
