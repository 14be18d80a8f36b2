"""A BIDS-motion dataset of one trial (BIDS 1.9 motion modality)::

    OUT/dataset_description.json
    OUT/sub-<S>/motion/sub-<S>_task-<T>_tracksys-<K>_motion.tsv     data, no header row
    OUT/sub-<S>/motion/sub-<S>_task-<T>_tracksys-<K>_channels.tsv   name, component, type,
                                                                    tracked_point, units
    OUT/sub-<S>/motion/sub-<S>_task-<T>_tracksys-<K>_motion.json    SamplingFrequency ...
    OUT/sub-<S>/motion/sub-<S>_task-<T>_events.tsv                  onset, duration,
                                                                    trial_type, value
    OUT/sub-<S>/motion/sub-<S>_task-<T>_events.json                 its columns described
    OUT/README

``T`` is the scenario name without its punctuation, ``K`` is ``nmessim`` or ``nmeshw``.
Channels, in order: the knee angle (JNTANG, deg, shank from the vertical, extension
positive), the measured angle and the reference (JNTANG, deg), the controller's command
and the applied stimulation (MISC, V or mA; the pulse frequency and width in its
description) and, for simulated knee runs, the muscle torque and passive moment (MISC,
N m). Missing values are ``n/a``. The events of a hardware
trial are the supervisor's state changes and faults, rejected samples and the end.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from nmes.interop.runs import RunData

BIDS_VERSION = "1.9.0"
EVENT_COLUMNS = {
    "trial_type": "what happened: trial (the whole trial), state (a supervisor state change), "
                  "fault, reject (a sensor sample refused), interrupt, end, posture, device",
    "value": "the trial's status, the state change old->new, the fault's kind",
    "description": "the supervisor's or the device's message",
}


def label(text: str) -> str:
    """A BIDS entity label: letters and digits only."""
    out = re.sub(r"[^A-Za-z0-9]", "", text)
    return out or "x"


def channels(run: RunData) -> list[dict]:
    rows = [
        {"name": "knee_angle", "component": "n/a", "type": "JNTANG", "tracked_point": "knee",
         "units": "deg", "data": run.q_deg},
        {"name": "knee_angle_measured", "component": "n/a", "type": "JNTANG",
         "tracked_point": "knee", "units": "deg", "data": run.q_meas_deg},
        {"name": "knee_angle_desired", "component": "n/a", "type": "JNTANG",
         "tracked_point": "knee", "units": "deg", "data": run.q_des_deg},
        {"name": "stim_command", "component": "n/a", "type": "MISC", "tracked_point": "n/a",
         "units": run.cmd_unit, "data": run.u_cmd},
        {"name": "stim_applied", "component": "n/a", "type": "MISC", "tracked_point": "n/a",
         "units": run.applied_unit, "data": run.u_applied},
    ]
    for k, v in run.torques_nm.items():
        rows.append({"name": k, "component": "n/a", "type": "MISC", "tracked_point": "knee",
                     "units": "N.m", "data": v})
    pulses = f"{run.frequency_hz:.4g} Hz, {run.pulse_width_us:.4g} us pulses"
    desc = {
        "knee_angle": "the leg's knee angle, shank from the vertical, extension positive"
                      + (" (the plant's state)" if run.kind == "sim" else " (the encoder's)"),
        "knee_angle_measured": "the angle the controller saw (the sensor)",
        "knee_angle_desired": "the reference q_d",
        "stim_command": "the controller's stimulation command",
        "stim_applied": (f"stimulation applied after limits, pulse hold and delay ({pulses})"
                         if run.kind == "sim" else f"current sent to the stimulator ({pulses})"),
        "muscle_torque": "muscle torque about the knee, (2-5)-(2-7), from the recorded states",
        "passive_moment": "elastic, gravity, viscous and stop moments of (2-1)",
    }
    for r in rows:
        r["description"] = desc.get(r["name"], "n/a")
    return rows


def _cell(v) -> str:
    if isinstance(v, float | np.floating):
        return "n/a" if not np.isfinite(v) else f"{float(v):.9g}"
    s = str(v)
    return "n/a" if s == "" else s.replace("\t", " ").replace("\n", " ")


def write_bids(run: RunData, out: Path, *, subject: str = "01") -> list[Path]:
    out = Path(out)
    sub, task = label(subject), label(run.scenario)
    tracksys = f"nmes{run.kind}"
    d = out / f"sub-{sub}" / "motion"
    d.mkdir(parents=True, exist_ok=True)
    stem = f"sub-{sub}_task-{task}_tracksys-{tracksys}"
    chans = channels(run)
    data = np.column_stack([c["data"] for c in chans])
    files = {
        "desc": out / "dataset_description.json",
        "motion": d / f"{stem}_motion.tsv",
        "channels": d / f"{stem}_channels.tsv",
        "json": d / f"{stem}_motion.json",
        "events": d / f"sub-{sub}_task-{task}_events.tsv",
        "events_json": d / f"sub-{sub}_task-{task}_events.json",
        "readme": out / "README",
    }
    files["desc"].write_text(json.dumps({
        "Name": f"nmes {run.kind} trial: {run.scenario}", "BIDSVersion": BIDS_VERSION,
        "DatasetType": "raw", "GeneratedBy": [{"Name": "nmes",
                                               "Version": run.provenance.get("nmes_version",
                                                                             "unknown")}],
    }, indent=2) + "\n")
    files["motion"].write_text("\n".join("\t".join(_cell(v) for v in row) for row in data) + "\n")
    cols = ("name", "component", "type", "tracked_point", "units", "description")
    files["channels"].write_text("\t".join(cols) + "\n" + "\n".join(
        "\t".join(c[k] for k in cols) for c in chans) + "\n")
    fs = 1.0 / run.dt
    counts: dict[str, int] = {}
    for c in chans:
        counts[f"{c['type']}ChannelCount"] = counts.get(f"{c['type']}ChannelCount", 0) + 1
    sidecar = {
        "TaskName": task,
        "TaskDescription": f"knee tracking on a leg-extension machine, nmes scenario "
                           f"{run.scenario!r}",
        "SamplingFrequency": round(fs, 6),
        "SamplingFrequencyEffective": round((run.t.size - 1) / float(run.t[-1] - run.t[0]), 6),
        "RecordingDuration": round(float(run.t[-1] - run.t[0]), 6),
        "TrackingSystemName": "nmes simulator" if run.kind == "sim" else "nmes hw run",
        "MotionChannelCount": len(chans),
        **counts,
        "SoftwareVersions": run.provenance.get("nmes_version", "unknown"),
    }
    files["json"].write_text(json.dumps(_json_clean(sidecar), indent=2) + "\n")
    ev_cols = ("onset", "duration", "trial_type", "value", "description")
    ev_rows = [(e["onset_s"], e["duration_s"], e["trial_type"], e["value"], e["description"])
               for e in run.events]
    files["events"].write_text("\t".join(ev_cols) + "\n" + "".join(
        "\t".join(_cell(v) for v in r) + "\n" for r in ev_rows))
    files["events_json"].write_text(json.dumps(
        {k: {"Description": v} for k, v in EVENT_COLUMNS.items()}, indent=2) + "\n")
    files["readme"].write_text(
        f"One {'simulated' if run.kind == 'sim' else 'hardware'} knee-tracking trial of the "
        f"nmes scenario {run.scenario!r} (status: {run.status}), exported by nmes export.\n"
        "Angles in degrees (shank from the vertical, extension positive), time in seconds; "
        "units per channel in *_channels.tsv.\n")
    return list(files.values())


def _json_clean(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
            for k, v in d.items()}


def read_bids_motion(motion_tsv: Path) -> tuple[list[dict], np.ndarray, dict]:
    """(channels rows, data (T, channels), sidecar) of a motion file written here."""
    motion_tsv = Path(motion_tsv)
    stem = motion_tsv.name[: -len("_motion.tsv")]
    lines = (motion_tsv.parent / f"{stem}_channels.tsv").read_text().splitlines()
    head = lines[0].split("\t")
    chans = [dict(zip(head, ln.split("\t"), strict=True)) for ln in lines[1:]]
    rows = [[np.nan if c == "n/a" else float(c) for c in ln.split("\t")]
            for ln in motion_tsv.read_text().splitlines()]
    sidecar = json.loads((motion_tsv.parent / f"{stem}_motion.json").read_text())
    return chans, np.array(rows, float).reshape(len(rows), len(chans)), sidecar
