"""Subject calibration: the clamped, monotonic map from controller volts to device mA.

The dissertation's controllers output a voltage (amplitude modulation at a fixed pulse
width and 30 Hz, ch. 3.3.2 and 3.4.4); a RehaStim2 is current-controlled. The map is a
piecewise-linear table of (volts, mA) knots measured on the subject, starting at
(0 V, 0 mA), strictly increasing in volts and non-decreasing in mA, clamped to the
subject's maximum tolerated current and quantised to the device's 2 mA steps
(safety.md R1, hazard 6).

The threshold (ch. 5.5.1: the smallest stimulus that produces a movement the encoder
detects) is recorded with the calibration and used by the default table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from nmes.errors import ConfigError

from .sciencemode import CURRENT_MAX_MA, CURRENT_STEP_MA


@dataclass(frozen=True, slots=True, kw_only=True)
class Calibration:
    """A subject's calibration.

    threshold_ma: smallest current that moves the leg visibly on the encoder (mA).
    max_tolerated_ma: largest current the subject accepted during calibration (mA).
    knots_v: controller voltages of the table (V), strictly increasing, first 0.
    knots_ma: currents of the table (mA), non-decreasing, first 0, all <= max_tolerated.
    """

    threshold_ma: float
    max_tolerated_ma: float
    knots_v: tuple[float, ...]
    knots_ma: tuple[float, ...]

    def __post_init__(self) -> None:
        validate_calibration(self)

    @classmethod
    def linear(
        cls, *, threshold_ma: float, max_tolerated_ma: float, volts_at_max: float
    ) -> Calibration:
        """A two-segment default: 0 V -> 0 mA, then linear up to (volts_at_max, max).

        The first segment passes through the threshold in proportion, so small voltages
        give sub-threshold currents rather than a jump at 0 V.
        """
        return cls(
            threshold_ma=threshold_ma,
            max_tolerated_ma=max_tolerated_ma,
            knots_v=(0.0, float(volts_at_max)),
            knots_ma=(0.0, float(max_tolerated_ma)),
        )

    def to_ma(self, volts: float, cap_ma: float) -> int:
        """Volts -> mA on the 2 mA grid, clamped to [0, min(cap, max tolerated, 130)].

        Raises ValueError for a non-finite input: NaN must never be mapped (R3).
        """
        if not math.isfinite(volts):
            raise ValueError(f"non-finite command {volts!r} V")
        limit = min(float(cap_ma), self.max_tolerated_ma, float(CURRENT_MAX_MA))
        ma = min(self._interp(volts), limit)
        ma = max(ma, 0.0)
        # Nearest 2 mA step, then floor to the step below the limit so rounding can never
        # exceed a limit that is not itself a multiple of 2 mA.
        q = CURRENT_STEP_MA * round(ma / CURRENT_STEP_MA)
        top = CURRENT_STEP_MA * math.floor(limit / CURRENT_STEP_MA)
        return int(min(q, top))

    def to_volts(self, ma: float) -> float:
        """Inverse map (for the emulated subject): mA -> V on the table's rising part."""
        if ma <= 0.0:
            return 0.0
        kv, km = self.knots_v, self.knots_ma
        for k in range(1, len(kv)):
            if ma <= km[k] and km[k] > km[k - 1]:
                f = (ma - km[k - 1]) / (km[k] - km[k - 1])
                return kv[k - 1] + f * (kv[k] - kv[k - 1])
        if km[-1] > km[-2]:
            return kv[-1] + (ma - km[-1]) * (kv[-1] - kv[-2]) / (km[-1] - km[-2])
        return kv[-1]

    def _interp(self, volts: float) -> float:
        kv, km = self.knots_v, self.knots_ma
        if volts <= kv[0]:
            return km[0]
        for k in range(1, len(kv)):
            if volts <= kv[k]:
                f = (volts - kv[k - 1]) / (kv[k] - kv[k - 1])
                return km[k - 1] + f * (km[k] - km[k - 1])
        return km[-1]  # clamp beyond the last knot: never extrapolate upwards


def validate_calibration(c: Calibration) -> None:
    """Raise ConfigError naming the first bad field (R13)."""
    for name in ("threshold_ma", "max_tolerated_ma"):
        v = getattr(c, name)
        if not isinstance(v, int | float) or not math.isfinite(v):
            raise ConfigError(f"calibration.{name}", f"must be a finite number (got {v!r})")
    if not 0.0 < c.max_tolerated_ma <= CURRENT_MAX_MA:
        raise ConfigError(
            "calibration.max_tolerated_ma",
            f"must be in (0, {CURRENT_MAX_MA}] mA (got {c.max_tolerated_ma})",
        )
    if not 0.0 < c.threshold_ma <= c.max_tolerated_ma:
        raise ConfigError(
            "calibration.threshold_ma",
            f"must be in (0, max_tolerated_ma={c.max_tolerated_ma}] mA (got {c.threshold_ma})",
        )
    kv, km = c.knots_v, c.knots_ma
    if len(kv) < 2 or len(kv) != len(km):
        raise ConfigError("calibration.knots", "need at least 2 (volts, mA) knots, equal lengths")
    for k, (v, m) in enumerate(zip(kv, km)):
        if not (isinstance(v, int | float) and isinstance(m, int | float)):
            raise ConfigError("calibration.knots", f"knot {k} is not numeric")
        if not (math.isfinite(v) and math.isfinite(m)):
            raise ConfigError("calibration.knots", f"knot {k} is not finite")
    if kv[0] != 0.0 or km[0] != 0.0:
        raise ConfigError("calibration.knots", "the first knot must be (0 V, 0 mA)")
    if any(b <= a for a, b in zip(kv, kv[1:])):
        raise ConfigError("calibration.knots_v", "must be strictly increasing")
    if any(b < a for a, b in zip(km, km[1:])):
        raise ConfigError("calibration.knots_ma", "must be non-decreasing (monotonic map)")
    if km[-1] > c.max_tolerated_ma:
        raise ConfigError(
            "calibration.knots_ma",
            f"must not exceed max_tolerated_ma={c.max_tolerated_ma} (got {km[-1]})",
        )
