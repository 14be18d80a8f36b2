"""Read a trial log (triallog.py) as it grows and turn it into batches for the page.

A batch is a dict of plain lists, trial time in s from the start of RUNNING, angles in
degrees (the log holds radians)::

    {"samples": [[t, q_deg], ...],            # measured knee angle, at most 100 Hz
     "cmds": [[t, q_des_deg, volts, mA], ...],  # every stimulation update
     "events": [{"t", "k", ...}, ...],        # state changes, faults, operator stops
     "state": "running", "fault": {...} | None, "clock_s": t, "end": status | None}

Samples before RUNNING (the rest-posture window) are not plotted; their time base is
not the trial's. Only complete lines are read: the writer flushes whole lines, and a
line still being written is read at the next poll.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

RAD_TO_DEG = 180.0 / math.pi  # nmes.units is not imported: this module stands alone
SAMPLE_EVERY_S = 0.01  # the page draws at most 100 samples per second of trial
EVENT_KINDS = ("state", "fault", "operator-stop", "interrupt", "end", "meta")


def _deg(x) -> float | None:
    x = float(x)
    return round(x * RAD_TO_DEG, 4) if math.isfinite(x) else None


class LogTail:
    """Incremental reader of one trial log; ``poll()`` returns the next batch.

    ``source`` is a path or an open file descriptor, read with ``os.pread`` at this
    reader's own offset: several readers may share one descriptor, which keeps reading
    the file after the trial's folder is renamed into place (the CLI does that at the
    end, io.outputs.OutputClaim).
    """

    def __init__(self, source: str | Path | int, *, sample_every_s: float = SAMPLE_EVERY_S):
        self._own = not isinstance(source, int)
        self.path = Path(source) if self._own else None
        self._fd: int | None = None if self._own else source
        self._offset = 0
        self._rest = b""
        self.sample_every_s = sample_every_s
        self.t0: float | None = None  # monotonic time of RUNNING
        self._t_meta: float | None = None
        self._last_sample_t = -math.inf
        self.state = "idle"
        self.fault: dict | None = None
        self.end: str | None = None
        self.clock_s = 0.0
        self.meta: dict = {}

    def _open(self) -> bool:
        if self._fd is None:
            try:
                self._fd = os.open(self.path, os.O_RDONLY)
            except FileNotFoundError:
                return False
        return True

    def close(self) -> None:
        if self._fd is not None and self._own:
            os.close(self._fd)
        self._fd = None

    def read_lines(self, max_bytes: int = 1 << 20) -> list[dict]:
        """The complete records written since the last call (at most ~max_bytes)."""
        if not self._open():
            return []
        data = os.pread(self._fd, max_bytes, self._offset)
        if not data:
            return []
        self._offset += len(data)
        data = self._rest + data
        cut = data.rfind(b"\n") + 1
        self._rest = data[cut:]
        out = []
        for raw in data[:cut].splitlines():
            try:
                out.append(json.loads(raw))
            except ValueError:
                continue  # a line cut short by a kill (triallog.read_log does the same)
        return out

    def poll(self, max_bytes: int = 1 << 20) -> dict:
        return self.batch(self.read_lines(max_bytes))

    def batch(self, records: list[dict]) -> dict:
        samples: list[list] = []
        cmds: list[list] = []
        events: list[dict] = []
        for r in records:
            # a damaged record (not an object, a number that is not one) is left out: the
            # page keeps drawing (the offline readers refuse such a log, triallog.read_log)
            t = r.get("t") if isinstance(r, dict) else None
            if not isinstance(t, int | float) or not math.isfinite(t):
                continue
            k = r.get("k")
            if k == "sample":
                if self.t0 is None:
                    continue
                rel = t - self.t0
                self.clock_s = max(self.clock_s, rel)  # every tick moves the clock
                if r.get("ok", 1) and rel - self._last_sample_t >= self.sample_every_s:
                    q = _deg_or_skip(r.get("q"))
                    if q is not _SKIP:
                        self._last_sample_t = rel
                        samples.append([round(rel, 4), q])
            elif k == "cmd":
                if self.t0 is None:
                    continue
                rel = t - self.t0
                try:
                    row = [round(rel, 4), _deg(r["qd"]), _num(r["v"]), int(r["ma"])]
                except (KeyError, TypeError, ValueError, OverflowError):
                    continue
                cmds.append(row)
                self.clock_s = max(self.clock_s, rel)
            elif k in EVENT_KINDS:
                if k == "meta" and self._t_meta is None:
                    self._t_meta = t
                if k == "meta":
                    self.meta.update({a: b for a, b in r.items() if a not in ("k", "t")})
                if k == "state":
                    self.state = r.get("new", self.state)
                    if self.state == "running" and self.t0 is None:
                        self.t0 = t
                rel = round(t - self.t0, 4) if self.t0 is not None else None
                if k == "fault" and self.fault is None:  # the first fault is the one shown
                    self.fault = {"kind": r.get("fault"), "message": r.get("message", ""),
                                  "t": rel}
                if k == "end":
                    self.end = str(r.get("status", ""))
                ev = {a: b for a, b in r.items() if a != "t"}
                ev["t"] = rel
                events.append(ev)
        return {"samples": samples, "cmds": cmds, "events": events, "state": self.state,
                "fault": self.fault, "clock_s": round(self.clock_s, 3), "end": self.end,
                "meta": self.meta}


_SKIP = object()


def _deg_or_skip(x):
    try:
        return _deg(x)
    except (TypeError, ValueError):
        return _SKIP


def _num(x) -> float | None:
    x = float(x)
    return round(x, 4) if math.isfinite(x) else None
