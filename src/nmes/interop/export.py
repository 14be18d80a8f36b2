"""``nmes export RUN_DIR --format opensim|bids|csv --out DIR``: one run folder written in
another tool's format, into a new folder that appears complete or not at all."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from nmes.interop.runs import RunData, load_run

FORMATS = ("opensim", "bids", "csv")


def write_csv(run: RunData, out: Path) -> list[Path]:
    """``<scenario>.csv`` (one row per tick, units in the column names) and
    ``<scenario>_events.csv``."""
    import pandas as pd

    cols = {"time_s": run.t, "q_deg": run.q_deg, "q_meas_deg": run.q_meas_deg,
            "q_des_deg": run.q_des_deg, f"stim_cmd_{run.cmd_unit}": run.u_cmd,
            f"stim_applied_{run.applied_unit}": run.u_applied,
            "frequency_hz": np.full(run.t.shape, run.frequency_hz),
            "pulse_width_us": np.full(run.t.shape, run.pulse_width_us)}
    cols.update({f"{k}_Nm": v for k, v in run.torques_nm.items()})
    data, events = out / f"{run.scenario}.csv", out / f"{run.scenario}_events.csv"
    pd.DataFrame(cols).to_csv(data, index=False, float_format="%.9g")
    pd.DataFrame(run.events, columns=["onset_s", "duration_s", "trial_type", "value",
                                      "description"]).to_csv(events, index=False)
    return [data, events]


def export(run_dir: Path, fmt: str, out: Path, *, subject: str = "01",
           coordinate: str = "knee_angle_r", flexion_sign: int = 1) -> list[Path]:
    """Write ``run_dir`` as ``fmt`` into the new folder ``out``; returns the files."""
    from nmes.errors import ConfigError
    from nmes.interop.bids import write_bids
    from nmes.interop.opensim import write_opensim
    from nmes.io.outputs import OutputClaim, write_json
    from nmes.io.provenance import provenance

    if fmt not in FORMATS:
        raise ConfigError("--format", f"must be one of {', '.join(FORMATS)} (got {fmt!r})")
    # The subject label is kept without punctuation (P-07 -> P07), as the task label is;
    # one with nothing left was written as sub-x.
    if fmt == "bids" and not re.search(r"[A-Za-z0-9]", subject):
        raise ConfigError("--subject", f"a BIDS label needs letters or digits (got {subject!r})")
    if fmt == "opensim" and not re.fullmatch(r"[!-~]+", coordinate):
        raise ConfigError("--coordinate", f"an OpenSim column name is printable ASCII with no "
                                          f"space (got {coordinate!r})")
    run = load_run(Path(run_dir))  # before claiming: a bad folder leaves nothing behind
    claim = OutputClaim(Path(out))
    with claim:
        tmp = claim.tmp
        if fmt == "opensim":
            files = write_opensim(run, tmp, coordinate=coordinate, flexion_sign=flexion_sign)
        elif fmt == "bids":
            files = write_bids(run, tmp, subject=subject)
            (tmp / ".bidsignore").write_text("export.json\n")  # ours, not a BIDS file
        else:
            files = write_csv(run, tmp)
        write_json(tmp / "export.json", {
            "format": fmt, "run": str(Path(run_dir).resolve()), "run_kind": run.kind,
            "scenario": run.scenario, "status": run.status,
            "files": [str(f.relative_to(tmp)) for f in files],
            "run_provenance": run.provenance,
            "provenance": provenance(seeds=run.provenance.get("seeds", {})),
        })
    return [claim.out / f.relative_to(claim.tmp) for f in files]


def describe(files: list[Path]) -> str:
    return json.dumps([str(f) for f in files])
