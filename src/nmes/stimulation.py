"""From the controller's command to what the muscle sees: limits and pulse-rate hold.

The controllers of ch. 3 compute a voltage; it is applied as the amplitude of a
positive rectangular pulse train at a fixed frequency and pulse width (ch. 3.3.2). The
muscle therefore sees a new amplitude only at pulse times, and never a negative one.
While stimulating the amplitude is clamped to [lower, upper]: the 10 V lower limit of
Fig. 5-10 and an upper cap. Pulse width modulation (ch. 4's figures) is the same with
the pulse width as the stimulation variable (unit "us").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True, kw_only=True)
class Stimulation:
    frequency_hz: float = 30.0  # Hz [seed, ch. 3.3.2]
    pulse_width_us: float = 100.0  # us, fixed when amplitude-modulated [seed, ch. 3.3]
    amplitude_v: float = 0.0  # V, fixed when pulse-width-modulated
    variable: str = "amplitude"  # "amplitude" (V) or "pulse_width" (us)
    lower: float = 10.0  # lower limit while stimulating (V, Fig. 5-10) [seed]
    upper: float = 90.0  # cap (V) [guess: the dissertation's maxima are about 50 V]

    def __post_init__(self):
        if self.variable not in ("amplitude", "pulse_width"):
            raise ValueError("stimulation.variable: must be 'amplitude' or 'pulse_width'")
        if not (np.isfinite(self.frequency_hz) and self.frequency_hz > 0):
            raise ValueError("stimulation.frequency_hz: must be a finite number > 0")
        if not (0 <= self.lower <= self.upper) or not np.isfinite(self.upper):
            raise ValueError("stimulation.lower/upper: need 0 <= lower <= upper < inf")

    @property
    def unit(self) -> str:
        return "V" if self.variable == "amplitude" else "us"

    def clamp(self, u: np.ndarray) -> np.ndarray:
        """The amplitude actually delivered for a command: never negative, in range."""
        return np.clip(np.nan_to_num(u, nan=0.0), self.lower, self.upper)

    def pulse_ticks(self, n_steps: int, dt: float) -> np.ndarray:
        """Boolean (n_steps,): True at control ticks at or just after a pulse time.

        Pulses fire at k / f; the amplitude latched for a pulse is the latest command
        computed at or before it.
        """
        return self.pulse_ticks_range(0, n_steps, dt)

    def pulse_ticks_range(self, k0: int, k1: int, dt: float) -> np.ndarray:
        """:meth:`pulse_ticks` for the ticks [k0, k1) only (a block of a long trial)."""
        i = np.arange(max(k0 - 1, 0), k1)
        k = np.floor(i * dt * self.frequency_hz + 1e-9)
        out = np.empty(k1 - k0, dtype=bool)
        if k0 == 0:
            out[0] = True
            out[1:] = k[1:] > k[:-1]
        else:
            out[:] = k[1:] > k[:-1]
        return out
