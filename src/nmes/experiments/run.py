"""Run one built scenario end to end and write its result directory."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from nmes.analysis.gains import check_built
from nmes.analysis.metrics import result_metrics
from nmes.experiments.registry import random_elements, settle_note
from nmes.io.outputs import (
    OutputClaim,
    command_line,
    timeseries_frame,
    versions,
    write_json,
    write_parquet,
)
from nmes.io.provenance import provenance


def gain_conditions(built) -> list[dict]:
    """The controller's sufficient gain conditions for this scenario ([] without a theorem)."""
    return [r if isinstance(r, dict) else r.as_dict() for r in check_built(built)]


def seed_note(sc) -> str:
    """What the seed changes in ``sc``: the summary says so, since the folder name has it."""
    rand = random_elements(sc)
    if not rand:
        return "no random element is on: every seed gives the same numbers"
    return "the seed draws: " + ", ".join(rand)


def run_scenario(built, out: Path | OutputClaim, *, progress: bool = True,
                 overrides: Sequence[str] = (), figure_process=None) -> dict:
    """Simulate, then write metrics.json, timeseries.parquet, figure.png, manifest.json.

    ``out`` is claimed before the simulation starts (a folder another process is
    writing, or a non-empty one, is refused at once); pass an :class:`OutputClaim` to
    claim it earlier. The folder appears, complete, only at the end. ``overrides`` (the
    ``--set`` items) go into the figure's title. ``figure_process``: a started
    :class:`~nmes.report.figure_worker.FigureProcess` that draws the figure while the
    rest is written (otherwise it is drawn here)."""
    claim = out if isinstance(out, OutputClaim) else OutputClaim(Path(out))
    with claim:
        metrics = _run(built, claim.tmp, progress, tuple(overrides), figure_process)
    return metrics


def _run(built, tmp: Path, progress: bool, overrides: tuple[str, ...] = (),
         figure_process=None) -> dict:
    from nmes.report.figures import run_title, trial_figure

    sc = built.scenario
    bar = None
    cb = None
    if progress:
        from tqdm import tqdm

        T = int(round(built.duration_s / built.dt))
        bar = tqdm(total=T, unit="tick", desc=sc.name, leave=False, disable=None)

        def cb(k, total):
            bar.n = k
            bar.refresh()

    try:
        res = built.simulate(progress=cb)
    finally:
        if bar is not None:
            bar.close()
    m = result_metrics(res, settle_s=built.settle_s)[0]
    fig_kw = {"settle_s": built.settle_s, "metrics": m,
              "title": run_title(sc.name, sc.mirrors, seed=built.seed, overrides=overrides)}
    if figure_process is not None:
        # sent first: the figure needs only the trace and the metrics it prints, and is
        # drawn there while the manifest and the table are made here
        figure_process.submit(res, tmp / "figure.png", **fig_kw)
    metrics = {
        "scenario": sc.name,
        "mirrors": sc.mirrors,
        "seed": built.seed,
        "seed_note": seed_note(sc),
        "duration_s": round(float(res.end_index[0]) * built.dt, 9),
        "input_unit": res.input_unit,
        **m,
    }
    note = settle_note(sc)
    if note:
        metrics["settle_note"] = note
    prov = provenance(seeds={"seed": built.seed})
    # The checks take derivative bounds from q_d sampled every 10 ms (analysis.gains):
    # a trial shorter than three such samples has none (it raised IndexError).
    if built.duration_s >= 0.03:
        metrics["gain_conditions"] = gain_conditions(built)
    metrics["provenance"] = prov
    manifest = {
        "scenario": sc.to_dict(),
        "seed": built.seed,
        "command": command_line(),
        "versions": versions(),
        "input_delay_samples": res.extras.get("input_delay_samples"),
        "integration_substeps": res.extras.get("substeps"),
        "provenance": prov,
    }
    frame = timeseries_frame(res)
    write_parquet(tmp / "timeseries.parquet", frame,
                  {"nmes.scenario": sc.name, "nmes.seed": built.seed,
                   "nmes.units": "angles in deg, time in s, input in " + res.input_unit})
    if figure_process is not None:
        figure_process.wait()
    else:
        trial_figure(res, tmp / "figure.png", **fig_kw)
    write_json(tmp / "manifest.json", manifest)
    write_json(tmp / "metrics.json", metrics)  # last: its presence marks completion
    return metrics
