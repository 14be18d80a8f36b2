"""report.html: self-contained (figures embedded as base64 PNG), opens from disk."""

from __future__ import annotations

import base64
import html
from pathlib import Path

from nmes.report.md import fmt, provenance_lines

_CSS = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em;font-size:0.9em}
th,td{border:1px solid #ccc;padding:3px 7px;text-align:left;vertical-align:top}
th{background:#f0f0f0} .no{color:#b00;font-weight:bold} .yes{color:#070}
img{max-width:100%;border:1px solid #ddd;margin:0.5em 0} h2{border-bottom:1px solid #ccc}
.note{color:#555;font-size:0.9em}
"""


def _e(s) -> str:
    return html.escape(str(s))


def embed_png(path: Path) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img alt="{_e(Path(path).name)}" src="data:image/png;base64,{data}">'


def write_html(path: Path, doc: dict, root: Path) -> None:
    sm = doc["summary"]
    p = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        "<title>Reproduction of chapters 3-6</title>",
        f"<style>{_CSS}</style></head><body>",
        "<h1>Reproduction of the dissertation's chapters 3-6 on virtual subjects</h1>",
        f"<p>{len(doc['studies'])} studies; <b>{sm['claims_holding']} of {sm['claims']}</b> "
        f"claims hold in simulation; wall time {sm['wall_time_s']:.0f} s with {sm['jobs']} "
        "job(s). Angles in degrees, voltages in volts, times in seconds. The subjects are "
        "simulated (see docs/experiments.md).</p>",
        "<h2>Claims</h2><table><tr><th>study</th><th>claim</th><th>source</th><th>holds</th>"
        "<th>statistic</th></tr>",
    ]
    for s in doc["studies"]:
        for c in s["claims"]:
            cls = "yes" if c["holds"] else "no"
            reason = f"<br><span class='note'>{_e(c['reason'])}</span>" if c.get("reason") else ""
            p.append(f"<tr><td><a href='#{_e(s['name'])}'>{_e(s['name'])}</a></td>"
                     f"<td>{_e(c['text'])}</td><td>{_e(c['source'])}</td>"
                     f"<td class='{cls}'>{'yes' if c['holds'] else 'no'}</td>"
                     f"<td>{_e(c['statistic'])}{reason}</td></tr>")
    p.append("</table>")
    for s in doc["studies"]:
        p.append(f"<h2 id='{_e(s['name'])}'>{_e(s['name'])}: {_e(s['title'])}</h2>")
        p.append(f"<p>Mirrors {_e(s['mirrors'])}.</p>")
        if s["description"]:
            p.append(f"<p>{_e(s['description'])}</p>")
        if s["notes"]:
            p.append("<ul>" + "".join(f"<li class='note'>{_e(n)}</li>" for n in s["notes"])
                     + "</ul>")
        if s["rows"]:
            p.append("<table><tr><th>quantity</th><th>unit</th><th>dissertation</th>"
                     "<th>simulated</th></tr>")  # numbers: SIG_DIGITS significant digits
            for r in s["rows"]:
                p.append(f"<tr><td>{_e(r['quantity'])}</td><td>{_e(r['unit'])}</td>"
                         f"<td>{_e(fmt(r['dissertation']))}</td>"
                         f"<td>{_e(fmt(r['simulated']))}</td></tr>")
            p.append("</table>")
        for f in s["figures"]:
            p.append(embed_png(Path(root) / f))
        if s["tables"]:
            p.append("<p class='note'>Tables (CSV, next to this file): "
                     + ", ".join(_e(t) for t in s["tables"]) + "</p>")
    if doc.get("provenance"):
        p.append("<h2 id='provenance'>Provenance</h2><table>")
        for k, v in provenance_lines(doc["provenance"]):
            p.append(f"<tr><th>{_e(k)}</th><td><code>{_e(v)}</code></td></tr>")
        p.append("</table>")
    p.append("</body></html>")
    Path(path).write_text("\n".join(p) + "\n")
