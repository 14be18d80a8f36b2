"""Tick lateness of ``nmes hw run`` against the emulator, with and without the live view.

    python benchmarks/view_lateness.py [--rounds 4] [--duration 8]

Each round runs one trial per condition, interleaved so that the machine's other load falls on
all of them alike:

    none      no view
    server    --view, no page open (the server process alone)
    browser   --view, a headless chromium page showing the trial the whole time
    stalled   --view, a client that asks for /events and then never reads (a slow or
              hung browser), plus one that connects and goes away (a closed tab)

and prints each trial's p99 and max lateness (metrics.json, loop), per condition the
median over rounds, and for each view condition the paired comparison with "none" (the
round-by-round difference of p99: its median, how many rounds were worse, and the
one-sided Wilcoxon signed-rank p-value for "worse with the view"; "no worse" when that
p-value is at least 0.05). Needs Debian's chromium, playwright and the ``view`` extra. The
limits are the hardware tests' relaxed timing limits (tests/hardware/hw_helpers.py),
so that a whole-machine stall does not end a trial early.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CI_CONFIG = ("[limits]\nstale_s = 0.04\nheartbeat_timeout_s = 0.2\n"
             "[loop]\noverrun_max_gap_s = 0.08\n")


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    return env


def _trial(work: Path, name: str, duration: float, view: str, browser) -> dict:
    out = work / name
    argv = [sys.executable, "-m", "nmes.cli", "hw", "run", "rise-dual-period", "--device",
            "emulator", "--duration", str(duration), "--out", str(out), "--config",
            str(work / "ci.toml")] + (["--view"] if view != "none" else [])
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            env=_env(), text=True)
    held = []
    page = None
    if view != "none":
        url = proc.stdout.readline().split()[1]
        host, port = url.split("//")[1].rstrip("/").split(":")
        if view == "server":
            pass
        elif view == "browser":
            page = browser.new_page(viewport={"width": 1200, "height": 820})
            page.goto(url)
        else:
            s = socket.socket()
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # fills at once
            s.connect((host, int(port)))
            s.sendall(b"GET /events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            held.append(s)  # never read
            c = socket.create_connection((host, int(port)))
            c.sendall(b"GET /events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            c.close()  # a closed tab
    proc.wait()
    for s in held:
        s.close()
    if page is not None:
        page.close()
    m = json.loads((out / "metrics.json").read_text())
    return {"status": m["status"], **m["loop"]}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--duration", type=float, default=8.0)
    ap.add_argument("--conditions", default="none,server,browser,stalled",
                    help="comma-separated, of: none, server, browser, stalled")
    args = ap.parse_args()
    chromium = shutil.which("chromium")
    if chromium is None:
        print("needs Debian's chromium (apt-get install chromium)")
        return 2
    from playwright.sync_api import sync_playwright

    work = Path(tempfile.mkdtemp(prefix="view-lateness-"))
    (work / "ci.toml").write_text(CI_CONFIG)
    udd = work / "profile"
    chrome = subprocess.Popen(
        [chromium, "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0",
         f"--user-data-dir={udd}", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    port_file = udd / "DevToolsActivePort"
    while not port_file.exists() or not port_file.read_text().strip():
        time.sleep(0.1)
    ap_conditions = args.conditions.split(",")
    rows: dict[str, list[dict]] = {c: [] for c in ap_conditions}
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.connect_over_cdp(
                f"http://127.0.0.1:{int(port_file.read_text().split()[0])}")
            for r in range(args.rounds):
                for view in rows:
                    row = _trial(work, f"{view}-{r}", args.duration, view, browser)
                    rows[view].append(row)
                    print(f"round {r} {view:<8} {row['status']:<10} p99 "
                          f"{row['p99_lateness_ms']:7.3f} ms  max {row['max_lateness_ms']:7.2f}"
                          f" ms  overruns {row['overruns']}", flush=True)
            browser.close()
    finally:
        chrome.terminate()
        chrome.wait()
    print(f"\nmedian over {args.rounds} rounds of {args.duration:g} s trials "
          f"({os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}):")
    for view, rs in rows.items():
        print(f"  {view:<8} p99 lateness {statistics.median(x['p99_lateness_ms'] for x in rs):7.3f}"
              f" ms   max {statistics.median(x['max_lateness_ms'] for x in rs):7.2f} ms   "
              f"overruns {statistics.median(x['overruns'] for x in rs):g}")
    if "none" in rows and len(rows["none"]) >= 5:
        from scipy.stats import wilcoxon

        base = [x["p99_lateness_ms"] for x in rows["none"]]
        print("\npaired with 'none' (p99 lateness, view minus none, per round):")
        for view, rs in rows.items():
            if view == "none":
                continue
            d = [x["p99_lateness_ms"] - b for x, b in zip(rs, base, strict=True)]
            p_worse = wilcoxon(d, alternative="greater").pvalue
            print(f"  {view:<8} median {statistics.median(d):+7.3f} ms, worse in "
                  f"{sum(x > 0 for x in d)} of {len(d)} rounds, one-sided p = {p_worse:.3f}: "
                  f"{'no worse' if p_worse >= 0.05 else 'WORSE'}")
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
