"""Where a result came from: one record written into every output nmes makes.

``provenance(seeds=...)`` returns the same fields for metrics.json and manifest.json
(``nmes run``), summary.json (cohorts), reproduction.json and report.html (``nmes
reproduce``)::

    {"nmes_version": "0.1.0",
     "git_commit": "151ff68...",   # None unless the package runs from a git checkout
     "git_dirty": False,           # tracked files changed since that commit (None: no checkout)
     "command": "nmes run rise-ch3 --seed 3",
     "seeds": {"seed": 3},         # every seed the output depends on, by name
     "platform": {"python": "3.11.7", "system": "Linux-...", "machine": "x86_64"},
     "created_utc": "2026-12-15T09:30:00Z"}

The command line is that of the current invocation: :func:`invocation` sets it for the
duration of a CLI command (``nmes.cli.main`` called with an argument list, as tests do,
records that list and not the test runner's ``sys.argv``).
"""

from __future__ import annotations

import contextvars
import os
import platform
import shlex
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

FIELDS = ("nmes_version", "git_commit", "git_dirty", "command", "seeds", "platform",
          "created_utc")

_argv: contextvars.ContextVar[tuple[str, ...] | None] = contextvars.ContextVar(
    "nmes_argv", default=None)


@contextmanager
def invocation(argv: Sequence[str]) -> Iterator[None]:
    """Record ``argv`` (program name first) as the command line of what runs inside."""
    token = _argv.set(tuple(argv))
    try:
        yield
    finally:
        _argv.reset(token)


def command_line() -> str:
    """The current command line, shell-quoted (``nmes`` for the program however started)."""
    argv = _argv.get()
    if argv is None:
        argv = (Path(sys.argv[0]).name, *sys.argv[1:])
    # bytes that are not UTF-8 (os.fsdecode's surrogates) as \xNN: every report and
    # manifest is UTF-8 text, and report.md could not be written with them
    return shlex.join(os.fsencode(a).decode("utf-8", "backslashreplace") for a in argv)


def _git(root: Path, *args: str) -> str | None:
    try:
        r = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                           timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def git_state() -> tuple[str | None, bool | None]:
    """(commit, dirty) of the checkout the package is imported from; (None, None) for an
    installed package (a wheel, or any folder that is not a git work tree). Asked anew
    each time (two git calls, milliseconds): a long process may outlive a commit."""
    import nmes

    root = Path(nmes.__file__).resolve().parent.parent.parent  # src/nmes -> repository
    if not (root / ".git").exists() or not (root / "src" / "nmes").is_dir():
        return None, None
    commit = _git(root, "rev-parse", "HEAD")
    if commit is None:
        return None, None
    status = _git(root, "status", "--porcelain", "--untracked-files=no")
    return commit, (None if status is None else bool(status))


def platform_info() -> dict:
    return {"python": platform.python_version(), "system": platform.platform(),
            "machine": platform.machine()}


def provenance(*, seeds: dict) -> dict:
    """The provenance record (fields in :data:`FIELDS`); ``seeds`` names every seed used."""
    from nmes import __version__

    commit, dirty = git_state()
    return {
        "nmes_version": __version__,
        "git_commit": commit,
        "git_dirty": dirty,
        "command": command_line(),
        "seeds": dict(seeds),
        "platform": platform_info(),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
