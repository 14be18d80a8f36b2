"""A cohort study written to disk: cohort.parquet, traces.parquet, summary.json.

Results are written into a temporary directory that becomes ``out`` only when every
file is complete (:func:`nmes.io.outputs.atomic_dir`); traces are appended to Parquet
row groups chunk by chunk, so memory stays flat as the cohort and the duration grow.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from nmes.cohort.runner import ChunkTask, check_scheduler, chunks, map_chunks, preflight
from nmes.engine.build import metric_names
from nmes.errors import ConfigError
from nmes.io.provenance import provenance


def metric_keys(table) -> tuple[str, ...]:
    """The metric columns of a cohort table (one set per joint for multi-joint plants)."""
    nq = 1
    while f"rms_error_deg_j{nq + 1}" in table:
        nq += 1
    return metric_names(nq)


def summarize(table, *, wall_s: float, simulated_s: float, extra: dict) -> dict:
    status = np.asarray(table["status"])
    out = {
        **extra,
        "subjects": int(len(np.unique(table["subject"]))),
        # a knee subject has two legs; a robot or a state-delayed plant is one member
        **({"legs": int(status.size)} if "leg" in table else {}),
        "members": int(status.size),
        "completed": int(np.sum(status == "completed")),
        "aborted": int(np.sum(status != "completed")),
        "wall_time_s": round(wall_s, 3),
        "simulated_leg_seconds": simulated_s,
        "subject_seconds_per_s": simulated_s / wall_s if wall_s > 0 else None,
        "metrics": {},
    }
    for k in metric_keys(table):
        v = np.asarray(table[k], dtype=float)
        v = v[np.isfinite(v)]
        out["metrics"][k] = {
            "mean": float(v.mean()) if v.size else None,
            "std": float(v.std(ddof=1)) if v.size > 1 else None,
            "n": int(v.size),
        }
    return out


def run_study(
    scenario: str,
    *,
    subjects: int,
    seed: int = 0,
    overrides: list[str] | None = None,
    backend: str = "local",
    scheduler: str | None = None,
    chunk: int = 500,
    traces_every_ms: float = 0.0,
    out: Path | None = None,
    variation: bool = True,
    progress: bool = True,
    engine: str = "auto",
    workers: int | None = None,
    unique_out: bool = False,
) -> dict:
    """Run the cohort; write ``out`` if given; return the summary (and the table).

    Everything is checked before any work: the scenario, what the cohort engine
    supports (on one subject), the memory and time the cohort needs, and the output
    folder, which is claimed (``unique_out``: a default name, made unique)."""
    from nmes.experiments.registry import get_scenario
    from nmes.io import budget
    from nmes.io.outputs import OutputClaim, write_json

    sc = get_scenario(scenario, overrides)  # validate before any work
    check_scheduler(scheduler, backend)
    every = 0
    if traces_every_ms:
        if traces_every_ms < 0:
            raise ConfigError("--traces", "must be a positive number of milliseconds")
        every = int(round(traces_every_ms * 1e-3 / sc.sim.dt_s))
        if every < 1 or abs(every * sc.sim.dt_s - traces_every_ms * 1e-3) > 1e-9:
            raise ConfigError("--traces", f"must be a multiple of the sample period "
                                          f"({sc.sim.dt_s * 1e3:g} ms)")
        if out is None:
            raise ConfigError("--traces", "needs --out (traces are streamed to Parquet)")
    if chunk < 1:
        raise ConfigError("--chunk", f"must be >= 1 (got {chunk})")
    # traces of one chunk are held until written: legs x traced ticks x 9 columns
    trace_b = 8.0 * 9 * 2 * min(chunk, subjects) * (sc.sim.duration_s / sc.sim.dt_s / every
                                                     if every else 0.0)
    b, sec = budget.cohort(subjects, sc.sim, chunk, trace_bytes_per_chunk=trace_b)
    budget.check("--subjects", f"a cohort of {subjects:,} subjects x {sc.sim.duration_s:g} s",
                 bytes_=b, seconds=sec)
    first = ChunkTask(scenario=scenario, overrides=tuple(overrides or ()), seed=seed,
                      first=0, n=1, variation=variation, trace_every=every, engine=engine)
    preflight(first)
    claim = None if out is None else OutputClaim(Path(out), unique=unique_out)
    tasks = [dataclasses.replace(first, first=a, n=n) for a, n in chunks(subjects, chunk)]
    if claim is None:
        return _run(tasks, sc, None, backend, scheduler, progress, seed, chunk, workers)
    with claim:
        summary, table = _run(tasks, sc, claim.tmp, backend, scheduler, progress, seed, chunk,
                              workers)
        summary["out"] = str(claim.out)
        write_json(claim.tmp / "summary.json", summary)  # last: its presence marks completion
    summary["out"] = str(claim.out)
    return summary, table


def _run(tasks, sc, tmp, backend, scheduler, progress, seed, chunk, workers):
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq
    from tqdm import tqdm

    bar = tqdm(total=len(tasks), unit="chunk", desc=f"{sc.name} cohort", disable=not progress,
               leave=False)
    tables: dict[int, dict] = {}
    writer = None
    sink: list = []  # the open traces file
    sim_s = 0.0
    t0 = time.perf_counter()

    def on_result(r):
        nonlocal writer, sim_s
        tables[r["first"]] = r["table"]
        sim_s += r["simulated_s"]
        if r["traces"] is not None and tmp is not None:
            t = pa.table(r["traces"])
            if writer is None:  # (an open file: see nmes.io.outputs.write_parquet)
                sink.append(open(tmp / "traces.parquet", "wb"))  # noqa: SIM115 - closed below
                writer = pq.ParquetWriter(sink[0], t.schema)
            writer.write_table(t)
        bar.update(1)

    try:
        map_chunks(tasks, backend=backend, scheduler=scheduler, workers=workers,
                   on_result=on_result)
    finally:
        if writer is not None:
            writer.close()
        for f in sink:
            f.close()
        bar.close()
    wall = time.perf_counter() - t0
    cols = tables[min(tables)].keys()
    table = {k: np.concatenate([tables[a][k] for a in sorted(tables)]) for k in cols}
    summary = summarize(table, wall_s=wall, simulated_s=sim_s, extra={
        "scenario": sc.name, "mirrors": sc.mirrors, "seed": seed, "backend": backend,
        "chunk_subjects": chunk, "duration_s": sc.sim.duration_s,
        "trial_variation": tasks[0].variation,
        "seed_note": "the seed selects the subjects (and their trial variation): another "
                     "seed is another cohort",
        "provenance": provenance(seeds={"seed": seed}),
    })
    if tmp is not None:
        from nmes.io.outputs import write_parquet

        write_parquet(tmp / "cohort.parquet", pd.DataFrame(table),
                      {"nmes.scenario": sc.name, "nmes.seed": seed,
                       "nmes.units": "angles in deg, delays in s, input in "
                                     + getattr(sc.controller, "unit", "V")})
    return summary, table
