"""Recordings to identify a knee model from: what was stimulated and how the leg moved.

Three sources are read (:func:`read_recording`):

- a plain CSV with a header row and the columns (units in the names)

      time_s        sample time, s, strictly increasing, uniformly sampled
      angle_deg     knee (shank) angle from the vertical, deg, extension positive
      amplitude_v   stimulation amplitude delivered at the pulses, V
      frequency_hz  pulse frequency, Hz (constant over the recording)
      pulse_width_us  pulse width, us (optional, default 100; constant)

- a result folder of ``nmes run`` (or its ``timeseries.parquet``, with ``manifest.json``
  beside it): the measured angle and the command clamped to the scenario's stimulation
  limits, which is the amplitude the muscle was given;
- a folder of ``nmes hw run`` (or its ``trial.log.jsonl``): the encoder samples and the
  currents sent, mapped back to volts through the hardware configuration's calibration,
  resampled onto the loop's nominal period.

Every problem is one line naming the file and what is wrong (a :class:`ConfigError`,
exit 2 from the CLI): a missing column, a non-finite value, time that does not
increase, a recording too short to fit.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nmes.errors import ConfigError
from nmes.interop.recording import finite as _finite
from nmes.interop.recording import in_range
from nmes.interop.recording import uniform_dt as _uniform_dt
from nmes.io.inputs import check_regular, read_manifest, read_parquet_frame
from nmes.units import DEG_PER_RAD, RAD_PER_DEG

CSV_COLUMNS = ("time_s", "angle_deg", "amplitude_v", "frequency_hz")
CSV_OPTIONAL = ("pulse_width_us",)
MIN_DURATION_S = 2.0  # s: shorter recordings hold too few swings to fit anything
MIN_SAMPLES = 200


@dataclass(frozen=True, slots=True, kw_only=True)
class Recording:
    """One trial: uniform samples of the angle and of the delivered stimulation."""

    name: str  # where it came from (file or folder), for messages and the figure
    dt: float  # s, sample period
    q: np.ndarray  # (T,) rad, measured angle
    amplitude: np.ndarray  # (T,) V, amplitude delivered at the pulses from t_k on
    frequency_hz: float
    pulse_width_us: float = 100.0
    source: str = "csv"

    @property
    def T(self) -> int:
        return int(self.q.size)

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.T) * self.dt

    @property
    def duration_s(self) -> float:
        return self.T * self.dt


def _bad(path, msg: str) -> ConfigError:
    return ConfigError(str(path), msg)


def check_length(path, T: int, dt: float) -> None:
    if T < MIN_SAMPLES or T * dt < MIN_DURATION_S:
        raise _bad(path, f"too short to fit: {T} samples over {T * dt:.3g} s (need at least "
                         f"{MIN_SAMPLES} samples and {MIN_DURATION_S:g} s)")


def _constant(path, name: str, v: np.ndarray) -> float:
    if np.ptp(v) > 1e-9 * max(1.0, abs(float(v[0]))):
        raise _bad(path, f"column {name} must be constant over a recording (it varies from "
                         f"{v.min():g} to {v.max():g}); split the recording")
    return float(v[0])


def read_csv(path: Path) -> Recording:
    import pandas as pd

    try:
        df = pd.read_csv(path, skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise _bad(path, f"not a readable CSV ({' '.join(str(exc).split())[:120]})") from None
    missing = [c for c in CSV_COLUMNS if c not in df.columns]
    if missing:
        raise _bad(path, f"missing column(s) {', '.join(missing)}; a recording CSV needs "
                         f"{', '.join(CSV_COLUMNS)} (and optionally pulse_width_us)")
    cols = {}
    for c in (*CSV_COLUMNS, *CSV_OPTIONAL):
        if c in df.columns:
            v = pd.to_numeric(df[c], errors="coerce").to_numpy(dtype=float)
            cols[c] = _finite(path, c, v)
    t = cols["time_s"]
    check_length(path, t.size, float(np.median(np.diff(t))) if t.size > 1 else 0.0)
    dt = _uniform_dt(path, t)
    check_length(path, t.size, dt)
    for c in cols:
        if c != "time_s":
            in_range(path, c, cols[c])
    amp = cols["amplitude_v"]
    f = _constant(path, "frequency_hz", cols["frequency_hz"])
    if not f > 0:
        raise _bad(path, f"column frequency_hz must be > 0 Hz (got {f:g})")
    pw = _constant(path, "pulse_width_us", cols["pulse_width_us"]) if "pulse_width_us" in cols \
        else 100.0
    return Recording(name=str(path), dt=dt, q=cols["angle_deg"] * RAD_PER_DEG, amplitude=amp,
                     frequency_hz=f, pulse_width_us=pw, source="csv")


def read_run(path: Path) -> Recording:
    """An ``nmes run`` result: timeseries.parquet + manifest.json (the stimulation)."""

    folder = path if path.is_dir() else path.parent
    pq = folder / "timeseries.parquet" if path.is_dir() else path
    man = folder / "manifest.json"
    if not pq.exists():
        raise _bad(path, "no timeseries.parquet here (an nmes run result folder has one)")
    if not man.exists():
        raise _bad(pq, "needs the run's manifest.json beside it (it holds the stimulation "
                       "limits); or convert the recording to the CSV columns")
    df = read_parquet_frame(pq, "RECORDING")
    manifest = read_manifest(man, "RECORDING")
    unit_cols = [c for c in df.columns if c.startswith("u_cmd_")]
    need = [c for c in ("time_s", "q_meas_deg") if c not in df.columns]
    if need or len(unit_cols) != 1:
        raise _bad(pq, f"missing column(s) {', '.join(need or ['u_cmd_<unit>'])} (one-joint, "
                       "one-input nmes run output expected)")
    if unit_cols[0] != "u_cmd_V":
        raise _bad(pq, f"the knee model is fitted to amplitude-modulated trials (u_cmd_V); "
                       f"this one has {unit_cols[0]}")
    stim = (manifest.get("scenario") or {}).get("stimulation")
    if not stim:
        raise _bad(man, "the scenario had no [stimulation] section: nothing was stimulated")
    t = _finite(pq, "time_s", df["time_s"].to_numpy())
    q = _finite(pq, "q_meas_deg", df["q_meas_deg"].to_numpy())
    u = _finite(pq, "u_cmd_V", df["u_cmd_V"].to_numpy())
    check_length(pq, t.size, float(np.median(np.diff(t))) if t.size > 1 else 0.0)
    dt = _uniform_dt(pq, t)
    amp = np.clip(u, float(stim["lower"]), float(stim["upper"]))  # as the tick delivers it
    return Recording(name=str(folder), dt=dt, q=q * RAD_PER_DEG, amplitude=amp,
                     frequency_hz=float(stim["frequency_hz"]),
                     pulse_width_us=float(stim["pulse_width_us"]), source="nmes-run")


def read_hw_log(path: Path, hw_config=None) -> Recording:
    """An ``nmes hw run`` trial log: samples and currents, resampled onto the loop period."""
    from nmes.hardware.config import load_config
    from nmes.hardware.triallog import read_log

    log = path / "trial.log.jsonl" if path.is_dir() else path
    if not log.exists():
        raise _bad(path, "no trial.log.jsonl here (an nmes hw run folder has one)")
    cfg = load_config(Path(hw_config) if hw_config else None)
    recs = read_log(log)
    meta = next((r for r in recs if r.get("k") == "meta"), {})
    samples = [r for r in recs if r.get("k") == "sample" and r.get("ok", 1)]
    cmds = [r for r in recs if r.get("k") == "cmd"]
    if not samples or not cmds:
        raise _bad(log, "holds no accepted sensor samples or no commands (was a trial run?)")
    ts = np.array([r["t"] for r in samples], float)
    q = _finite(log, "sample q", np.array([r["q"] for r in samples], float))
    tc = np.array([r["t"] for r in cmds], float)
    ma = _finite(log, "cmd ma", np.array([r["ma"] for r in cmds], float))
    if np.any(np.diff(ts) <= 0) or np.any(np.diff(tc) < 0):
        raise _bad(log, "time must increase strictly through the log")
    dt = 1.0 / float(cfg.loop.rate_hz)
    t0 = ts[0]
    T = int(np.floor((ts[-1] - t0) / dt)) + 1
    check_length(log, T, dt)
    grid = t0 + np.arange(T) * dt
    qg = np.interp(grid, ts, q)
    cal = cfg.calibration_map()
    volts = np.array([cal.to_volts(m) for m in ma])
    idx = np.searchsorted(tc, grid, side="right") - 1  # the current in force at each tick
    amp = np.where(idx >= 0, volts[np.maximum(idx, 0)], 0.0)
    f = float(meta.get("pulse_rate_hz") or cfg.pulse_rate_hz)
    return Recording(name=str(path), dt=dt, q=qg, amplitude=amp, frequency_hz=f,
                     pulse_width_us=float(cfg.stimulation.pulse_width_us), source="nmes-hw")


def read_recording(path: str | Path, *, hw_config=None) -> Recording:
    """Any supported recording (see the module doc), checked."""
    p = Path(path)
    if not p.exists():
        raise _bad(p, "recording not found")
    if p.is_dir():
        if (p / "trial.log.jsonl").exists():
            return read_hw_log(p, hw_config)
        if (p / "timeseries.parquet").exists():
            return read_run(p)
        raise _bad(p, "a folder without timeseries.parquet (nmes run) or trial.log.jsonl "
                      "(nmes hw run)")
    check_regular(p, "RECORDING")  # a pipe would block the reader, a device never end
    suffix = p.suffix.lower()
    try:
        if suffix == ".csv":
            return read_csv(p)
        if suffix == ".parquet":
            return read_run(p)
        if suffix == ".jsonl":
            return read_hw_log(p, hw_config)
    except OSError as exc:
        raise _bad(p, f"cannot read it ({exc.strerror or exc})") from None
    raise _bad(p, "unknown recording type; give a .csv (time_s, angle_deg, amplitude_v, "
                  "frequency_hz), an nmes run folder / timeseries.parquet, or an nmes hw run "
                  "folder / trial.log.jsonl")


def write_csv(rec: Recording, path: str | Path) -> None:
    """A recording in the CSV columns above (for exchange and for the tests)."""
    import pandas as pd

    pd.DataFrame({"time_s": rec.t, "angle_deg": rec.q * DEG_PER_RAD,
                  "amplitude_v": rec.amplitude, "frequency_hz": rec.frequency_hz,
                  "pulse_width_us": rec.pulse_width_us}).to_csv(path, index=False)
