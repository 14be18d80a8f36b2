"""The recording format ``nmes fit`` reads: a plain CSV with a header row and these
columns (units in the names)::

    time_s          sample time, s, strictly increasing, uniformly sampled
    angle_deg       knee (shank) angle from the vertical, deg, extension positive
    amplitude_v     stimulation amplitude delivered at the pulses, V
    frequency_hz    pulse frequency, Hz
    pulse_width_us  pulse width, us

(values with 9 significant digits) and, beside it, ``recording.json`` saying where it
came from (source file, the column mapping used, provenance). :class:`LabRecording` is
the same in memory.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nmes.errors import ConfigError

COLUMNS = ("time_s", "angle_deg", "amplitude_v", "frequency_hz", "pulse_width_us")
UNIFORM_TOL = 0.01  # relative: sample intervals may differ from their median this much


@dataclass(frozen=True, slots=True, kw_only=True)
class LabRecording:
    """One recorded trial, uniformly sampled; every array is ``(T,)``."""

    time_s: np.ndarray  # s, from the start of the recording
    angle_deg: np.ndarray  # deg, shank from the vertical, extension positive
    amplitude_v: np.ndarray  # V, stimulation amplitude at the pulses
    frequency_hz: np.ndarray  # Hz
    pulse_width_us: np.ndarray  # us
    source: str = ""  # the file it was imported from

    def __post_init__(self):
        check(self, self.source or "recording")

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.time_s)))


def check(rec: LabRecording, where: str) -> None:
    """Refuse what ``nmes fit`` cannot use: one line naming the column and the problem."""
    n = np.asarray(rec.time_s).size
    if n < 2:
        raise ConfigError(where, f"{n} samples: a recording needs at least 2")
    for name in COLUMNS:
        v = np.asarray(getattr(rec, name), float)
        if v.shape != (n,):
            raise ConfigError(where, f"column {name} has {v.size} values, time_s has {n}")
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise ConfigError(where, f"column {name} is missing or not finite at sample "
                                     f"{int(bad[0])} (NaN, inf and empty are not allowed)")
    d = np.diff(np.asarray(rec.time_s, float))
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0])
        raise ConfigError(where, f"time_s must increase strictly (sample {i + 1} does not)")
    dt = float(np.median(d))
    if np.any(np.abs(d - dt) > UNIFORM_TOL * dt):
        raise ConfigError(where, f"time_s must be uniformly sampled (median interval {dt:g} s)")


def write_recording(rec: LabRecording, path: Path) -> None:
    import pandas as pd

    pd.DataFrame({c: np.asarray(getattr(rec, c), float) for c in COLUMNS}).to_csv(
        path, index=False, float_format="%.9g")


def read_recording(path: Path) -> LabRecording:
    import pandas as pd

    path = Path(path)
    try:
        df = pd.read_csv(path)
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        raise ConfigError(str(path), f"not a readable CSV ({' '.join(str(exc).split())[:100]})") \
            from None
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise ConfigError(str(path), f"missing column(s) {', '.join(missing)}; a recording "
                                     f"has {', '.join(COLUMNS)}")
    return LabRecording(**{c: df[c].to_numpy(float) for c in COLUMNS}, source=str(path))
