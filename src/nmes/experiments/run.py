"""Run one built scenario end to end and write its result directory."""

from __future__ import annotations

from pathlib import Path

from nmes.analysis.metrics import result_metrics
from nmes.io.outputs import (
    atomic_dir,
    check_out_dir,
    command_line,
    timeseries_frame,
    versions,
    write_json,
    write_parquet,
)


def gain_conditions(built) -> list[dict] | None:
    """The controller's sufficient gain conditions for this scenario, if it has a check."""
    try:
        from nmes.analysis import gains
    except ImportError:
        return None
    check = getattr(gains, "check_built", None)
    if check is None:
        return None
    return [r if isinstance(r, dict) else r.as_dict() for r in check(built)]


def run_scenario(built, out: Path, *, progress: bool = True) -> dict:
    """Simulate, then write metrics.json, timeseries.parquet, figure.png, manifest.json."""
    from nmes.report.figures import trial_figure

    check_out_dir(Path(out))  # fail before spending time on the simulation
    sc = built.scenario
    bar = None
    if progress:
        from tqdm import tqdm

        T = int(round(built.duration_s / built.dt))
        bar = tqdm(total=T, unit="tick", desc=sc.name, leave=False, disable=None)

        def cb(k, total):
            bar.n = k
            bar.refresh()
    else:
        cb = None
    res = built.simulate(progress=cb)
    if bar is not None:
        bar.close()
    m = result_metrics(res, settle_s=built.settle_s)[0]
    metrics = {
        "scenario": sc.name,
        "mirrors": sc.mirrors,
        "seed": built.seed,
        "duration_s": round(float(res.end_index[0]) * built.dt, 9),
        "input_unit": res.input_unit,
        **m,
    }
    gc = gain_conditions(built)
    if gc is not None:
        metrics["gain_conditions"] = gc
    manifest = {
        "scenario": sc.to_dict(),
        "seed": built.seed,
        "command": command_line(),
        "versions": versions(),
        "delay_samples": res.extras.get("delay_samples"),
        "integration_substeps": res.extras.get("substeps"),
    }
    with atomic_dir(Path(out)) as tmp:
        frame = timeseries_frame(res)
        write_parquet(tmp / "timeseries.parquet", frame,
                      {"nmes.scenario": sc.name, "nmes.seed": built.seed,
                       "nmes.units": "angles in deg, time in s, input in " + res.input_unit})
        trial_figure(res, tmp / "figure.png", title=f"{sc.name} ({sc.mirrors})")
        write_json(tmp / "manifest.json", manifest)
        write_json(tmp / "metrics.json", metrics)  # last: its presence marks completion
    return metrics
