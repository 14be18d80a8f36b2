"""A run folder read into one in-memory trial: :func:`load_run`.

Two kinds of folder are read:

- ``nmes run`` (simulation): ``timeseries.parquet`` and ``manifest.json``. The leg's
  angle is the plant's state ``q``; the muscle torque and the passive moment are
  recomputed from the recorded states by the scenario's knee plant, (2-1) to (2-7) and
  (4-1), (4-2) (disturbance torques, when a scenario has them, are not recorded and so
  not included);
- ``nmes hw run`` (the stimulator or its emulator): ``trial.log.jsonl``. The angle is the
  encoder's, the command the controller's volts, the applied stimulation the current
  sent (mA); the supervisor's state changes, faults and rejected samples become events.

Time is seconds from the first tick of the trial.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nmes.errors import ConfigError
from nmes.io.inputs import read_json_object, read_manifest, read_parquet_frame
from nmes.units import DEG_PER_RAD


@dataclass(frozen=True, slots=True, kw_only=True)
class RunData:
    """One single-joint trial: uniform ticks, angles in degrees."""

    kind: str  # "sim" (nmes run) or "hw" (nmes hw run)
    scenario: str
    source: str  # the folder read
    t: np.ndarray  # (T,) s from the first tick
    q_deg: np.ndarray  # (T,) the leg's angle from the vertical, extension positive
    q_meas_deg: np.ndarray  # (T,) the angle the controller saw
    q_des_deg: np.ndarray  # (T,) the reference
    u_cmd: np.ndarray  # (T,) the controller's command, in ``cmd_unit``
    u_applied: np.ndarray  # (T,) the stimulation applied, in ``applied_unit``
    cmd_unit: str  # "V"
    applied_unit: str  # "V" (simulation, after the stimulation limits) or "mA" (device)
    frequency_hz: float  # pulse frequency
    pulse_width_us: float
    status: str  # "completed", or why the trial ended early
    torques_nm: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (T,) N m
    events: list[dict] = field(default_factory=list)  # onset_s, duration_s, trial_type, value
    provenance: dict = field(default_factory=dict)

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.t))) if self.t.size > 1 else 0.0


def load_run(folder: Path) -> RunData:
    """Read a result folder of ``nmes run`` or ``nmes hw run``."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ConfigError("RUN_DIR", f"{folder} is not a folder")
    if (folder / "timeseries.parquet").is_file():
        if not (folder / "metrics.json").is_file():
            raise ConfigError("RUN_DIR", f"{folder} has no metrics.json: the run did not "
                                         "finish")
        return _load_sim(folder)
    if (folder / "trial.log.jsonl").is_file():
        return _load_hw(folder)
    raise ConfigError("RUN_DIR", f"{folder} holds neither timeseries.parquet (nmes run) nor "
                                 "trial.log.jsonl (nmes hw run)")


def _load_sim(folder: Path) -> RunData:

    frame = read_parquet_frame(folder / "timeseries.parquet", "RUN_DIR")
    manifest = read_manifest(folder / "manifest.json", "RUN_DIR")
    metrics = read_json_object(folder / "metrics.json", "RUN_DIR")
    if "q_deg" not in frame.columns:
        joints = [c for c in frame.columns if re.fullmatch(r"q_j\d+_deg", c)]
        raise ConfigError("RUN_DIR", f"{folder} is a {len(joints)}-joint run; export reads "
                                     "single-joint (knee) runs")
    unit = metrics.get("input_unit", "V")
    stim = manifest["scenario"].get("stimulation") or {}
    states = [c for c in frame.columns if c.startswith("x_")]
    need = [c for c in ("time_s", "q_meas_deg", "q_des_deg", f"u_cmd_{unit}",
                        f"u_applied_{unit}") if c not in frame.columns] + ([] if states else
                                                                           ["x_*"])
    if need or len(frame) < 2:
        raise ConfigError("RUN_DIR", f"{folder}/timeseries.parquet has no column(s) "
                                     f"{', '.join(need)} or fewer than 2 rows (not an nmes "
                                     "run's, or edited)")
    t = frame["time_s"].to_numpy(float)
    x = np.stack([frame[c].to_numpy(float) for c in states], 1)
    u_applied = frame[f"u_applied_{unit}"].to_numpy(float)
    status = str(metrics.get("status", "unknown"))
    events = [{"onset_s": 0.0, "duration_s": float(t[-1] - t[0]), "trial_type": "trial",
               "value": status, "description": f"simulated trial of "
               f"{manifest['scenario']['name']} (seed {manifest.get('seed', 0)})"}]
    return RunData(
        kind="sim", scenario=manifest["scenario"]["name"], source=str(folder), t=t,
        q_deg=frame["q_deg"].to_numpy(float), q_meas_deg=frame["q_meas_deg"].to_numpy(float),
        q_des_deg=frame["q_des_deg"].to_numpy(float),
        u_cmd=frame[f"u_cmd_{unit}"].to_numpy(float), u_applied=u_applied, cmd_unit=unit,
        applied_unit=unit, frequency_hz=float(stim.get("frequency_hz", float("nan"))),
        pulse_width_us=float(stim.get("pulse_width_us", float("nan"))),
        status=status,
        torques_nm=_knee_torques(manifest, t, x, u_applied),
        events=events, provenance=manifest.get("provenance", {}))


def _knee_torques(manifest: dict, t: np.ndarray, x: np.ndarray, u: np.ndarray) -> dict:
    """Muscle torque (2-5)-(2-7) / (4-1), (4-2) and passive moment (2-2)-(2-4) of (2-1),
    from the recorded states and the applied input (recorded after the physical delay:
    what the muscle received at that tick)."""
    from nmes.experiments.registry import build, validate_scenario

    sc = validate_scenario(manifest["scenario"])
    if sc.plant.kind != "knee":
        return {}
    plant = build(sc, batch=1, seed=int(manifest.get("seed", 0))).plant
    tau = np.asarray(plant.muscle_torque(x, u[:, None]), float)
    q, dq = x[:, 0], x[:, 1]
    # the gravity moment follows the load on the bar (a scheduled load change): the
    # plant's passive moment at t = 0 plus the change of M_g (2-2) since then
    gc = np.array([float(plant.params.gravity_coefficient(tk)) for tk in t])
    g0 = float(plant.params.gravity_coefficient(0.0))
    passive = np.asarray(plant.passive_moment(0.0, q, dq), float) - (gc - g0) * np.sin(q)
    return {"muscle_torque": tau, "passive_moment": passive}


def _load_hw(folder: Path) -> RunData:
    from nmes.hardware.triallog import read_log

    recs = read_log(folder / "trial.log.jsonl")
    meta = next((r for r in recs if r.get("k") == "meta" and "scenario" in r), None)
    if meta is None:
        raise ConfigError("RUN_DIR", f"{folder}/trial.log.jsonl has no trial metadata line")
    # One row per sensor sample (the loop's ticks); the command is logged at each
    # stimulation update, after its tick's sample, and holds until the next update.
    rows: list[list[float]] = []
    cmd = [float("nan"), 0.0, 0.0]  # q_d (rad; unknown before the first update), V, mA
    for r in recs:
        if r["k"] == "sample":
            rows.append([r["t"], r["q"], *cmd])
        elif r["k"] == "cmd":
            cmd = [r["qd"], r["v"], r["ma"]]
            if rows:
                rows[-1][2:] = cmd
    if len(rows) < 2:
        raise ConfigError("RUN_DIR", f"{folder}/trial.log.jsonl holds {len(rows)} control "
                                     "ticks; nothing to export")
    a = np.array(rows, dtype=float)
    if np.any(np.diff(a[:, 0]) <= 0):
        raise ConfigError("RUN_DIR", f"{folder}/trial.log.jsonl: the samples' time must "
                                     "increase strictly through the log")
    t0 = float(a[0, 0])
    end = next((r for r in recs if r["k"] == "end"), None)
    status = end["status"] if end else "incomplete"
    if (folder / "metrics.json").is_file():
        status = read_json_object(folder / "metrics.json", "RUN_DIR").get("status", status)
    events = []
    for r in recs:
        k = r["k"]
        if k in ("state", "fault", "reject", "interrupt", "end", "posture", "device"):
            value = {"state": lambda r: f"{r.get('old')}->{r.get('new')}",
                     "fault": lambda r: r.get("fault", "fault"),
                     "end": lambda r: r.get("status", "")}.get(k, lambda r: r.get(
                         "event", r.get("why", r.get("signal", ""))))(r)
            desc = r.get("message") or r.get("why") or ""
            events.append({"onset_s": round(float(r["t"]) - float(t0), 6), "duration_s": 0.0,
                           "trial_type": k, "value": str(value), "description": str(desc)})
    events.sort(key=lambda e: e["onset_s"])
    pw = meta.get("dose", {}).get("charge_per_phase_uc")
    limit = meta.get("current_limit_ma")
    q = a[:, 1] * DEG_PER_RAD
    return RunData(
        kind="hw", scenario=meta["scenario"], source=str(folder), t=np.round(a[:, 0] - t0, 6),
        q_deg=q, q_meas_deg=q, q_des_deg=a[:, 2] * DEG_PER_RAD, u_cmd=a[:, 3],
        u_applied=a[:, 4], cmd_unit="V", applied_unit="mA",
        frequency_hz=float(meta.get("pulse_rate_hz", float("nan"))),
        pulse_width_us=float(pw / limit * 1e3) if pw and limit else float("nan"),
        status=status, events=events)
