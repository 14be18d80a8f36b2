"""report.md: every study's claims and its published-versus-simulated rows."""

from __future__ import annotations

from pathlib import Path


def fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
            return f"{v:.3g}"
        return f"{v:.3f}".rstrip("0").rstrip(".") if abs(v) < 100 else f"{v:.1f}"
    return str(v)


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
    Path(path).write_text("\n".join(out) + "\n")
