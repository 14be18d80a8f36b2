"""Simulation results: arrays with the batch axis first, never squeezed."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, slots=True, kw_only=True)
class Result:
    """Samples at the control instants t_k = k dt.

    t: (T,) s. q, dq: (B, T, n) measured by nobody: the true joint angle (rad) and
    velocity (rad/s). q_meas: (B, T, n) what the sensor reported. q_des: (T, 5, n)
    the reference and its derivatives. u_cmd: (B, T, m) the controller's output;
    u_applied: (B, T, m) what the muscle/actuator received after limits, pulse hold and
    the physical delay. x: (B, T, n_x) full plant state. status: per subject,
    "completed" or "aborted: <reason>"; end_index: (B,) number of valid samples.
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_meas: np.ndarray
    q_des: np.ndarray
    u_cmd: np.ndarray
    u_applied: np.ndarray
    x: np.ndarray
    state_names: tuple[str, ...]
    input_unit: str
    status: list[str]
    end_index: np.ndarray
    extras: dict = field(default_factory=dict)

    @property
    def batch(self) -> int:
        return self.q.shape[0]

    @property
    def error(self) -> np.ndarray:
        """e1 = q_d - q (3-1), (B, T, n) rad."""
        return self.q_des[None, :, 0, :] - self.q
