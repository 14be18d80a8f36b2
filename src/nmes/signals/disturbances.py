"""Disturbance torques tau_d(t) of (2-1): bounded with bounded derivatives (Assumption 3)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True, kw_only=True)
class NoDisturbance:
    n_q: int = 1

    def torque(self, t: float, batch: int) -> np.ndarray:
        return np.zeros((batch, self.n_q))

    def engine_rows(self, batch: int):
        """No sinusoid: ``(0, B)`` amplitude, frequency and phase rows."""
        z = np.zeros((0, batch))
        return z, z, z


@dataclass(frozen=True, slots=True, kw_only=True)
class SumOfSinesDisturbance:
    """A spasticity-like torque: a few random sinusoids per subject (N m).

    ``amplitudes``, ``omegas`` and ``phases`` are ``(B, K)`` arrays drawn once per trial
    from the trial's random generator (:func:`spasticity`), so repeated trials of one
    subject differ as in Table 3-1 while any trial can be replayed from its seed.
    """

    amplitudes: np.ndarray  # N m, (B, K)
    omegas: np.ndarray  # rad/s, (B, K)
    phases: np.ndarray  # rad, (B, K)
    n_q: int = 1

    def torque(self, t: float, batch: int) -> np.ndarray:
        tau = np.sum(self.amplitudes * np.sin(self.omegas * t + self.phases), axis=1)
        return np.repeat(tau[:, None], self.n_q, axis=1)

    def engine_rows(self, batch: int):
        """Amplitude, frequency and phase rows ``(K, B)`` of the engine's tick, which sums
        ``a sin(w t + p)`` over the K rows and applies it to every joint."""
        return tuple(np.ascontiguousarray(np.asarray(v, dtype=float).reshape(batch, -1).T)
                     for v in (self.amplitudes, self.omegas, self.phases))


def spasticity(
    rngs: list[np.random.Generator],
    *,
    rms_nm: float,
    band_hz: tuple[float, float] = (0.2, 2.0),
    components: int = 4,
    n_q: int = 1,
) -> SumOfSinesDisturbance:
    """Draw a spasticity-like disturbance of the given RMS for each subject's generator."""
    K = components
    amps, oms, phs = [], [], []
    for rng in rngs:
        a = rng.uniform(0.5, 1.0, K)
        a *= rms_nm * np.sqrt(2.0 / np.sum(a * a))  # RMS of the sum = rms_nm
        amps.append(a)
        oms.append(2 * np.pi * rng.uniform(*band_hz, K))
        phs.append(rng.uniform(0, 2 * np.pi, K))
    return SumOfSinesDisturbance(
        amplitudes=np.array(amps), omegas=np.array(oms), phases=np.array(phs), n_q=n_q
    )
