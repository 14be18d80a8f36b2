"""Lab recordings (CSV, C3D) into the recording format of :mod:`nmes.interop.recording`.

A lab file names its channels its own way, so the import is told which is which
(:class:`Mapping`): the angle channel and its convention (the shank from the vertical,
extension positive, as in nmes; or knee flexion, 0 at full extension, on a machine with
the thigh horizontal), its unit, the stimulation amplitude channel and its scale to
volts, and the pulse frequency and width (a channel, or a constant). C3D files are read
with ezc3d (``pip install 'nmes[c3d]'``): an angle is a POINT (a model output such as
``LKneeAngles``, component x by default) or an ANALOG channel; analog channels are
interpolated onto the angle's frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nmes.errors import ConfigError
from nmes.interop.opensim import shank_angle_deg
from nmes.interop.recording import RANGES, LabRecording
from nmes.units import DEG_PER_RAD

CONVENTIONS = ("vertical", "flexion")


@dataclass(frozen=True, slots=True, kw_only=True)
class Mapping:
    """Which lab channel is which, and how to convert it."""

    time: str | None = "time_s"  # CSV time column, s (None: a C3D's own frame times)
    angle: str = "angle_deg"
    angle_unit: str = "deg"  # "deg" or "rad"
    angle_convention: str = "vertical"  # "vertical" (nmes) or "flexion" (0 = extended)
    amplitude: str = "amplitude_v"
    amplitude_scale: float = 1.0  # V per unit of the amplitude channel
    frequency: str | float = "frequency_hz"  # a column, or the constant frequency in Hz
    pulse_width: str | float = "pulse_width_us"  # a column, or the constant width in us

    def __post_init__(self):
        if self.angle_unit not in ("deg", "rad"):
            raise ConfigError("--angle-unit", f"must be deg or rad (got {self.angle_unit!r})")
        if self.angle_convention not in CONVENTIONS:
            raise ConfigError("--angle-convention", f"must be one of {', '.join(CONVENTIONS)} "
                                                    f"(got {self.angle_convention!r})")
        if not (np.isfinite(self.amplitude_scale) and self.amplitude_scale > 0):
            raise ConfigError("--amplitude-scale", f"must be a positive number of V per unit "
                                                   f"(got {self.amplitude_scale})")
        for flag, col, spec in (("--frequency", "frequency_hz", self.frequency),
                                ("--pulse-width", "pulse_width_us", self.pulse_width)):
            lo, hi, unit = RANGES[col]
            if isinstance(spec, int | float) and not lo <= spec <= hi:
                raise ConfigError(flag, f"a constant must be in [{lo:g}, {hi:g}] {unit} "
                                        f"(got {spec:g})")

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__slots__}


def _angle(m: Mapping, v: np.ndarray) -> np.ndarray:
    deg = np.asarray(v, float) * (DEG_PER_RAD if m.angle_unit == "rad" else 1.0)
    return shank_angle_deg(deg) if m.angle_convention == "flexion" else deg


def _const_or(where: str, flag: str, spec, get, n: int) -> np.ndarray:
    if isinstance(spec, int | float):
        return np.full(n, float(spec))
    try:
        return np.asarray(get(spec), float)
    except KeyError:
        raise ConfigError(flag, f"{where} has no channel {spec!r}; give the channel's name or "
                                "a constant number") from None


def from_csv(path: Path, m: Mapping) -> LabRecording:
    import pandas as pd

    path = Path(path)
    try:
        df = pd.read_csv(path, skipinitialspace=True)
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        raise ConfigError(str(path), f"not a readable CSV ({' '.join(str(exc).split())[:100]})") \
            from None
    cols = list(df.columns)
    for flag, c in (("--time", m.time), ("--angle", m.angle), ("--amplitude", m.amplitude)):
        if c not in df.columns:
            raise ConfigError(flag, f"{path.name} has no column {c!r} (columns: "
                                    f"{', '.join(map(str, cols))[:200]})")
    t = df[m.time].to_numpy(float)
    get = df.__getitem__
    return LabRecording(
        time_s=t - t[0] if t.size else t, angle_deg=_angle(m, df[m.angle].to_numpy(float)),
        amplitude_v=df[m.amplitude].to_numpy(float) * m.amplitude_scale,
        frequency_hz=_const_or(path.name, "--frequency", m.frequency, get, t.size),
        pulse_width_us=_const_or(path.name, "--pulse-width", m.pulse_width, get, t.size),
        source=str(path))


def _channel(spec: str) -> tuple[str, int]:
    name, _, comp = spec.rpartition(":") if ":" in spec else (spec, "", "x")
    idx = {"x": 0, "y": 1, "z": 2}.get(comp.lower())
    if idx is None:
        raise ConfigError("--angle", f"component must be x, y or z (got {comp!r})")
    return name, idx


def from_c3d(path: Path, m: Mapping) -> LabRecording:
    try:
        import ezc3d
    except ModuleNotFoundError:
        raise ConfigError("--format", "c3d needs the Python package 'ezc3d'; install it with "
                                      "pip install 'nmes[c3d]'") from None
    path = Path(path)
    try:
        c = ezc3d.c3d(str(path))
    except Exception as exc:  # noqa: BLE001 - ezc3d raises plain RuntimeError/ValueError
        raise ConfigError(str(path), f"not a readable C3D file "
                                     f"({' '.join(str(exc).split())[:100]})") from None
    par = c["parameters"]
    pts = [s.strip() for s in par["POINT"]["LABELS"]["value"]]
    ans = [s.strip() for s in par.get("ANALOG", {}).get("LABELS", {}).get("value", [])]
    p_rate = float(c["header"]["points"]["frame_rate"])
    a_rate = float(c["header"]["analogs"]["frame_rate"] or 0.0)
    first = int(c["header"]["points"]["first_frame"])
    points = np.asarray(c["data"]["points"], float)  # (4, points, frames)
    analogs = np.asarray(c["data"]["analogs"], float)[0]  # (channels, samples)

    def series(spec: str, flag: str):
        """(times, values) of a point component or an analog channel."""
        name, comp = _channel(spec) if spec not in ans else (spec, 0)
        if name in pts:
            v = points[comp, pts.index(name)]
            return (first + np.arange(v.size)) / p_rate, v
        if spec in ans:
            v = analogs[ans.index(spec)]
            return first / p_rate + np.arange(v.size) / a_rate, v
        raise ConfigError(flag, f"{path.name} has no point or analog channel {spec!r} "
                                f"(points: {', '.join(pts)[:120]}; analogs: "
                                f"{', '.join(ans)[:120]})")

    t, ang = series(m.angle, "--angle")
    ta, amp = series(m.amplitude, "--amplitude")

    def on_t(spec, flag):
        if isinstance(spec, int | float):
            return np.full(t.size, float(spec))
        ts, v = series(spec, flag)
        return np.interp(t, ts, v)

    return LabRecording(
        time_s=t - t[0], angle_deg=_angle(m, ang),
        amplitude_v=np.interp(t, ta, amp) * m.amplitude_scale,
        frequency_hz=on_t(m.frequency, "--frequency"),
        pulse_width_us=on_t(m.pulse_width, "--pulse-width"), source=str(path))
