"""report.md: every study's claims and its published-versus-simulated rows."""

from __future__ import annotations

import math
from pathlib import Path

SIG_DIGITS = 3  # every number of a report column has this many significant digits


def sig(v: float, n: int = SIG_DIGITS) -> str:
    """``v`` with ``n`` significant digits, trailing zeros kept (0.500, 12.0, 1230);
    scientific notation outside [1e-3, 1e5)."""
    if v == 0:
        return "0" if n <= 1 else "0." + "0" * (n - 1)
    r = float(f"{v:.{n - 1}e}")  # rounded first: 9.996 becomes 10.0, not 9.996
    mag = math.floor(math.log10(abs(r)))
    if not -3 <= mag < 5:
        return f"{v:.{n - 1}e}"
    dec = n - 1 - mag
    return f"{r:.{dec}f}" if dec > 0 else f"{round(r, dec):.0f}"


def fmt(v) -> str:
    """A report cell: floats with :data:`SIG_DIGITS` significant digits, so the digits
    of a column line up whatever the magnitude."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
            return sig(v) if math.isfinite(v) else str(v)
    return str(v)


def provenance_lines(prov: dict) -> list[tuple[str, str]]:
    """(label, value) rows of a provenance record, for the report's footer."""
    seeds = prov.get("seeds", {})
    plat = prov.get("platform", {})
    commit = prov.get("git_commit") or "not run from a git checkout"
    if prov.get("git_dirty"):
        commit += " (with uncommitted changes)"
    return [
        ("nmes version", str(prov.get("nmes_version"))),
        ("git commit", commit),
        ("command", str(prov.get("command"))),
        ("seed", str(seeds.get("seed"))),
        ("trial seeds", f"{len(seeds.get('trials', {}))} trials seeded (reproduction.json)"),
        ("platform", f"Python {plat.get('python')} on {plat.get('system')}"),
        ("created", str(prov.get("created_utc"))),
    ]


def _esc(s: str) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def claims_table(doc: dict) -> list[str]:
    lines = ["| study | claim | source | holds | statistic |", "|---|---|---|---|---|"]
    for s in doc["studies"]:
        for c in s["claims"]:
            stat = c["statistic"] + (f" ({c['reason']})" if c.get("reason") else "")
            lines.append(f"| {s['name']} | {_esc(c['text'])} | {_esc(c['source'])} | "
                         f"{'yes' if c['holds'] else '**no**'} | {_esc(stat)} |")
    return lines


def write_markdown(path: Path, doc: dict) -> None:
    sm = doc["summary"]
    out = [
        "# Reproduction of the dissertation's chapters 3-6 on virtual subjects",
        "",
        f"{len(doc['studies'])} studies; {sm['claims_holding']} of {sm['claims']} claims hold "
        f"in simulation; wall time {sm['wall_time_s']:.0f} s with {sm['jobs']} job(s).",
        "",
        "Angles are in degrees, voltages in volts, times in seconds. The subjects are "
        "simulated: see docs/experiments.md for what this can and cannot say about "
        "experiments on people.",
        "",
        "## Claims",
        "",
        *claims_table(doc),
        "",
    ]
    for s in doc["studies"]:
        out += [f"## {s['name']}: {s['title']}", "", f"Mirrors {s['mirrors']}.", ""]
        if s["description"]:
            out += [s["description"], ""]
        for n in s["notes"]:
            out += [f"- {n}"]
        if s["notes"]:
            out.append("")
        if s["rows"]:
            out += ["| quantity | unit | dissertation | simulated |", "|---|---|---|---|"]
            for r in s["rows"]:
                out.append(f"| {_esc(r['quantity'])} | {r['unit']} | {fmt(r['dissertation'])} "
                           f"| {fmt(r['simulated'])} |")
            out.append("")
        for f in s["figures"]:
            out += [f"![{f}]({f})", ""]
        if s["tables"]:
            out += ["Tables: " + ", ".join(f"[{t}]({t})" for t in s["tables"]), ""]
    if doc.get("provenance"):
        out += ["## Provenance", "", "| | |", "|---|---|"]
        out += [f"| {k} | {_esc(v)} |" for k, v in provenance_lines(doc["provenance"])]
        out.append("")
    Path(path).write_text("\n".join(out) + "\n")
