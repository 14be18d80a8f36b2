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
# What a recorded value may be: bounds far past any stimulator or knee, to catch a wrong
# column, unit or scale (a flexion angle given in radians but read as degrees is small; one
# in degrees read as radians is thousands of degrees). Not safety limits.
RANGES = {"angle_deg": (-360.0, 360.0, "deg"), "amplitude_v": (0.0, 1000.0, "V"),
          "frequency_hz": (0.0, 10_000.0, "Hz"), "pulse_width_us": (0.0, 1.0e6, "us")}
HINTS = {"angle_deg": " (is the angle's unit right?)",
         "amplitude_v": " (an amplitude, not a signed command; is its scale right?)"}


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


# The rules of a recorded column, written once: nmes import checks them before it writes a
# recording, and nmes fit (nmes.identification.recordings) when it reads one, or a run.
def finite(where, name: str, v) -> np.ndarray:
    """``v`` as floats; a missing or non-finite value is refused, naming its data row."""
    v = np.asarray(v, dtype=float)
    bad = np.flatnonzero(~np.isfinite(v))
    if bad.size:
        raise ConfigError(str(where), f"column {name} has a missing or non-finite value at "
                                      f"data row {int(bad[0]) + 1} (NaN, inf or empty are not "
                                      "allowed)")
    return v


def in_range(where, name: str, v: np.ndarray) -> None:
    """Refuse a value of a column of :data:`RANGES` outside its bounds."""
    lo, hi, unit = RANGES[name]
    bad = np.flatnonzero((v < lo) | (v > hi))
    if bad.size:
        i = int(bad[0])
        raise ConfigError(str(where), f"column {name} must be in [{lo:g}, {hi:g}] {unit}: data "
                                      f"row {i + 1} is {v[i]:g}{HINTS.get(name, '')}")


def uniform_dt(where, t: np.ndarray) -> float:
    """The sample period of strictly increasing, uniformly sampled times ``t``."""
    d = np.diff(t)
    bad = np.flatnonzero(d <= 0)
    if bad.size:
        i = int(bad[0])
        raise ConfigError(str(where), f"time_s must increase strictly: row {i + 2} "
                                      f"({t[i + 1]:g} s) does not come after row {i + 1} "
                                      f"({t[i]:g} s)")
    dt = float(np.median(d))
    off = np.flatnonzero(np.abs(d - dt) > UNIFORM_TOL * dt)
    if off.size:
        i = int(off[0])
        raise ConfigError(str(where), f"time_s must be uniformly sampled (median interval "
                                      f"{dt:g} s; row {i + 2} is {d[i]:g} s after the previous "
                                      "one)")
    return dt


def check(rec: LabRecording, where: str) -> None:
    """Refuse what ``nmes fit`` cannot use: one line naming the column and the problem."""
    n = np.asarray(rec.time_s).size
    if n < 2:
        raise ConfigError(where, f"{n} samples: a recording needs at least 2")
    for name in COLUMNS:
        v = np.asarray(getattr(rec, name), float)
        if v.shape != (n,):
            raise ConfigError(where, f"column {name} has {v.size} values, time_s has {n}")
        finite(where, name, v)
        if name in RANGES:
            in_range(where, name, v)
    uniform_dt(where, np.asarray(rec.time_s, float))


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
