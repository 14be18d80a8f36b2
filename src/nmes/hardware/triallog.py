"""Incremental trial log (R12): every sample, command, state change and fault.

One JSON object per line, each with the monotonic time ``t`` (s) and a kind ``k``:

- ``{"k":"sample","t":..,"ts":..,"q":..,"dq":..,"ok":1}``: sensor sample (rad, rad/s),
  ``ts`` the sample's own timestamp, ``ok`` 0 when the supervisor rejected it;
- ``{"k":"cmd","t":..,"v":..,"ma":..,"qd":..}``: controller volts, mA sent, q_d (rad);
- ``{"k":"state",...}``, ``{"k":"fault",...}``, ``{"k":"reject",...}``, ``{"k":"meta",...}``.

Lines are buffered in memory and written with ``os.write`` (no Python file buffer)
whenever 50 ms have passed since the last write, and at once for state changes and
faults. The operating system keeps what was written when the process is killed
(SIGKILL included), so the file is readable up to its last flush; at most the last line
can be cut short, and ``read_log`` skips such a line. Non-finite numbers are written as
``NaN``/``Infinity`` (accepted by Python's json module), never dropped.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path

FLUSH_EVERY_S = 0.05  # well inside the 100 ms the issue asks for


def _num(x: float) -> str:
    if isinstance(x, int) and not isinstance(x, bool):
        return str(x)
    x = float(x)
    if math.isfinite(x):
        return repr(x)
    return "NaN" if math.isnan(x) else ("Infinity" if x > 0 else "-Infinity")


class TrialLog:
    """Append-only JSON-lines log; thread-safe (the heartbeat watchdog may log a fault)."""

    def __init__(self, path: str | Path, *, clock: Callable[[], float] = time.monotonic):
        self.path = Path(path)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        self._buf: list[str] = []
        self._lock = threading.Lock()
        self._clock = clock
        self._last_flush = clock()
        self.lines = 0

    def _add(self, line: str, urgent: bool = False) -> None:
        with self._lock:
            if self._fd < 0:
                return
            self._buf.append(line)
            self.lines += 1
            if urgent or self._clock() - self._last_flush >= FLUSH_EVERY_S:
                self._flush_locked()

    def sample(self, t: float, ts: float, q: float, dq: float, ok: bool) -> None:
        self._add(
            f'{{"k":"sample","t":{t!r},"ts":{_num(ts)},"q":{_num(q)},"dq":{_num(dq)},'
            f'"ok":{int(ok)}}}\n'
        )

    def command(self, t: float, volts: float, ma: int, q_des: float) -> None:
        self._add(f'{{"k":"cmd","t":{t!r},"v":{_num(volts)},"ma":{int(ma)},"qd":{_num(q_des)}}}\n')

    def event(self, kind: str, t: float, **fields) -> None:
        """State changes, faults, rejects, metadata; written through at once."""
        rec = {"k": kind, "t": t, **fields}
        urgent = kind in ("state", "fault", "meta", "end")
        self._add(json.dumps(rec, default=str) + "\n", urgent=urgent)

    __call__ = event  # so a TrialLog can be handed to the supervisor as its ``log``

    def flush(self) -> None:
        with self._lock:
            self._flush_locked()

    def _flush_locked(self) -> None:
        if self._fd < 0 or not self._buf:
            self._last_flush = self._clock()
            return
        data = "".join(self._buf).encode()
        self._buf.clear()
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._fd, view)
            except OSError as exc:  # a full disk: said with the log's name
                exc.filename = exc.filename or str(self.path)
                raise
            view = view[n:]
        self._last_flush = self._clock()

    def close(self) -> None:
        with self._lock:
            self._flush_locked()
            if self._fd >= 0:
                os.close(self._fd)
                self._fd = -1


# The fields the readers of a log use (nmes export, fit, threshold, the view), by kind:
# each is a JSON number (NaN and Infinity included: a faulty sensor's sample is logged as
# it came). A log damaged or edited by hand is refused naming the line, not read into an
# internal error.
NUMBERS = {"sample": ("t", "q"), "cmd": ("t", "qd", "v", "ma")}


def read_log(path: str | Path) -> list[dict]:
    """All complete records of a log (a last line cut short by a kill is skipped, as is a
    line that is not JSON); a record without a kind and a time, or whose numbers are not
    numbers, is a ConfigError naming its line."""
    from nmes.errors import ConfigError

    out = []
    with open(path, "rb") as f:
        for n, raw in enumerate(f, 1):
            if not raw.endswith(b"\n"):
                break
            try:
                r = json.loads(raw)
            except ValueError:
                continue
            bad = None
            if not isinstance(r, dict) or not isinstance(r.get("k"), str):
                bad = "is not a log record (an object with a kind k)"
            else:
                for key in NUMBERS.get(r["k"], ("t",)):
                    v = r.get(key)
                    if isinstance(v, bool) or not isinstance(v, int | float) or (
                            key == "t" and not math.isfinite(v)):
                        bad = (f"holds a {r['k']} record whose {key} is not a "
                               f"{'finite ' if key == 't' else ''}number ({v!r:.40})")
                        break
            if bad:
                raise ConfigError(str(path), f"line {n} {bad}")
            out.append(r)
    return out
