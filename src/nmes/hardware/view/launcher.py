"""Start the view server for a trial in progress and pass its Stop requests on.

The server runs in a child process (server.py), never in the trial's process: a thread
serving pages there would compete with the control loop for the interpreter lock (it
is handed over every 5 ms), so a busy or slow browser could delay a tick. What stays
in the trial's process is one daemon thread blocked in a read of the child's stdout: it
wakes only when the child writes a line, and for ``stop`` it calls the supervisor's
``request_operator_stop``, which only sets a flag (supervisor.py).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from nmes.errors import ConfigError

START_TIMEOUT_S = 30.0  # importing starlette and uvicorn on a loaded 2-core machine


def view_available() -> str:
    """"" when the ``view`` extra is installed, else the install hint."""
    import importlib.util

    missing = [m for m in ("starlette", "uvicorn") if importlib.util.find_spec(m) is None]
    return f"needs {', '.join(missing)}: pip install 'nmes[view]'" if missing else ""


class ViewProcess:
    """The live view of one trial: ``url`` once started; ``close()`` ends it.

    ``on_stop(t)`` is called (from the reader thread) with the monotonic time each
    ``stop`` line arrived; it is set after the start, once the supervisor exists.
    """

    def __init__(self, log_path: str | Path, port: int) -> None:
        hint = view_available()
        if hint:
            raise ConfigError("--view", hint)
        self.on_stop: Callable[[float], None] | None = None
        self.stop_requests: list[float] = []  # monotonic times, as received here
        cmd = [sys.executable, "-m", "nmes.hardware.view.server", "--log", str(log_path),
               "--port", str(port), "--live"]
        # A session of its own: the terminal's Ctrl-C goes to the trial, which ends the
        # view itself; if the trial's process dies, the child sees its stdin close.
        self._p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, start_new_session=True)
        self.url = self._read_url(port)
        self._reader = threading.Thread(target=self._read_stops, name="nmes-view-stop",
                                        daemon=True)
        self._reader.start()

    def _read_url(self, port: int) -> str:
        t_end = time.monotonic() + START_TIMEOUT_S
        line = b""
        import selectors

        sel = selectors.DefaultSelector()
        sel.register(self._p.stdout, selectors.EVENT_READ)
        try:
            while time.monotonic() < t_end and self._p.poll() is None:
                if sel.select(timeout=0.1):
                    line = self._p.stdout.readline()
                    break
        finally:
            sel.close()
        text = line.decode(errors="replace").strip()
        if not text.startswith("view: "):
            err = b""
            if self._p.poll() is not None:
                err = self._p.stderr.read()
            self.close()
            why = " ".join(err.decode(errors="replace").split())[-300:] or "did not start"
            why = why.removeprefix("nmes: error: --view: ")
            raise ConfigError("--view", f"the view server on port {port}: {why}")
        # stderr is drained from now on, so a chatty child can never block on it
        threading.Thread(target=self._drain, args=(self._p.stderr,), daemon=True).start()
        return text.removeprefix("view: ")

    @staticmethod
    def _drain(stream) -> None:
        try:
            for raw in stream:
                sys.stderr.write(raw.decode(errors="replace"))
        except (OSError, ValueError):
            pass

    def _read_stops(self) -> None:
        try:
            for raw in self._p.stdout:
                if raw.strip() == b"stop":
                    t = time.monotonic()
                    self.stop_requests.append(t)
                    if self.on_stop is not None:
                        self.on_stop(t)
        except (OSError, ValueError):
            pass

    def close(self, linger_s: float = 0.0) -> None:
        """End the server (after ``linger_s``, so pages can read the last batch)."""
        if self._p.poll() is None and linger_s > 0:
            time.sleep(linger_s)
        for stream in (self._p.stdin,):
            try:
                stream.close()  # the child exits when its stdin closes
            except OSError:
                pass
        try:
            self._p.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(self._p.pid, 15)
                self._p.wait(timeout=1.0)
            except (ProcessLookupError, subprocess.TimeoutExpired, PermissionError):
                self._p.kill()
                self._p.wait()
