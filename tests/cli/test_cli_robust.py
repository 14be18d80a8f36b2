"""Issue 14, defect by defect: parallel runs, the memory and time estimate, signals,
inputs that passed validation, nonsense that was accepted, paths and names, options
that were silently ignored, and what the seed means."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_harness import check_contract, leftovers, run_inprocess, run_process

from nmes.io.outputs import OutputClaim

SHORT = ["--set", "sim.duration_s=0.3", "--set", "sim.settle_s=0.1", "--quiet"]


def _ok(o):
    assert o.code == 0, o.err


# ------------------------------------------------------------------- 1. parallel runs


def test_parallel_runs_with_the_default_folder_all_keep_their_results(tmp_path):
    """A sweep started in one second: every run gets its own folder."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    procs = [subprocess.Popen([sys.executable, "-m", "nmes.cli", "run", "rise-dual-period",
                               "--set", f"controller.ks={ks}", *SHORT], cwd=tmp_path,
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for ks in (8, 10, 12)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], [e for _, e in outs]
    folders = sorted((tmp_path / "runs").iterdir())
    assert len(folders) == 3 and not leftovers(tmp_path)
    ks = sorted(json.loads((f / "manifest.json").read_text())["scenario"]["controller"]["ks"]
                for f in folders)
    assert ks == [8.0, 10.0, 12.0]
    for f in folders:
        assert (f / "metrics.json").exists()


def test_two_runs_with_the_same_out_one_wins_the_other_exits_2(tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    argv = [sys.executable, "-m", "nmes.cli", "run", "rise-dual-period", *SHORT, "--out", "same"]
    procs = [subprocess.Popen(argv, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 2], outs
    loser = outs[[p.returncode for p in procs].index(2)][1]
    assert loser.count("\n") == 1 and "--out" in loser and "Traceback" not in loser
    assert (tmp_path / "same" / "metrics.json").exists() and not leftovers(tmp_path)


@pytest.mark.parametrize("argv", [
    ["run", "rise-dual-period", *SHORT],
    ["cohort", "rise-dual-period", "--subjects", "1", *SHORT],
    ["tune", "rise-dual-period", "--subjects", "1", "--param", "controller.ks=1:20",
     "--maxiter", "1", "--popsize", "1", *SHORT],
    ["reproduce", "table-3-2", "--quiet"],
    ["hw", "run", "rise-dual-period", "--device", "emulator", "--duration", "0.2"],
])
def test_a_claimed_out_is_refused_before_any_simulation(argv, tmp_path, monkeypatch):
    """The loser of a race on --out exits 2 before simulating (or touching a device)."""
    import nmes.cohort.runner as runner
    import nmes.experiments.registry as registry
    import nmes.experiments.studies.runner as studies_runner
    import nmes.hardware.rtloop as rtloop

    called = []

    def spy(*a, **k):
        called.append(a)
        raise AssertionError("simulated although the folder was taken")

    monkeypatch.setattr(registry.Built, "simulate", spy)
    monkeypatch.setattr(runner, "run_chunk", spy)
    monkeypatch.setattr(studies_runner, "run_trials", spy)
    monkeypatch.setattr(rtloop.RealTimeLoop, "run", spy)
    with OutputClaim(tmp_path / "same"):  # another process is writing it
        o = run_inprocess([*argv, "--out", "same"], tmp_path)
        assert o.code == 2 and not called, o.err
        assert len(o.error_lines) == 1 and "being written by another nmes process" in o.err


def test_an_out_given_as_a_link_is_followed_or_refused(tmp_path):
    """A rename onto the link failed, and the results went to <out>-2 with a warning that
    another program had filled the folder."""
    (tmp_path / "target").mkdir()
    (tmp_path / "link").symlink_to("target")
    (tmp_path / "dangling").symlink_to("missing/dir")
    o = run_inprocess(["run", "rise-dual-period", *SHORT, "--out", "link"], tmp_path)
    _ok(o)
    assert (tmp_path / "target" / "metrics.json").exists() and (tmp_path / "link").is_symlink()
    assert not list(tmp_path.glob("link-*")) and "filled by another program" not in o.err
    o = run_inprocess(["run", "rise-dual-period", *SHORT, "--out", "dangling"], tmp_path)
    assert o.code == 2 and "--out: dangling is a link to" in o.error_lines[0], o.err
    assert not (tmp_path / "missing").exists() and not leftovers(tmp_path)


def test_a_stale_lock_of_a_dead_process_does_not_block(tmp_path):
    lock = tmp_path / ".o.nmes-lock"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    import socket

    lock.write_text(f"{socket.gethostname()} {dead}\n")
    _ok(run_inprocess(["run", "rise-dual-period", *SHORT, "--out", "o"], tmp_path))
    assert (tmp_path / "o" / "metrics.json").exists() and not lock.exists()


# ------------------------------------------------------------ 2. memory and time


@pytest.mark.parametrize("argv, what", [
    (["cohort", "rise-dual-period", "--subjects", "1000000000000"], "--subjects"),
    (["run", "rise-dual-period", "--set", "sim.duration_s=86400"], "sim.duration_s"),
])
def test_the_estimate_refuses_what_cannot_fit(argv, what, tmp_path):
    # The limit is fixed so that the test does not depend on this machine's memory
    # (by default it is 80% of the memory available).
    t0 = time.perf_counter()
    o = run_process([*argv, "--quiet"], tmp_path, env={"NMES_MEMORY_LIMIT_MB": "16000"},
                    timeout=120)
    wall = time.perf_counter() - t0
    print(f"{argv[0]}: refused in {wall:.2f} s (process start to exit)")
    assert o.code == 2, o.err
    assert len(o.error_lines) == 1 and "Traceback" not in o.err
    line = o.error_lines[0]
    assert what in line and "needs about" in line and "the memory limit is 16.0 GB" in line
    assert not any(tmp_path.iterdir())


def test_the_estimate_refuses_a_search_that_would_take_years(tmp_path):
    o = run_inprocess(["tune", "rise-dual-period", "--subjects", "100000", "--param",
                       "controller.ks=1:20", "--param", "controller.beta=0.1:10",
                       "--popsize", "100", "--maxiter", "1000", "--quiet"], tmp_path)
    assert o.code == 2 and "--popsize" in o.err and "time limit" in o.err, o.err


def test_a_single_trial_memory_estimate_matches_the_measured_rate():
    """354 B per tick measured for the knee (io/budget.py); the formula gives 312."""
    from nmes.experiments.registry import build, get_scenario
    from nmes.io.budget import single_run

    b, _ = single_run(build(get_scenario("rise-dual-period", ["sim.duration_s=20"])))
    assert 250 <= b / 20_000 <= 450


# ----------------------------------------------------------------------- 3. signals


def _session_alive(sid: int) -> list[str]:
    out = subprocess.run(["ps", "-e", "-o", "pid=,sid=,stat=,args="], capture_output=True,
                         text=True).stdout
    rows = [ln.split(None, 3) for ln in out.splitlines()]
    return [r[3] for r in rows if len(r) == 4 and r[1] == str(sid) and not r[2].startswith("Z")]


def _stop_midway(argv, tmp_path, sig, *, ready, env=None):
    """Start ``nmes ARGV`` in its own session, wait until ``ready(tmp_path, sid)``, send
    ``sig``; return (exit status, seconds to exit, stderr, processes left)."""
    e = {**os.environ, "MPLBACKEND": "Agg", **(env or {})}
    p = subprocess.Popen([sys.executable, "-m", "nmes.cli", *argv], cwd=tmp_path, env=e,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    t_end = time.monotonic() + 240
    while not ready(tmp_path, p.pid):
        assert p.poll() is None, p.communicate()
        assert time.monotonic() < t_end, "the command never got going"
        time.sleep(0.2)
    t0 = time.monotonic()
    if sig == signal.SIGINT:
        os.killpg(p.pid, sig)  # Ctrl-C reaches the whole process group
    else:
        p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    wall = time.monotonic() - t0
    left = _session_alive(p.pid)
    for _ in range(15):  # reaping may lag the exit a little
        if not left:
            break
        time.sleep(0.2)
        left = _session_alive(p.pid)
    return p.returncode, wall, err, left


def _partial_exists(root, pid):
    return any(".partial-" in q.name for q in root.rglob("*"))


def _workers_running(n):
    """The partial folder exists and the session has ``n`` processes besides the main
    one (pool or cluster workers, multiprocessing's resource tracker)."""

    def ready(root, pid):
        return _partial_exists(root, pid) and len(_session_alive(pid)) >= n + 1

    return ready


def _after(delay, ready):
    seen = {}

    def r(root, pid):
        if not ready(root, pid):
            return False
        seen.setdefault("t", time.monotonic())
        return time.monotonic() - seen["t"] >= delay

    return r


@pytest.mark.parametrize("name, argv, sig, ready, code", [
    # Each signal must land mid-run on any machine: the work is chosen to last far longer
    # than the wait after the observable event (a fixed wait on short work lost the race
    # twice on a warm machine: the 30 s trial finished within 1.2 s of its folder's claim,
    # table-3-2 + table-3-3 within 4 s of the start; later a 120 s trial, once the engine
    # ran it faster, within 0.5 s). A 1,200 s trial: its simulation, the 1.2-million-sample
    # figure and Parquet take about 2.9 s after the claim on the idle 2-core machine.
    ("run", ["run", "rise-dual-period", "--set", "sim.duration_s=1200", "--quiet", "--out",
             "o"],
     signal.SIGTERM, _after(0.3, _partial_exists), 143),
    ("cohort local", ["cohort", "rise-dual-period", "--subjects", "20000", "--chunk", "50",
                      "--quiet", "--out", "o"], signal.SIGTERM, _after(3.0, _partial_exists),
     143),
    ("cohort dask", ["cohort", "rise-dual-period", "--subjects", "20000", "--chunk", "50",
                     "--backend", "dask", "--quiet", "--out", "o"], signal.SIGTERM,
     _after(6.0, _workers_running(3)), 143),
    ("cohort dask ctrl-c", ["cohort", "rise-dual-period", "--subjects", "20000", "--chunk",
                            "50", "--backend", "dask", "--quiet", "--out", "o"],
     signal.SIGINT, _after(6.0, _workers_running(3)), 130),
    # the robot studies run minutes of trials (and their kernels' first compile)
    ("reproduce --jobs 2", ["reproduce", "table-5-1", "table-5-3", "--jobs", "2", "--quiet",
                            "--out", "o"], signal.SIGTERM, _after(3.0, _workers_running(2)),
     143),
    # a search over 2,000 subjects, and a fit of 32 refined starts (about 2 min here)
    ("tune", ["tune", "rise-dual-period", "--subjects", "2000", "--param",
              "controller.ks=1:40", "--quiet", "--out", "o"], signal.SIGTERM,
     _after(3.0, _partial_exists), 143),
    ("fit ctrl-c", ["fit", "rec.csv", "--params", "k1,k2,k3,B1", "--starts", "32", "--refine",
                    "32", "--quiet", "--out", "o"], signal.SIGINT,
     _after(2.0, _partial_exists), 130),
])
def test_a_signal_stops_everything_and_leaves_nothing(name, argv, sig, ready, code, tmp_path):
    if argv[0] == "fit":
        import pandas as pd

        t = np.arange(0, 20, 0.001)
        pd.DataFrame({"time_s": t, "angle_deg": 10 + 5 * np.sin(t),
                      "amplitude_v": 20 + 15 * (np.sin(0.7 * t) > 0), "frequency_hz": 30.0}
                     ).to_csv(tmp_path / "rec.csv", index=False)
    if argv[0] in ("cohort", "tune"):
        # the stop is timed for the simulation, not for the first compile of the
        # multi-subject kernel: compile it (numba caches it on disk for the child) first
        from nmes.cohort.study import run_study

        run_study("rise-dual-period", subjects=40, chunk=40, progress=False,
                  overrides=["sim.duration_s=0.2", "sim.settle_s=0.1"])
    rc, wall, err, left = _stop_midway(argv, tmp_path, sig, ready=ready)
    print(f"{name}: exit {rc} {wall:.2f} s after the signal")
    assert rc == code, err
    assert not left, f"processes of the run still alive: {left}"
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err  # one line, no worker tracebacks
    assert not (tmp_path / "o").exists() and not leftovers(tmp_path)


@pytest.mark.parametrize("sig, code, says", [(signal.SIGTERM, 143, "terminated (SIGTERM)"),
                                              (signal.SIGINT, 130, "interrupted")])
def test_a_stop_that_a_library_turns_into_its_own_error_is_still_the_stop(sig, code, says,
                                                                         tmp_path,
                                                                         monkeypatch):
    # pydantic's schema build wraps what its callbacks raise in a SchemaError: SIGTERM
    # while the scenario models were built was "internal error: SchemaError", exit 1
    import nmes.experiments.registry as registry

    def stopped_inside_a_library(*a, **k):
        try:
            os.kill(os.getpid(), sig)
            time.sleep(1.0)  # the handler raises here
        except BaseException as exc:
            raise RuntimeError("a library's own error") from exc

    monkeypatch.setattr(registry, "get_scenario", stopped_inside_a_library)
    o = run_inprocess(["run", "rise-dual-period", *SHORT, "--out", "o"], tmp_path)
    assert o.code == code and o.error_lines == [f"nmes: {says}; no partial result was left"]
    assert not (tmp_path / "o").exists() and not leftovers(tmp_path)


@pytest.mark.parametrize("command, target", [
    # (the figure is drawing in its own process then: it is killed, nothing is left)
    (["run", "rise-dual-period", *SHORT], "nmes.experiments.run.write_parquet"),
    (["cohort", "rise-dual-period", "--subjects", "2", *SHORT], "nmes.io.outputs.write_parquet"),
])
def test_sigterm_in_the_write_phase_leaves_no_partial_folder(command, target, tmp_path,
                                                             monkeypatch):
    import importlib

    mod_name, fn = target.rsplit(".", 1)
    mod = importlib.import_module(mod_name)
    real = getattr(mod, fn)

    def then_sigterm(*a, **k):
        real(*a, **k)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1.0)  # the handler raises here

    monkeypatch.setattr(mod, fn, then_sigterm)
    o = run_inprocess([*command, "--out", "o"], tmp_path)
    assert o.code == 143 and "SIGTERM" in o.err
    assert not (tmp_path / "o").exists() and not leftovers(tmp_path)
    assert _children() == []


def _children() -> list[str]:
    """Command lines of this process's living child processes (from /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            state = stat.rsplit(")", 1)[1].split()[0]
            if ppid == os.getpid() and state != "Z":
                out.append((d / "cmdline").read_bytes().replace(b"\0", b" ").decode())
        except (OSError, ValueError, IndexError):
            continue
    return out


# --------------------------------------------- 4-8. one-line refusals, item by item

# (``tune knee-pd-2s`` was refused while cohorts ran only three controllers; the one engine
# runs every controller, so it is no longer refused: tests/engine cover it.)
REFUSED = [
    # 4. ranges that bypassed the schema
    (["tune", "rise-dual-period", "--subjects", "1", "--param", "controller.ks=-10:-1"],
     "--param: controller.ks=-10:-1 reaches -10"),
    (["tune", "rise-dual-period", "--subjects", "1", "--param", "controller.ks=1:20",
      "--param", "controller.ks=2:3"], "given twice"),
    (["tune", "rise-dual-period", "--subjects", "1", "--param", "controller.ks=1:20",
      "--constraint", "rms_input<=nan"], "--constraint: value must be a finite number"),
    (["tune", "rise-dual-period", "--subjects", "1", "--param", "controller.ks=1:20",
      "--constraint", "foo<=1"], "--constraint: unknown metric 'foo'"),
    (["tune", "rise-dual-period", "--subjects", "1", "--param", "controller.ks=1:20",
      "--popsize", "1000000"], "--popsize"),
    # 5. tracebacks on input that had passed validation
    (["cohort", "rise-dual-period", "--subjects", "1", "--set", "sim.input_delay_s=emd"],
     "sim.input_delay_s"),
    (["run", "rise-dual-period", "--set", "sim.input_limit=[]"], "sim.input_limit"),
    (["run", "rise-dual-period", "--set", "reference.joints=2"], "reference.joints"),
    (["hw", "run", "rise-dual-period", "--device", "emulator", "--seed", "-1"], "--seed"),
    (["cohort", "rise-dual-period", "--subjects", "1", "--backend", "dask", "--scheduler",
      "notaurl"], "--scheduler"),
    (["run", "rise-dual-period", "--out", "/proc/x"], "--out"),
    (["run", "rise-dual-period", "--out", "x" * 256], "--out"),
    (["hw", "run", "rise-dual-period", "--device", "emulator", "--out", "/proc/x"], "--out"),
    (["hw", "run", "rise-dual-period", "--device", "rehastim2:/dev/null", "--encoder",
      "json:loads"], "--encoder: json:loads raised TypeError"),
    # 6. accepted nonsense
    (["run", "rise-dual-period", "--set", "sim.input_delay_s=3", "--set", "sim.duration_s=2"],
     "shorter than the trial"),
    (["run", "rise-dual-period", "--set", "sim.settle_s=10", "--set", "sim.duration_s=2"],
     "sim.settle_s"),
    (["run", "rise-dual-period", "--set", "sim.input_limit=[-1]"], "sim.input_limit"),
    (["run", "rise-dual-period", "--set", "reference.amplitudes_deg=[500,500]"],
     "desired knee angle spans"),
    (["run", "rise-dual-period", "--set", "plant.load_mass=1e12"], "plant.load_mass"),
    (["run", "rise-dual-period", "--set", "sim.input_delay_s=0.0705"], "multiple of dt_s"),
    (["run", "rise-dual-period", "--set", "controller.ks=true"], "controller.ks"),
    (["run", "rise-dual-period", "--set", 'controller.ks="20"'], "controller.ks"),
    # a start window that overflowed or divided by zero (internal errors before)
    (["run", "rise-fatigue-6s", "--set", "reference.ramp_s=1e308"], "reference.ramp_s"),
    (["run", "dcal-tau3", "--set", "reference.ramp_s=1e-300"],
     "ramp_s must be 0 (no window) or at least 1e-06 s"),
    (["run", "rise-triple-period", "--set", "reference.ramp_s=1e-300"],
     "ramp_s must be 0 (no window) or at least 1e-06 s"),
    # values at the edge of the float range (internal errors before)
    (["run", "rise-single-6s", "--set", "reference.periods_s=[1e-300]"],
     "periods_s must all be > 0 and in [0.001, 1e+06] s"),
    (["run", "rise-steps-load", "--set", "reference.rise_s=1e308"], "reference.rise_s"),
    (["run", "rise-trial-15s", "--set", "disturbance.band_hz=[2, 1]"],
     "band_hz must be [low, high]"),
    (["run", "rise-trial-15s", "--set", "disturbance.band_hz=[1e308, -1e308]"],
     "disturbance.band_hz"),
    (["run", "nn-rise-dual-period", "--set", "controller.init_scale=1e308"],
     "controller.init_scale"),
    (["run", "robot-pid-comp-100ms", "--set", "plant.p2=1e308"], "plant.p2"),
    (["tune", "nn-rise-dual-period", "--subjects", "1", "--param",
      "controller.n_hidden=1:50"], "controller.n_hidden is a whole number (it is 25)"),
    (["run", "rise-dual-period", "--set", "plant.m=1e308"],
     "plant.m: Input should be less than or equal to 1000000"),
    (["hw", "run", "rise-dual-period", "--device", "emulator", "--set", "plant.k1=1e308"],
     "plant.k1"),
    (["run", "knee-pd-comp-2s", "--set", "controller.k_b=[]"],
     "controller.k_b: must be a number, one per channel"),
    (["hw", "run", "knee-pd-comp-2s", "--device", "emulator", "--set", "controller.k_b=[]"],
     "controller.k_b: must be a number, one per channel"),
    (["run", "robot-pid-comp-100ms", "--set", "controller.alpha2=[]"],
     "controller.alpha2: must be a number, one per channel"),
    (["run", "knee-pd-2s", "--set", "controller.kp=[1, 2]"],
     "controller.kp: must be a number, one per channel (1) or one per subject (1), got "
     "shape (2,)"),
    (["run", "dcal-tau3", "--set", "sim.integration_step_s=1e-300"],
     "integration_step_s must be at least dt_s / 100,000"),
    (["run", "dcal-tau3", "--set", "sim.dt_s=1e-300"], "sim.dt_s"),
    # a B of the wrong size or ragged (internal errors from numpy before)
    (["run", "robot-pd-comp-100ms", "--set", "controller.B=[[1,0,0],[0,1,0],[0,0,1]]"],
     "controller.B: must be a number, a 2 x 2 matrix"),
    (["run", "robot-pd-comp-100ms", "--set", "controller.B=[[1,2],[3]]"],
     "controller.B: must be a number, a 2 x 2 matrix"),
    (["run", "knee-pd-comp-2s", "--set", "controller.B=[[1,0],[0,1]]"],
     "controller.B: must be a number, a 1 x 1 matrix"),
    # an unset variable in a script (--out "$DIR") wrote into the default folder
    (["run", "rise-dual-period", "--out", ""], "--out: is empty; give a folder's name"),
    (["export", "runs/x", "--format", "csv", "--out", ""], "--out: is empty"),
    # argparse drops a value of "--": --out=-- wrote into the default folder instead
    (["run", "rise-dual-period", "--out=--"], "argument --out: '--' is not a value"),
    # 7. paths and names
    (["run", "rise-dual-period", "--set", "name=../../evil"], "scenario.name"),
    (["run", "missing.toml"], "file not found: missing.toml"),
    (["run", "notes.txt"], "file not found"),
    (["run", "."], "is a directory"),
    # 8. options that were silently ignored
    (["cohort", "rise-dual-period", "--subjects", "1", "--scheduler", "tcp://h:8786"],
     "--scheduler: is only used with --backend dask"),
    (["hw", "run", "rise-dual-period", "--device", "emulator", "--encoder", "os:getcwd"],
     "--encoder: is for a real device"),
]


@pytest.mark.parametrize("argv, says", REFUSED, ids=[" ".join(a)[:60] for a, _ in REFUSED])
def test_refused_in_one_line(argv, says, tmp_path):
    o = run_inprocess(argv, tmp_path)
    check_contract(o, tmp_path, argv)
    assert o.code == 2, o.err
    assert says in o.error_lines[0], o.err
    # nothing written (an empty runs/, the parent of a default folder, may be created)
    assert not [p for p in tmp_path.rglob("*") if p.name != "notes.txt" and not p.is_dir()]


NOT_REGULAR = [  # (argv, what the one line names); fifo.* is a named pipe, zero.* /dev/zero
    (["run", "fifo.toml"], "scenario: fifo.toml is not a regular file"),
    (["run", "extends-fifo.toml"], "(extended by extends-fifo.toml)"),
    (["run", "zero.toml"], "scenario: zero.toml is not a regular file"),
    (["hw", "run", "rise-dual-period", "--device", "emulator", "--config", "fifo.toml"],
     "--config: fifo.toml is not a regular file"),
    (["fit", "fifo.csv", "--out", "f"], "RECORDING: fifo.csv is not a regular file"),
    (["fit", "zero.csv", "--out", "f"], "RECORDING: zero.csv is not a regular file"),
    (["tune", "rise-dual-period", "--subject", "fifo.toml", "--param", "controller.ks=1:20",
      "--subjects", "1"],
     "--subject: fifo.toml is not a regular file"),
]


@pytest.mark.parametrize("argv, says", NOT_REGULAR, ids=[" ".join(a)[:50] for a, _ in NOT_REGULAR])
def test_a_pipe_or_device_is_refused_not_read(argv, says, tmp_path):
    """A named pipe blocked the reader for ever; a .toml link to /dev/zero was read until
    the memory ran out. Run as a process with a timeout, so a regression fails, not hangs."""
    for name in ("fifo.toml", "fifo.csv"):
        os.mkfifo(tmp_path / name)
    for name in ("zero.toml", "zero.csv"):
        (tmp_path / name).symlink_to("/dev/zero")
    (tmp_path / "extends-fifo.toml").write_text('extends = "fifo.toml"\n')
    o = run_process(argv, tmp_path, timeout=120)
    assert o.code == 2 and len(o.error_lines) == 1 and says in o.error_lines[0], o.err


def test_a_scenario_file_larger_than_16_mib_is_refused(tmp_path):
    big = tmp_path / "big.toml"
    with open(big, "w") as f:
        f.write('extends = "rise-dual-period"\n')
        f.write(("# padding\n") * (17 * 2**20 // 10))
    o = run_inprocess(["show", "big.toml"], tmp_path)
    assert o.code == 2 and "big.toml is larger than 16 MiB" in o.error_lines[0], o.err


@pytest.mark.parametrize("argv", [
    ["run", "robot-pd-comp-100ms", "--set", "controller.k_b=1e308"],
    ["run", "knee-pd-comp-2s", "--set", "controller.B=1e308"],
])
def test_library_warnings_are_one_line_each(argv, tmp_path):
    """A gain at the float range: the explicit sum's warning (lambda_max = inf) and no
    numpy overflow report, each warning on one "nmes: warning:" line (Python printed
    two lines with a source path), and the trial aborts (exit 3)."""
    argv = [*argv, *SHORT]
    o = run_inprocess(argv, tmp_path)
    check_contract(o, tmp_path, argv)
    assert o.code == 3, o.err
    lines = [ln for ln in o.err.splitlines() if ln.strip()]
    assert lines and all(ln.startswith("nmes: warning: ") for ln in lines), o.err
    assert "lambda_max = inf >= 1" in lines[0]


def test_the_emulated_subject_prints_no_numpy_reports(tmp_path):
    """A parameter that overflows the interpreted knee law inside the emulator process:
    no RuntimeWarning lines on the terminal (they came from the emulator's process,
    which shares the command's stderr), as the compiled law prints none."""
    argv = ["hw", "run", "rise-dual-period", "--device", "emulator", "--set", "plant.b=1e-300",
            "--set", "sim.duration_s=0.3", "--set", "sim.settle_s=0.1", "--out", "o"]
    o = run_process(argv, tmp_path)
    assert o.code in (0, 3), o.err
    assert "RuntimeWarning" not in o.err and "Traceback" not in o.err, o.err


def test_an_absurd_estimate_is_written_in_a_few_figures():
    """An estimate past a million units is written 1.2e+300, not in 300 digits (a 1e-300 s
    integration step, before it was refused, printed a 300-digit number of years)."""
    from nmes.io.budget import fmt_bytes, fmt_seconds

    assert fmt_seconds(1e300) == f"{1e300 / (365.25 * 86400):.1e} years"
    assert fmt_bytes(1e300) == "1.0e+288 TB"
    assert fmt_seconds(3 * 86400) == "3.0 days" and fmt_bytes(2.5e9) == "2.5 GB"
    assert fmt_bytes(999_999e12) == "999,999.0 TB"


def test_a_very_short_trial_runs_without_the_gain_check_crash(tmp_path):
    o = run_inprocess(["run", "rise-dual-period", "--set", "sim.duration_s=0.001", "--set",
                       "sim.input_delay_s=0", "--quiet", "--out", "o"], tmp_path)
    _ok(o)
    assert "gain_conditions" not in json.loads((tmp_path / "o" / "metrics.json").read_text())


def test_a_closed_pipe_is_not_an_error(tmp_path):
    for argv in (["list"], ["show", "rise-dual-period"]):
        p = subprocess.Popen([sys.executable, "-m", "nmes.cli", *argv], cwd=tmp_path,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        p.stdout.readline()
        p.stdout.close()  # as `| head -1` does
        err = p.stderr.read().decode()
        assert p.wait(timeout=120) == 0 and err == "", err


def test_a_closed_pipe_keeps_an_aborted_runs_status(tmp_path):
    """``nmes run ... | head -1`` of a trial that aborts: exit 3, as without the pipe (the
    pipe broke while the report was printed, before the status was returned: exit 0)."""
    p = subprocess.Popen([sys.executable, "-m", "nmes.cli", "run", "rise-dual-period",
                          "--set", "controller.ks=1e308", *SHORT, "--out", "o"], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         env={**os.environ, "MPLBACKEND": "Agg"})
    p.stdout.readline()
    p.stdout.close()  # as `| head -1` does
    err = p.stderr.read().decode()
    assert p.wait(timeout=300) == 3, err
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())["status"].startswith(
        "aborted")


@pytest.mark.parametrize("named, disk_full, says", [
    (True, True, "cannot write or read o/timeseries.parquet: No space left on device"),
    (False, True, "cannot write or read o: No space left on device"),
    # a full disk elsewhere (numba's cache, say) is not put on the results folder
    (False, False, "a file could not be written or read: No space left on device"),
])
def test_a_full_disk_is_one_line_naming_where_and_leaves_nothing(named, disk_full, says,
                                                                 tmp_path, monkeypatch):
    import errno

    import nmes.experiments.run as run
    from nmes.io import outputs

    def full(path, *a, **k):
        # a write through an open file (Parquet) names no file; an open names the
        # staging folder's file, which the user never sees: both are said by their place
        # in the results folder (was: "cannot write or read No space left on device")
        raise OSError(errno.ENOSPC, "No space left on device", *([str(path)] if named else []))

    monkeypatch.setattr(run, "write_parquet", full)
    monkeypatch.setattr(outputs, "_full", lambda folder: disk_full)
    o = run_inprocess(["run", "rise-dual-period", *SHORT, "--out", "o"], tmp_path)
    check_contract(o, tmp_path, ["run"])
    assert o.code == 2 and o.error_lines == [f"nmes: error: {says}"], o.err
    assert not (tmp_path / "o").exists()


def test_a_non_utf8_scenario_file_is_one_line(tmp_path):
    (tmp_path / "bad.toml").write_bytes(b"name = \"\xff\xfe\"\n")
    o = run_inprocess(["show", "bad.toml"], tmp_path)
    assert o.code == 2 and "not UTF-8" in o.err


def test_strict_numbers_in_a_file(tmp_path):
    (tmp_path / "s.toml").write_text('extends = "rise-dual-period"\n[controller]\nks = "20"\n')
    o = run_inprocess(["show", "s.toml"], tmp_path)
    assert o.code == 2 and "controller.ks" in o.err and "'20'" in o.err


# ------------------------------------------------------------- 7. paths and names


def test_extends_is_resolved_from_the_extending_files_folder(tmp_path):
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "a.toml").write_text('name = "a"\nextends = "b.toml"\n[controller]\nks = 7.5\n')
    (sub / "b.toml").write_text('extends = "rise-dual-period"\n[plant]\nload_mass = 9.0\n')
    (tmp_path / "b.toml").write_text('this would be the wrong file = [\n')
    o = run_inprocess(["show", "sub/a.toml"], tmp_path)
    _ok(o)
    sc = json.loads(o.out)
    assert sc["controller"]["ks"] == 7.5 and sc["plant"]["load_mass"] == 9.0
    (sub / "a.toml").write_text('extends = "gone.toml"\n')
    o = run_inprocess(["show", "sub/a.toml"], tmp_path)
    assert o.code == 2 and "file not found" in o.err and "extended by sub/a.toml" in o.err


def test_a_custom_file_does_not_inherit_the_builtins_labels(tmp_path):
    (tmp_path / "heavier.toml").write_text('extends = "rise-dual-period"\n'
                                           '[plant]\nload_mass = 9.0\n')
    o = run_inprocess(["show", "heavier.toml"], tmp_path)
    _ok(o)
    sc = json.loads(o.out)
    assert sc["name"] == "heavier" and sc["mirrors"] == "" and sc["title"] == ""

def test_a_folder_named_after_a_scenario_does_not_hide_the_builtin(tmp_path):
    # `nmes cohort rise-dual-period --out rise-dual-period` leaves such a folder, and the
    # name was then read as a path: "rise-dual-period is a directory, not a .toml file"
    # for the scenario itself and for every built-in that extends it
    (tmp_path / "rise-dual-period").mkdir()
    (tmp_path / "knee-pd-2s").write_text("not a scenario\n")
    for name in ("rise-dual-period", "hybrid-rise-dual-period", "knee-pd-2s"):
        o = run_inprocess(["show", name], tmp_path)
        _ok(o)
        assert json.loads(o.out)["name"] == name
    (tmp_path / "mine.toml").write_text('extends = "rise-dual-period"\n')
    o = run_inprocess(["show", "mine.toml"], tmp_path)
    _ok(o)
    assert json.loads(o.out)["controller"]["kind"] == "rise"
    # a bare name that is no built-in but a file here: told why it is not read
    (tmp_path / "myscenario").write_text("")
    o = run_inprocess(["show", "myscenario"], tmp_path)
    assert o.code == 2 and "unknown scenario 'myscenario'" in o.err
    assert "name ends in .toml" in o.err and len(o.err.strip().splitlines()) == 1



def test_a_deep_or_cyclic_extends_chain_is_refused(tmp_path):
    (tmp_path / "a.toml").write_text('extends = "b.toml"\n')
    (tmp_path / "b.toml").write_text('extends = "a.toml"\n')
    o = run_inprocess(["show", "a.toml"], tmp_path)
    assert o.code == 2 and "levels of extends" in o.err


@pytest.mark.parametrize("umask, mode", [(0o022, 0o755), (0o077, 0o700)])
def test_result_folders_follow_the_umask(umask, mode, tmp_path):
    code = (f"import os, sys; os.umask({umask}); from nmes.cli import main; "
            "sys.exit(main(['run', 'rise-dual-period', '--set', 'sim.duration_s=0.3', "
            "'--quiet', '--out', 'o']))")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300, env={**os.environ, "MPLBACKEND": "Agg"})
    assert r.returncode == 0, r.stderr
    assert stat.S_IMODE((tmp_path / "o").stat().st_mode) == mode


def test_an_empty_out_folder_keeps_its_mode(tmp_path):
    (tmp_path / "o").mkdir()
    os.chmod(tmp_path / "o", 0o751)
    _ok(run_inprocess(["run", "rise-dual-period", *SHORT, "--out", "o"], tmp_path))
    assert stat.S_IMODE((tmp_path / "o").stat().st_mode) == 0o751
    assert (tmp_path / "o" / "metrics.json").exists()


# ------------------------------------------------------------ 8. settable sections


def test_what_show_prints_is_settable(tmp_path):
    o = run_inprocess(["show", "rise-dual-period", "--set", "disturbance.kind=spasticity",
                       "--set", "disturbance.rms_nm=0.5", "--set", "sensor.kind=encoder"],
                      tmp_path)
    _ok(o)
    sc = json.loads(o.out)
    assert sc["disturbance"]["kind"] == "spasticity" and sc["disturbance"]["rms_nm"] == 0.5
    assert sc["sensor"]["kind"] == "encoder"


def test_tune_honours_no_variation(tmp_path):
    o = run_inprocess(["tune", "rise-dual-period", "--subjects", "1", "--param",
                       "controller.ks=5:15", "--maxiter", "1", "--popsize", "1",
                       "--no-variation", *SHORT, "--out", "t"], tmp_path)
    _ok(o)
    assert json.loads((tmp_path / "t" / "tune.json").read_text())["search"][
        "trial_variation"] is False


# ------------------------------------------------------------------ 9. the seed


def test_the_summary_says_what_the_seed_changes(tmp_path):
    o = run_inprocess(["run", "rise-dual-period", *SHORT, "--seed", "5", "--out", "a"], tmp_path)
    _ok(o)
    assert "every seed gives the same numbers" in o.out
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert m["seed"] == 5 and "every seed gives the same numbers" in m["seed_note"]
    o = run_inprocess(["run", "rise-trial-15s", *SHORT, "--out", "b"], tmp_path)
    _ok(o)
    assert "the seed draws: disturbance (spasticity), sensor noise" in o.out


def _closed(fds, read_only=False):
    def pre():
        for fd in fds:
            if read_only:  # what a launcher script left there after `2>&-`
                os.dup2(os.open(os.devnull, os.O_RDONLY), fd)
            else:
                os.close(fd)
    return pre


@pytest.mark.parametrize("fds, read_only", [((1,), False), ((2,), False), ((1, 2), False),
                                            ((2,), True)])
def test_closed_standard_streams_keep_the_exit_status_and_the_results(fds, read_only,
                                                                      tmp_path):
    # `nmes run ... 2>&-`: a warning or the error line raised (AttributeError on None, or
    # EBADF), so a good run ended with an internal error and no results
    def nmes(*argv):
        return subprocess.run([sys.executable, "-m", "nmes.cli", *argv], cwd=tmp_path,
                              preexec_fn=_closed(fds, read_only), timeout=300,
                              env={**os.environ, "MPLBACKEND": "Agg"},
                              **({} if 1 in fds else {"stdout": subprocess.DEVNULL}),
                              **({} if 2 in fds else {"stderr": subprocess.DEVNULL})).returncode

    assert nmes("run", "rise-dual-period", *SHORT, "--quiet", "--out", "o") == 0
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == [
        "figure.png", "manifest.json", "metrics.json", "timeseries.parquet"]
    assert nmes("run", "no-such-scenario") == 2


_RUN = ["run", "rise-dual-period", *SHORT, "--out", "o"]


@pytest.mark.parametrize("argv, env, says", [
    # a debugging switch: an internal NotImplementedError (hw run: a traceback of the
    # emulated device and an internal EOFError)
    (_RUN, {"NUMBA_DISABLE_JIT": "1"},
     "NUMBA_DISABLE_JIT is set: the engine runs its laws compiled only; unset it"),
    (["hw", "run", "rise-dual-period", "--device", "emulator", "--duration", "1", "--out",
      "o"], {"NUMBA_DISABLE_JIT": "1"},
     "NUMBA_DISABLE_JIT is set: the engine runs its laws compiled only; unset it"),
    # numba's ValueError at its import
    (_RUN, {"NUMBA_NUM_THREADS": "0"}, "numba cannot start: Number of threads specified "
     "must be > 0. (see the NUMBA_* environment variables)"),
    # matplotlib's ValueError at import (in the figure process for run); the figures are
    # drawn with Agg whatever it says
    *[(argv, {"MPLBACKEND": "nope"}, "matplotlib cannot start: Key backend: 'nope' is not a "
       "valid value for backend (nmes draws its figures with Agg; unset MPLBACKEND or mend "
       "the setting)") for argv in (_RUN, ["reproduce", "table-3-6", "--quiet", "--out", "o"])],
])
def test_an_environment_a_library_refuses_is_one_line(argv, env, says, tmp_path):
    o = run_process(argv, tmp_path, env=env)
    assert o.code == 2 and o.err.strip() == f"nmes: error: {says}", o.err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv, code, says", [
    (["run", "rise-dual-period", *SHORT, "--out", "o"], 0,
     "nmes: warning: the report could not be written to standard output (No space left on "
     "device); the results are complete"),
    (["show", "rise-dual-period"], 2,
     "nmes: error: standard output could not be written (No space left on device)"),
])
def test_a_full_standard_output_is_not_put_on_the_commands_files(argv, code, says, tmp_path):
    # `nmes run ... > log` on a full disk: the results were complete, yet it said "a file
    # could not be written or read" with exit 2
    with open("/dev/full", "w") as full:
        r = subprocess.run([sys.executable, "-m", "nmes.cli", *argv], cwd=tmp_path,
                           stdout=full, stderr=subprocess.PIPE, text=True, timeout=300,
                           env={**os.environ, "MPLBACKEND": "Agg"})
    assert r.returncode == code and r.stderr.strip() == says, r.stderr
    if argv[0] == "run":
        assert (tmp_path / "o" / "metrics.json").exists()
