"""``nmes compile``: each distinct kernel once, into numba's cache, over N processes."""

import importlib.util
import signal
import sys
import time
from pathlib import Path

import pytest
from cli_harness import check_contract, run_inprocess, run_process
from test_cli_robust import _session_alive, _stop_midway

import nmes
from nmes.experiments.precompile import plan


def test_scenarios_that_share_a_kernel_are_compiled_once():
    names = ["rise-single-2s", "rise-dual-period", "knee-pd-2s", "robot-pd-comp-50ms",
             "robot-pd-comp-200ms"]
    groups = plan(names)
    assert groups == [("rise-single-2s", ["rise-single-2s", "rise-dual-period"]),
                      ("knee-pd-2s", ["knee-pd-2s"]),
                      ("robot-pd-comp-50ms", ["robot-pd-comp-50ms", "robot-pd-comp-200ms"])]


def test_compile_fills_an_empty_cache_and_loads_from_it(tmp_path):
    cache = tmp_path / "cache"
    argv = ["compile", "knee-pd-2s", "robot-pd-50ms", "--jobs", "2"]
    o = run_process(argv, tmp_path, env={"NUMBA_CACHE_DIR": str(cache)})
    check_contract(o, tmp_path, argv)
    assert o.code == 0, o.err
    assert "kernels of 2 scenarios compiled or loaded" in o.out
    assert "  knee-pd-2s: " in o.out and "  robot-pd-50ms: " in o.out
    built = _cache_files(cache)
    assert any("run_ticks" in n for n in built), built
    # a second call finds every kernel in the cache: no new index or build
    o = run_process(argv + ["--quiet"], tmp_path, env={"NUMBA_CACHE_DIR": str(cache)})
    assert o.code == 0 and o.out.count("\n") == 1, o.out
    assert _cache_files(cache) == built
    # and so does a run in a process of its own, which compiles nothing either: the
    # workers' builds are for the same CPU features (the vector width) as every process's
    # (a worker that set numba's compiler up before the engine chose them compiled for
    # others, which no later process loaded)
    o = run_process(["run", "knee-pd-2s", "--set", "sim.duration_s=0.3", "--quiet", "--out",
                     "r"], tmp_path, env={"NUMBA_CACHE_DIR": str(cache)})
    assert o.code == 0, o.err
    assert _cache_files(cache) == built


def _cache_files(cache: Path) -> dict[str, int]:
    """numba's index and build files under ``cache``, with their sizes (an index grows
    by an entry for each new build)."""
    return {str(p.relative_to(cache)): p.stat().st_size for p in sorted(cache.rglob("*.nb[ic]"))}


def test_compile_writes_the_packages_bytecode(tmp_path, monkeypatch):
    # where Python is told not to write it (PYTHONDONTWRITEBYTECODE), every command would
    # compile the package's modules from source at start; the prefix keeps the test's
    # bytecode out of the source tree
    monkeypatch.setattr(sys, "pycache_prefix", str(tmp_path / "pyc"))
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    sources = sorted(Path(nmes.__file__).parent.rglob("*.py"))
    assert not any(Path(importlib.util.cache_from_source(str(p))).exists() for p in sources)
    o = run_inprocess(["compile", "rise-dual-period", "--quiet"], tmp_path)
    assert o.code == 0, o.err
    missing = [str(p) for p in sources
               if not Path(importlib.util.cache_from_source(str(p))).exists()]
    assert not missing, missing[:3]


@pytest.mark.parametrize("argv, says", [
    (["compile", "no-such-scenario"], "unknown scenario 'no-such-scenario'"),
    (["compile", "--jobs", "0"], "--jobs: must be an integer from 1 to 64"),
    (["compile", "--jobs", "nan"], "--jobs: must be an integer from 1 to 64"),
])
def test_bad_input_is_one_line(argv, says, tmp_path):
    o = run_inprocess(argv, tmp_path)
    check_contract(o, tmp_path, argv)
    assert o.code == 2 and says in o.error_lines[0], o.err


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_stops_the_workers(sig, code, tmp_path):
    # an empty cache: the workers are compiling when the signal comes
    seen = {}

    def ready(root, sid):  # the main process and both workers are up, for 2 s
        if len(_session_alive(sid)) < 3:
            return False
        seen.setdefault("t", time.monotonic())
        return time.monotonic() - seen["t"] >= 2.0

    rc, wall, err, left = _stop_midway(["compile", "--jobs", "2"], tmp_path, sig,
                                       ready=ready,
                                       env={"NUMBA_CACHE_DIR": str(tmp_path / "cache")})
    assert rc == code, err
    assert not left, f"processes still alive: {left}"
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
