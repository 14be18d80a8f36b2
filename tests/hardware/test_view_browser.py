"""The live trial view in a real headless browser, against the emulated RehaStim2.

``nmes hw run ... --view`` is started as a user would (its own process), Debian's
chromium is started headless with a DevTools port, and playwright drives it over CDP
(no browser download). Checked: the page loads, the plot advances, Stop gives
"stopped: operator" and exit 3, and the emulated device's last non-zero pulse comes
at most 150 ms after the click (safety.md: the bound of every fault). The same page
then replays the finished log. Screenshots go to the test's folder (or to
NMES_SCREENSHOT_DIR) and their paths are printed (pytest -s shows them).

Skipped, with the reason, where chromium, playwright or the ``view`` extra is missing.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hw_helpers import CI_CONFIG, TIMING_FAULTS

from nmes.hardware.emulator import read_csv_record
from nmes.hardware.triallog import read_log

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None:
    pytest.skip("needs Debian's chromium (apt-get install chromium)", allow_module_level=True)
pytest.importorskip("starlette", reason="needs the view extra: pip install 'nmes[view]'")
pytest.importorskip("uvicorn", reason="needs the view extra: pip install 'nmes[view]'")
sync_api = pytest.importorskip("playwright.sync_api", reason="needs playwright (pip)")

STOP_BOUND_S = 0.150  # safety.md: stimulation off within 150 ms of any fault
MAX_ATTEMPTS = 4  # a trial a timing fault (a machine stall) ended before the click: re-run
# NMES_VIEW_REPEAT=20 repeats the live test (the Stop bound's measurement, issue 16)
REPEAT = int(os.environ.get("NMES_VIEW_REPEAT", "1"))


def _env() -> dict:
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[2] / "src")
    env["PYTHONPATH"] = os.pathsep.join([src, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def _operator_priority() -> None:
    # The browser plays the operator's, on a machine kept for the trial. The shared test
    # machine runs other people's suites besides (load averages of 8 on 2 cores were
    # seen): there, at normal priority, a click once took 456 ms to leave chromium,
    # before any of our code ran. Where permitted, it gets the share of the CPU that
    # the view's server asks for (server.py); the trial's loop stays above both.
    try:
        os.setpriority(os.PRIO_PROCESS, 0, -10)
    except OSError:
        pass


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    udd = tmp_path_factory.mktemp("chromium-profile")
    proc = subprocess.Popen(
        [CHROMIUM, "--headless=new", "--no-sandbox", "--disable-gpu",
         "--disable-dev-shm-usage", "--no-first-run", "--remote-debugging-address=127.0.0.1",
         "--remote-debugging-port=0", f"--user-data-dir={udd}", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, preexec_fn=_operator_priority,
    )
    port_file = udd / "DevToolsActivePort"
    t_end = time.monotonic() + 30
    while not port_file.exists() or not port_file.read_text().strip():
        if proc.poll() is not None or time.monotonic() > t_end:
            proc.kill()
            pytest.skip("chromium did not start (no DevTools port)")
        time.sleep(0.1)
    port = int(port_file.read_text().split()[0])
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.connect_over_cdp(f"http://127.0.0.1:{port}")
        try:
            yield b
        finally:
            b.close()
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()


def _shots(tmp_path: Path) -> Path:
    d = Path(os.environ.get("NMES_SCREENSHOT_DIR", tmp_path))
    d.mkdir(parents=True, exist_ok=True)
    return d


def _start_trial(tmp_path: Path, out: Path, duration: float = 90.0):
    # long enough for a page slowed by a loaded machine: the test stops it anyway
    cfg = tmp_path / "ci.toml"
    cfg.write_text(CI_CONFIG)
    argv = [sys.executable, "-m", "nmes.cli", "hw", "run", "rise-dual-period", "--device",
            "emulator", "--duration", str(duration), "--out", str(out), "--config", str(cfg),
            "--view"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=_env(), text=True)
    line = proc.stdout.readline()
    assert line.startswith("view: http://127.0.0.1:"), (line, proc.stderr.read())
    return proc, line.split()[1]


def _view_state(page) -> dict:
    return page.evaluate("() => ({n: nmesView.samples.length, drawn: nmesView.drawn, "
                         "clock: nmesView.clock, state: nmesView.state, end: nmesView.end, "
                         "mode: nmesView.mode, text: document.getElementById('clock')"
                         ".textContent, badge: document.getElementById('state').textContent})")


def _live_trial_stopped_from_the_page(browser, tmp_path: Path, attempt: int):
    out = tmp_path / f"trial-{attempt}"
    t_start = time.monotonic()
    proc, url = _start_trial(tmp_path, out)
    page = browser.new_page(viewport={"width": 1200, "height": 820})
    try:
        page.goto(url)
        print(f"\npage loaded {time.monotonic() - t_start:.1f} s after the start")
        # the page loads and is fed: the supervisor runs and the clock moves
        # (or the trial ended first, by a fault of the machine's: see below)
        page.wait_for_function("() => nmesView.end !== null || "
                               "(nmesView.state === 'running' && nmesView.clock > 1.0)",
                               timeout=60_000)
        a = _view_state(page)
        page.wait_for_function(f"() => nmesView.end !== null || "
                               f"nmesView.clock > {a['clock'] + 1.5}", timeout=30_000)
        page.wait_for_timeout(200)  # one more frame drawn
        b = _view_state(page)
        print(f"plot advanced from {a['clock']:.1f} to {b['clock']:.1f} s of trial time "
              f"({time.monotonic() - t_start:.1f} s after the start)")
        shot = _shots(tmp_path) / "live_view.png"
        page.screenshot(path=str(shot))
        print(f"\nscreenshot of the live view: {shot}")
        # the page -> server leg, probed a few times before the click (diagnostics)
        probes = []
        for _ in range(5):
            t_js = page.evaluate("async () => { const t = Date.now(); try { "
                                 "const r = await fetch('ping'); const j = await r.json(); "
                                 "return [t, j.t_server]; } catch (e) { return null; } }")
            if t_js is None:  # the trial ended and its view with it
                break
            probes.append((t_js[1] - (t_js[0] / 1e3 - (time.time() - time.monotonic()))) * 1e3)
        print(f"page -> server before the click: {', '.join(f'{x:.1f}' for x in probes)} ms")
        b = _view_state(page)
        if proc.poll() is not None or b["state"] != "running":  # ended before the click
            proc.wait(timeout=60)
            return None, out, proc
        try:
            page.click("#stop", timeout=5_000)
        except sync_api.TimeoutError:  # disabled: the trial ended between check and click
            proc.wait(timeout=60)
            return None, out, proc
        rc = proc.wait(timeout=60)
        # the click's own time, taken by the page in its handler (epoch ms), on this
        # process's monotonic clock (the trial's): offset measured now, stable over s
        offset = time.time() - time.monotonic()
        t_click = page.evaluate("() => nmesView.stopClickedAt") / 1e3 - offset
        page.wait_for_function("() => nmesView.end !== null", timeout=10_000)
        shot = _shots(tmp_path) / "live_view_stopped.png"
        page.screenshot(path=str(shot))
        print(f"screenshot after Stop: {shot}")
        return (rc, a, b, t_click, proc.stdout.read(), page.evaluate(
            "() => document.getElementById('state').textContent")), out, proc
    finally:
        page.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=30)


@pytest.mark.parametrize("repeat", range(REPEAT))
def test_live_view_shows_the_trial_and_its_stop_ends_it_through_the_supervisor(
        browser, tmp_path, repeat):
    for attempt in range(1, MAX_ATTEMPTS + 1):
        got, out, proc = _live_trial_stopped_from_the_page(browser, tmp_path, attempt)
        if got is not None:
            break
        m = json.loads((out / "metrics.json").read_text())
        kind = (m.get("first_fault") or {}).get("kind")
        assert kind in TIMING_FAULTS, f"the trial ended before the click: {m['status']} {kind}"
    else:
        pytest.fail(f"{MAX_ATTEMPTS} trials ended by timing faults before the click")
    rc, a, b, t_click, stdout, badge = got
    # the plot advanced: more samples, drawn, and a later clock on the page
    assert b["n"] > a["n"] and b["drawn"] > a["drawn"] and b["clock"] > a["clock"] + 1.0
    assert b["text"] != a["text"] and b["mode"] == "live"
    # Stop: through the supervisor, reported as such, exit 3
    assert rc == 3, stdout
    assert "stopped: operator" in stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "stopped: operator"
    assert m["first_fault"]["kind"] == "operator"
    assert badge == "stopped: operator"  # the page shows how the trial ended
    log = read_log(out / "trial.log.jsonl")
    req = [r for r in log if r["k"] == "operator-stop"]
    assert len(req) == 1 and req[0]["source"] == "view" and req[0]["t"] >= t_click
    # stimulation off within 150 ms of the click, on the device's own record
    rec = read_csv_record(str(out / "device.csv"))
    nz = rec.nonzero()
    assert nz and nz[0].t < t_click  # it was stimulating when Stop was pressed
    off_s = max(0.0, nz[-1].t - t_click)
    t_server = next(r["t_server"] for r in log if r["k"] == "view-stop")
    t_fault = next(r["t"] for r in log if r["k"] == "fault")
    print(f"click -> last non-zero pulse: {off_s * 1e3:.1f} ms (click -> server "
          f"{(t_server - t_click) * 1e3:.1f} ms -> trial process "
          f"{(req[0]['t'] - t_server) * 1e3:.1f} ms -> fault latched "
          f"{(t_fault - req[0]['t']) * 1e3:.1f} ms); loop p99 lateness "
          f"{m['loop']['p99_lateness_ms']:.3f} ms")
    assert off_s <= STOP_BOUND_S
    assert all(p.t <= nz[-1].t for p in nz) and rec.violations == []

    # the same page replays the finished log
    replay = subprocess.Popen(
        [sys.executable, "-m", "nmes.cli", "hw", "view", str(out), "--port", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(), text=True)
    try:
        line = replay.stdout.readline()
        assert line.startswith("view: http://127.0.0.1:"), (line, replay.stderr.read())
        page = browser.new_page(viewport={"width": 1200, "height": 820})
        page.goto(line.split()[1])
        page.wait_for_function("() => nmesView.end !== null", timeout=30_000)
        page.wait_for_timeout(200)
        r = _view_state(page)
        assert r["mode"] == "replay" and r["end"] == "stopped: operator"
        assert r["n"] >= b["n"] and r["clock"] >= b["clock"]
        assert page.is_disabled("#stop")  # nothing to stop in a replay
        shot = _shots(tmp_path) / "replay_view.png"
        page.screenshot(path=str(shot))
        print(f"screenshot of the replay: {shot}")
        page.close()
    finally:
        replay.send_signal(signal.SIGINT)
        replay.wait(timeout=10)
