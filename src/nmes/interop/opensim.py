"""OpenSim Storage files: a ``.mot`` motion (the knee angle as a coordinate) and a ``.sto``
(stimulation, reference and torques), with the Storage header OpenSim reads::

    <name>
    version=1
    nRows=<rows>
    nColumns=<columns, time included>
    inDegrees=yes
    endheader
    time<TAB>knee_angle_r
    0.000000<TAB>86.015874
    ...

The coordinate is the knee *flexion* angle in degrees, 0 at full extension, flexion
positive, on a leg-extension machine with the thigh horizontal: flexion = 90 deg - q,
q the shank's angle from the vertical (extension positive) used everywhere in nmes.
Models that count flexion negative (e.g. gait2392's ``knee_angle_r``) take
``flexion_sign=-1``. Units of the ``.sto`` columns are in their names (``_V``, ``_mA``,
``_deg``, ``_Nm``); the ``.sto`` holds no rotational coordinate, hence ``inDegrees=no``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nmes.errors import ConfigError
from nmes.interop.runs import RunData

FLEXION_AT_VERTICAL_DEG = 90.0  # knee flexion with the shank hanging vertically, thigh level


def flexion_deg(q_deg: np.ndarray, sign: int = 1) -> np.ndarray:
    """Knee flexion (deg) from the shank angle q (deg from the vertical, extension +)."""
    return sign * (FLEXION_AT_VERTICAL_DEG - np.asarray(q_deg, float))


def shank_angle_deg(flexion: np.ndarray, sign: int = 1) -> np.ndarray:
    """The inverse of :func:`flexion_deg`."""
    return FLEXION_AT_VERTICAL_DEG - np.asarray(flexion, float) * sign


def write_storage(path: Path, name: str, columns: dict[str, np.ndarray], *,
                  in_degrees: bool) -> None:
    """A tab-separated OpenSim Storage file (version 1); ``columns`` starts with time."""
    names = list(columns)
    if names[0] != "time":
        raise ValueError("the first column of a Storage file is time")
    data = np.column_stack([np.asarray(columns[c], float) for c in names])
    head = [name, "version=1", f"nRows={data.shape[0]}", f"nColumns={data.shape[1]}",
            f"inDegrees={'yes' if in_degrees else 'no'}", "endheader", "\t".join(names)]
    body = "\n".join("\t".join(_num(v) for v in row) for row in data)
    Path(path).write_text("\n".join(head) + "\n" + body + "\n")


def _num(v: float) -> str:
    return "NaN" if not np.isfinite(v) else f"{v:.9g}"


def read_storage(path: Path) -> tuple[dict[str, str], dict[str, np.ndarray]]:
    """(header fields, columns) of a Storage file (the ones written here, and OpenSim's)."""
    lines = Path(path).read_text().splitlines()
    try:
        end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    except StopIteration:
        raise ConfigError(str(path), "no 'endheader' line: not an OpenSim Storage file") \
            from None
    header = {"name": lines[0].strip()} if "=" not in lines[0] else {}
    for ln in lines[:end]:
        if "=" in ln:
            k, _, v = ln.partition("=")
            header[k.strip()] = v.strip()
    names = lines[end + 1].split("\t")
    rows = [ln.split("\t") for ln in lines[end + 2:] if ln.strip()]
    data = np.array(rows, dtype=float).reshape(len(rows), len(names))
    return header, {n: data[:, i] for i, n in enumerate(names)}


def write_opensim(run: RunData, out: Path, *, coordinate: str = "knee_angle_r",
                  flexion_sign: int = 1) -> list[Path]:
    """``<scenario>.mot`` (the leg's knee angle) and ``<scenario>.sto`` (the rest)."""
    out = Path(out)
    mot, sto = out / f"{run.scenario}.mot", out / f"{run.scenario}.sto"
    write_storage(mot, f"{run.scenario} knee motion (nmes {run.kind})",
                  {"time": run.t, coordinate: flexion_deg(run.q_deg, flexion_sign)},
                  in_degrees=True)
    cols = {"time": run.t,
            f"stim_cmd_{run.cmd_unit}": run.u_cmd,
            f"stim_applied_{run.applied_unit}": run.u_applied,
            "stim_frequency_Hz": np.full(run.t.shape, run.frequency_hz),
            "stim_pulse_width_us": np.full(run.t.shape, run.pulse_width_us),
            "q_des_deg": run.q_des_deg, "q_meas_deg": run.q_meas_deg}
    for k, v in run.torques_nm.items():
        cols[f"{k}_Nm"] = v
    write_storage(sto, f"{run.scenario} stimulation and torques (nmes {run.kind})", cols,
                  in_degrees=False)
    return [mot, sto]
