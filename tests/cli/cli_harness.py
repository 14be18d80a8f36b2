"""Run the ``nmes`` command in-process or as a process, and check the contract every
command keeps: exit 0, 2 or 3; no traceback; a one-line error; nothing left that looks
complete unless it completed, and nothing hidden left behind."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from nmes.cli import main

# The file whose presence marks a complete result folder, per command.
COMPLETE_MARKERS = ("metrics.json", "summary.json", "tune.json", "reproduction.json")


@dataclass
class Outcome:
    code: int
    out: str
    err: str

    @property
    def error_lines(self) -> list[str]:
        return [ln for ln in self.err.splitlines()
                if ln.strip() and not ln.startswith("nmes: warning:")]


def run_inprocess(argv: list[str], cwd: Path) -> Outcome:
    """``nmes ARGV`` in this process, in ``cwd`` (stdout/stderr captured)."""
    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:  # argparse's usage errors, --help, --version
                code = exc.code if isinstance(exc.code, int) else f"SystemExit({exc.code!r})"
    finally:
        os.chdir(old)
    return Outcome(code, out.getvalue(), err.getvalue())


def run_process(argv: list[str], cwd: Path, timeout: float = 300, env=None) -> Outcome:
    e = {**os.environ, "MPLBACKEND": "Agg", **(env or {})}
    r = subprocess.run([sys.executable, "-m", "nmes.cli", *argv], cwd=cwd, capture_output=True,
                       text=True, timeout=timeout, env=e)
    return Outcome(r.returncode, r.stdout, r.stderr)


def leftovers(root: Path) -> list[str]:
    """Hidden partial folders and locks anywhere under ``root``."""
    bad = []
    for p in root.rglob("*"):
        if ".partial-" in p.name or p.name.endswith(".nmes-lock"):
            bad.append(str(p.relative_to(root)))
    return bad


def complete_folders(root: Path) -> list[Path]:
    return sorted({p.parent for m in COMPLETE_MARKERS for p in root.rglob(m)})


def check_contract(o: Outcome, root: Path, argv, *, before: set | None = None) -> None:
    """The promises of the CLI, for one command run in ``root``."""
    where = f"nmes {' '.join(map(str, argv))}"
    assert o.code in (0, 2, 3), f"{where}: exit {o.code}\n{o.err[-3000:]}"
    assert "Traceback" not in o.err and "Traceback" not in o.out, f"{where}:\n{o.err[-3000:]}"
    if o.code == 2:
        assert len(o.error_lines) == 1, f"{where}: not one line:\n{o.err}"
        assert o.error_lines[0].startswith("nmes: error:"), f"{where}: {o.err}"
    assert not leftovers(root), f"{where}: left {leftovers(root)}"
    new = [p for p in complete_folders(root) if before is None or p not in before]
    if o.code == 2:
        assert not new, f"{where}: exit 2 but {new} look complete"
