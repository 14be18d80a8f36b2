"""The live view without a browser: the log reader, the server's endpoints, the CLI's
bad input. (The browser test is test_view_browser.py.)"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from nmes.hardware import cli
from nmes.hardware.triallog import TrialLog
from nmes.hardware.view.logreader import LogTail


def _write_trial(path: Path, *, t0: float = 100.0, n: int = 1000, end: bool = True) -> None:
    """A small log as the loop writes it: rest posture, RUNNING at t0, 1 kHz samples."""
    log = TrialLog(path, clock=lambda: 0.0)
    log.event("meta", t0 - 1.0, scenario="rise-dual-period", device="emulator",
              duration_s=n / 1000)
    for k in range(20):  # the rest window, before RUNNING: not plotted
        log.sample(t0 - 0.2 + k * 0.001, t0 - 0.2 + k * 0.001, 0.07, 0.0, True)
    log.event("state", t0 - 0.01, old="idle", new="armed", why="arm")
    log.event("state", t0, old="armed", new="running", why="start")
    for k in range(n):
        t = t0 + (k + 1) * 0.001
        log.sample(t, t, math.radians(10 + k * 0.01), 0.0, k != 500)
        if k % 33 == 0:
            log.command(t, 20.0 + k * 0.01, 2 * (k // 100), math.radians(12.0))
    log.event("state", t0 + 1.0, old="running", new="fault", why="operator")
    log.event("fault", t0 + 1.0, fault="operator", message="stop requested by the operator")
    if end:
        log.event("end", t0 + 1.2, status="stopped: operator")
    log.close()


def test_log_reader_turns_the_log_into_trial_time_degrees_and_at_most_100_hz(tmp_path):
    p = tmp_path / "trial.log.jsonl"
    _write_trial(p)
    tail = LogTail(p)
    b = tail.poll()
    # samples: from RUNNING on only, 10 ms apart at most 100 per s, rejected ones left out
    ts = [s[0] for s in b["samples"]]
    assert ts[0] == pytest.approx(0.001) and all(t > 0 for t in ts)
    assert all(b2 - a2 >= 0.01 - 1e-9 for a2, b2 in zip(ts, ts[1:]))
    assert 95 <= len(ts) <= 101
    assert b["samples"][0][1] == pytest.approx(10.0)  # degrees (the log holds radians)
    assert 0.501 not in ts
    # commands: every one, with q_d in degrees, volts and mA
    assert len(b["cmds"]) == len(range(0, 1000, 33))
    assert b["cmds"][1] == [pytest.approx(0.034), pytest.approx(12.0), pytest.approx(20.33), 0]
    # supervisor state, first fault, the end and the trial clock
    assert b["state"] == "fault" and b["end"] == "stopped: operator"
    assert b["fault"] == {"kind": "operator", "message": "stop requested by the operator",
                          "t": pytest.approx(1.0)}
    assert b["clock_s"] == pytest.approx(1.0, abs=0.002)
    assert b["meta"]["scenario"] == "rise-dual-period"
    assert [e["k"] for e in b["events"]] == ["meta", "state", "state", "state", "fault", "end"]
    assert tail.poll()["samples"] == []  # nothing new


def test_log_reader_leaves_out_damaged_records_and_keeps_drawing(tmp_path):
    """A record that is not an object, or whose numbers are not numbers, raised in the
    view's server (TypeError, ValueError): the page stopped updating."""
    p = tmp_path / "trial.log.jsonl"
    _write_trial(p)
    good = LogTail(p).poll()
    lines = p.read_text().splitlines()
    bad, n_cmd = [], 0
    for i, ln in enumerate(lines):
        r = json.loads(ln)
        if r["k"] == "sample" and i % 50 == 0:
            r["q"] = [1, 2]
        if r["k"] == "cmd":
            n_cmd += 1
            if n_cmd % 2 == 0:
                r["ma"] = "x"
        bad.append(json.dumps(r))
        if i == 30:
            bad += ["[1, 2]", '"text"', '{"k": "sample", "t": Infinity, "q": 0}']
    p.write_text("\n".join(bad) + "\n")
    b = LogTail(p).poll()
    assert 0 < len(b["samples"]) <= len(good["samples"]) and 0 < len(b["cmds"]) < len(good["cmds"])
    assert all(isinstance(s[1], float) for s in b["samples"])
    assert b["end"] == good["end"] and b["clock_s"] == good["clock_s"]


def test_log_reader_waits_for_whole_lines_and_readers_share_one_descriptor(tmp_path):
    p = tmp_path / "trial.log.jsonl"
    _write_trial(p, end=False)
    fd = os.open(p, os.O_RDONLY)
    try:
        a, b = LogTail(fd), LogTail(fd)
        first = a.poll()
        assert first["end"] is None and first["state"] == "fault"
        # a line written in two pieces is read once it is whole
        with open(p, "ab") as f:
            f.write(b'{"k":"end","t":101.2,"sta')
            f.flush()
            assert a.poll()["end"] is None
            f.write(b'tus":"stopped: operator"}\n')
        # the trial's folder is renamed when it ends: the descriptor still reads it
        p.rename(tmp_path / "moved.jsonl")
        assert a.poll()["end"] == "stopped: operator"
        whole = b.poll()  # the second reader starts from the beginning, on its own
        assert whole["end"] == "stopped: operator" and len(whole["samples"]) == \
            len(first["samples"])
    finally:
        os.close(fd)


# -- the server -------------------------------------------------------------------

def _env() -> dict:
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[2] / "src")
    env["PYTHONPATH"] = os.pathsep.join([src, env.get("PYTHONPATH", "")])
    return env


@pytest.fixture
def server(tmp_path):
    pytest.importorskip("starlette", reason="needs the view extra: pip install 'nmes[view]'")
    pytest.importorskip("uvicorn", reason="needs the view extra: pip install 'nmes[view]'")
    procs = []

    def start(*, live: bool, speed: float = 0.0):
        p = tmp_path / "trial.log.jsonl"
        if not p.exists():
            _write_trial(p)
        argv = [sys.executable, "-m", "nmes.hardware.view.server", "--log", str(p),
                "--port", "0", "--speed", str(speed)] + (["--live"] if live else [])
        proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, env=_env())
        procs.append(proc)
        line = proc.stdout.readline().decode()
        assert line.startswith("view: http://127.0.0.1:"), proc.stderr.read()
        return proc, line.split()[1]

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _get(url: str, *, method: str = "GET", host: str | None = None, timeout: float = 10):
    req = urllib.request.Request(url, method=method, data=b"" if method == "POST" else None)
    if host:
        req.add_header("Host", host)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, r.headers.get("content-type", ""), r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.headers.get("content-type", ""), e.read()


def _first_event(url: str) -> dict:
    with urllib.request.urlopen(url + "events", timeout=10) as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        for raw in r:
            if raw.startswith(b"data: "):
                return json.loads(raw[6:])
    raise AssertionError("no event")


def test_live_server_serves_the_page_its_events_and_passes_stop_on(server):
    proc, url = server(live=True)
    status, ctype, page = _get(url)
    assert status == 200 and ctype.startswith("text/html")
    assert b'<script src="view.js">' in page and b'id="stop"' in page
    status, ctype, js = _get(url + "view.js")
    assert status == 200 and "javascript" in ctype
    for body in (page, js):  # nothing is loaded from elsewhere at run time
        assert b"http://" not in body and b"https://" not in body and b"//cdn" not in body
    b = _first_event(url)
    assert b["mode"] == "live" and b["end"] == "stopped: operator" and b["samples"]
    # Stop: 202 here, and one "stop" line on stdout for the trial's process
    status, _, body = _get(url + "stop", method="POST")
    assert status == 202 and json.loads(body) == {"requested": "operator stop"}
    word, t_server = proc.stdout.readline().split()
    assert word == b"stop" and 0 < time.monotonic() - float(t_server) < 10
    # a page that reached us under another name (DNS rebinding) is refused
    assert _get(url + "stop", method="POST", host="evil.example:80")[0] == 403
    assert _get(url, host="evil.example")[0] == 403
    # the trial's process going away (its end of stdin closing) ends the server
    proc.stdin.close()
    assert proc.wait(timeout=10) == 0


def test_replay_server_has_nothing_to_stop_and_paces_by_speed(server):
    proc, url = server(live=False)
    status, _, body = _get(url + "stop", method="POST")
    assert status == 409 and "replay" in json.loads(body)["error"]
    b = _first_event(url)
    assert b["mode"] == "replay" and b["end"] == "stopped: operator" and len(b["samples"]) > 90
    proc.kill()
    proc.wait()
    proc, url = server(live=False, speed=2.0)
    t = time.monotonic()
    batches = []
    with urllib.request.urlopen(url + "events", timeout=20) as r:
        for raw in r:
            if raw.startswith(b"data: "):
                batches.append(json.loads(raw[6:]))
                if batches[-1]["end"]:
                    break
    wall = time.monotonic() - t
    # 1.2 s of trial at 2x: about 0.6 s, in several batches (not all at once)
    assert len(batches) >= 3 and wall >= 0.4
    assert sum(len(x["samples"]) for x in batches) == len(b["samples"])


# -- the CLI's bad input ------------------------------------------------------------

def test_view_port_out_of_range_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["hw", "run", "rise-dual-period", "--device", "emulator", "--view", "70000"])
    assert e.value.code == 2
    assert "a port in [0, 65535]" in capsys.readouterr().err


def test_view_port_in_use_is_refused_before_the_device_is_touched(tmp_path, capsys):
    pytest.importorskip("starlette", reason="needs the view extra")
    pytest.importorskip("uvicorn", reason="needs the view extra")
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    port = busy.getsockname()[1]
    out = tmp_path / "trial"
    try:
        rc = cli.main(["hw", "run", "rise-dual-period", "--device", "emulator", "--duration",
                       "1", "--out", str(out), "--view", str(port)])
    finally:
        busy.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--view" in err[0] and str(port) in err[0]
    assert "Traceback" not in err[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []  # nothing half-written


def test_replay_of_a_missing_log_is_a_one_line_error(tmp_path, capsys):
    rc = cli.main(["hw", "view", str(tmp_path / "nope")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "no trial log" in err[0]


def test_sigint_ends_a_trial_with_a_view_and_its_server(tmp_path):
    pytest.importorskip("starlette", reason="needs the view extra")
    pytest.importorskip("uvicorn", reason="needs the view extra")
    import signal

    from hw_helpers import CI_CONFIG

    cfg = tmp_path / "ci.toml"
    cfg.write_text(CI_CONFIG)
    out = tmp_path / "trial"
    proc = subprocess.Popen(
        [sys.executable, "-m", "nmes.cli", "hw", "run", "rise-dual-period", "--device",
         "emulator", "--duration", "60", "--out", str(out), "--config", str(cfg), "--view"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env())
    try:
        url = proc.stdout.readline().decode().split()[1]
        port = int(url.rstrip("/").rsplit(":", 1)[1])
        t_end = time.monotonic() + 60
        state = ""
        while state != "running" and time.monotonic() < t_end:
            time.sleep(0.5)
            state = _first_event(url)["state"]
        assert state == "running"
        t_sig = time.monotonic()
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=30)
        print(f"\nexit {(time.monotonic() - t_sig) * 1e3:.0f} ms after SIGINT")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert rc == 3
    assert json.loads((out / "metrics.json").read_text())["status"] == "interrupted"
    with pytest.raises(OSError):  # the view's server went with the trial
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
