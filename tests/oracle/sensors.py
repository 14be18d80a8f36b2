"""Angle sensor models: what the controller sees of the joint.

A sensor is pure like a controller: ``init(batch, q0) -> state`` and
``read(state, q, dq, ddq, noise, dt) -> (Measurement, state)``. ``noise`` is a
``(B, n)`` draw of standard normals supplied by the simulator (so results depend only
on the seed), or None.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nmes.controllers.base import Measurement


@dataclass(frozen=True, slots=True, kw_only=True)
class IdealSensor:
    """Exact q, q' and q'' (for tests and for the analysis of the theory)."""

    noise_rad: float = 0.0
    needs_noise: bool = False

    def init(self, batch: int, q0: np.ndarray):
        return ()

    def read(self, state, q, dq, ddq, noise, dt):
        return Measurement(q.copy(), dq.copy(), ddq.copy()), state


class EncoderState(NamedTuple):
    q_prev: np.ndarray  # last quantised angle, rad
    dq_f: np.ndarray  # filtered velocity, rad/s
    ddq_f: np.ndarray  # filtered acceleration, rad/s^2


@dataclass(frozen=True, slots=True, kw_only=True)
class EncoderSensor:
    """Optical encoder on the leg-extension machine's axis (ch. 3.3.2.1).

    The angle is quantised to 2 pi / counts_per_rev (plus optional Gaussian noise, a
    stand-in for play in the coupling), the velocity is the backward difference passed
    through a first-order low-pass at ``velocity_cutoff_hz``, and, only when asked for,
    the acceleration is the difference of that velocity filtered the same way (the ch. 4
    backstepping controller needs q'').
    """

    counts_per_rev: int = 8192  # counts/rev [guess: the encoder is not specified]
    velocity_cutoff_hz: float = 50.0  # Hz [guess]
    acceleration_cutoff_hz: float = 20.0  # Hz [guess]
    noise_rad: float = 0.0  # rad, standard deviation of additive angle noise
    acceleration: bool = False

    @property
    def needs_noise(self) -> bool:
        return self.noise_rad > 0.0

    @property
    def resolution_rad(self) -> float:
        return 2.0 * np.pi / self.counts_per_rev

    def quantise(self, q):
        r = self.resolution_rad
        return np.round(q / r) * r

    def init(self, batch: int, q0: np.ndarray):
        z = np.zeros_like(q0)
        return EncoderState(self.quantise(q0), z, z.copy())

    def read(self, state: EncoderState, q, dq, ddq, noise, dt):
        qm = q + self.noise_rad * noise if noise is not None and self.noise_rad > 0 else q
        qm = self.quantise(qm)
        a = 1.0 - np.exp(-2.0 * np.pi * self.velocity_cutoff_hz * dt)
        dq_f = state.dq_f + a * ((qm - state.q_prev) / dt - state.dq_f)
        if self.acceleration:
            b = 1.0 - np.exp(-2.0 * np.pi * self.acceleration_cutoff_hz * dt)
            ddq_f = state.ddq_f + b * ((dq_f - state.dq_f) / dt - state.ddq_f)
            acc = ddq_f
        else:
            ddq_f = state.ddq_f
            acc = np.full_like(qm, np.nan)
        return Measurement(qm, dq_f, acc), EncoderState(qm, dq_f, ddq_f)
