"""Write a reproduction: one folder per study (figures PNG, tables CSV, study.json),
reproduction.json, report.md and a self-contained report.html."""

from __future__ import annotations

import math
from pathlib import Path

from nmes.io.outputs import versions, write_json
from nmes.io.provenance import provenance


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if hasattr(v, "item") and not isinstance(v, (list, dict, str)):
        try:
            return _clean(v.item())
        except (ValueError, AttributeError):
            return v
    return v


def study_record(study, output, folder: Path) -> dict:
    """Write one study's files into ``folder``; return its reproduction.json entry."""
    folder.mkdir(parents=True, exist_ok=True)
    figures, tables = [], []
    for name, draw in output.figures.items():
        path = folder / f"{name}.png"
        draw(path)
        figures.append(f"{folder.name}/{path.name}")
    for name, frame in output.tables.items():
        path = folder / f"{name}.csv"
        frame.to_csv(path, index=False, float_format="%.6g")
        tables.append(f"{folder.name}/{path.name}")
    rec = {
        "name": study.name,
        "mirrors": study.mirrors,
        "title": study.title,
        "chapter": study.chapter,
        "description": study.description.strip(),
        "rows": [{k: _clean(v) for k, v in r.as_dict().items()} for r in output.rows],
        "claims": [{k: _clean(v) for k, v in c.as_dict().items()} for c in output.claims],
        "figures": figures,
        "tables": tables,
        "notes": list(output.notes),
    }
    write_json(folder / "study.json", rec)
    return rec


def write_all(out: Path, studies, outputs: dict, *, wall_s: float, jobs: int,
              timings: dict | None = None, seeds: dict | None = None) -> dict:
    from nmes.report.html import write_html
    from nmes.report.md import write_markdown

    out = Path(out)
    recs = [study_record(s, outputs[s.name], out / s.name) for s in studies]
    doc = {
        "studies": recs,
        "summary": {
            "claims": sum(len(r["claims"]) for r in recs),
            "claims_holding": sum(bool(c["holds"]) for r in recs for c in r["claims"]),
            "wall_time_s": round(wall_s, 1),
            "jobs": jobs,
            "trial_time_s": round(sum((timings or {}).values()), 1),
        },
        # Where the time goes: each trial's wall time in its worker, slowest first.
        "trial_seconds": {k: round(v, 2) for k, v in
                          sorted((timings or {}).items(), key=lambda kv: -kv[1])},
        "versions": versions(),
        "provenance": provenance(seeds=seeds or {"seed": 0}),
    }
    write_json(out / "reproduction.json", doc)
    write_markdown(out / "report.md", doc)
    write_html(out / "report.html", doc, out)
    return doc
