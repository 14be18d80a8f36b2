"""Electromechanical delay (EMD) of the stimulated quadriceps, fitted to ch. 5.5.1.

Across ten subjects the mean delay fell with stimulation frequency: 76 ms at 30 Hz and
51 ms at 100 Hz (Tukey post-hoc; p = 1.5e-10 for frequency), with no significant effect
of pulse width (p = 0.687) or voltage (p = 0.072) [seed]. The model is the straight line
through those two means,

    tau(f) = tau_30 + slope (f - 30 Hz),   slope = (51 - 76) ms / 70 Hz,

clipped to [tau_floor, tau_ceiling], plus a per-subject offset. The spread is not
reported across subjects; one subject's delays (Table 5-4) range 0.056-0.078 s (sd
about 8 ms of single measurements), so subjects are drawn with sd 8 ms [guess] around
the mean line. Pulse width and voltage are accepted and ignored, as the data show.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True, kw_only=True)
class EmdParams:
    tau_30: float = 0.076  # s, mean EMD at 30 Hz [seed, ch. 5.5.1]
    tau_100: float = 0.051  # s, mean EMD at 100 Hz [seed]
    subject_sd: float = 0.008  # s, between-subject sd of the offset [guess, Table 5-4 spread]
    tau_floor: float = 0.02  # s, lower clip of any subject's delay [guess]
    tau_ceiling: float = 0.15  # s, upper clip [guess]

    @property
    def slope(self) -> float:
        """d tau / d f in s/Hz (negative: faster stimulation, shorter delay)."""
        return (self.tau_100 - self.tau_30) / 70.0


def mean_delay_s(p: EmdParams, frequency_hz, pulse_width_us=None, voltage_v=None):
    """Population-mean EMD (s) at a stimulation frequency; pulse width and voltage have
    no effect (ch. 5.5.1), so they are accepted and ignored."""
    f = np.asarray(frequency_hz, dtype=float)
    return np.clip(p.tau_30 + p.slope * (f - 30.0), p.tau_floor, p.tau_ceiling)


def subject_delays_s(p: EmdParams, frequency_hz: float, *, batch: int, seed: int) -> np.ndarray:
    """Per-subject EMD (s), shape (B,): the mean line plus a per-subject offset.

    One child of ``numpy.random.SeedSequence(seed)`` per subject, so subject i of a
    cohort gets the same delay when replayed alone (``spawn`` is deterministic).
    """
    children = np.random.SeedSequence(seed).spawn(batch)
    offsets = np.array([np.random.default_rng(c).normal(0.0, p.subject_sd) for c in children])
    return np.clip(mean_delay_s(p, frequency_hz) + offsets, p.tau_floor, p.tau_ceiling)


# Table 5-4: one subject's delays (s), three impulses each [seed].
TABLE_5_4 = {
    "frequency_hz": (30, 40, 50, 60, 70, 80, 90, 100),
    "frequency_avg_s": (0.065, 0.072, 0.072, 0.065, 0.060, 0.066, 0.056, 0.058),
    "pulse_width_us": (100, 200, 300, 400, 500, 600, 700, 800, 900, 1000),
    "pulse_width_avg_s": (0.065, 0.075, 0.074, 0.073, 0.062, 0.062, 0.067, 0.064, 0.060, 0.068),
}
