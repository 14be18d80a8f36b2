"""docs/safety.md defines every requirement the code cites; `nmes hw faults` lists the
fault matrix (issue 13, findings 1 and 8)."""

from __future__ import annotations

import re
from pathlib import Path

from nmes.hardware import cli
from nmes.hardware.faults import FAULTS

ROOT = Path(__file__).resolve().parents[2]


def test_every_requirement_cited_in_the_code_is_defined_in_safety_md():
    cited = set()
    for f in (ROOT / "src").rglob("*.py"):
        cited |= set(re.findall(r"\bR(\d+)\b", f.read_text()))
    text = (ROOT / "docs" / "safety.md").read_text()
    defined = set(re.findall(r"^- \*\*R(\d+) ", text, flags=re.M))
    assert cited and cited <= defined, sorted(cited - defined, key=int)
    assert defined == {str(k) for k in range(1, len(defined) + 1)}  # R1..Rn, no gap


def test_hw_faults_lists_every_fault_including_busy_then_newer(capsys):
    assert cli.main(["hw", "faults"]) == 0
    out = capsys.readouterr().out
    names = [line.split()[0] for line in out.splitlines() if line.strip()]
    assert names == list(FAULTS) and "device-busy-then-newer" in names
