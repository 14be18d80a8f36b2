"""Start the view server for a trial in progress and pass its Stop requests on.

The server runs in a child process (server.py), never in the trial's process: a thread
serving pages there would compete with the control loop for the interpreter lock (it
is handed over every 5 ms), so a busy or slow browser could delay a tick. What stays
in the trial's process is one daemon thread blocked in a read of the child's stdout: it
wakes only when the child writes a line, and for ``stop`` it calls the supervisor's
``request_operator_stop``, which only sets a flag (supervisor.py). That thread runs at
the loop's real-time priority (where permitted): at normal priority the system could
preempt it while it holds the interpreter lock, and the loop would wait for the lock
(measured: a 17 ms gap between the Stop's arrival and the next tick on a loaded
machine). The child's stderr goes to a file (``view.log`` in the trial's folder), so
no thread here has to drain it.
"""

from __future__ import annotations

import os
import signal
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

    ``on_stop(t, t_server)`` is called (from the reader thread) with the monotonic
    times each ``stop`` line arrived here and the request reached the server; it is set
    after the start, once the supervisor exists.
    """

    def __init__(self, log_path: str | Path, port: int, *, realtime_priority: int = 0,
                 stderr_path: str | Path | None = None) -> None:
        hint = view_available()
        if hint:
            raise ConfigError("--view", hint)
        self._priority = realtime_priority
        err_path = Path(stderr_path) if stderr_path else Path(log_path).with_name("view.log")
        self._err_path = err_path
        self.on_stop: Callable[[float, float | None], None] | None = None
        self.stop_requests: list[tuple[float, float | None]] = []  # (here, at the server)
        self.interrupted = False  # set by the CLI after SIGINT/SIGTERM: close in a hurry
        cmd = [sys.executable, "-m", "nmes.hardware.view.server", "--log", str(log_path),
               "--port", str(port), "--live"]
        # A session of its own: the terminal's Ctrl-C goes to the trial, which ends the
        # view itself; if the trial's process dies, the child sees its stdin close.
        with open(err_path, "wb") as err:
            self._p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                       stderr=err, start_new_session=True)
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
            self.close()
            try:
                err = self._err_path.read_text(errors="replace")
                self._err_path.unlink()
            except OSError:
                err = ""
            why = " ".join(err.split())[-300:] or "did not start"
            why = why.removeprefix("nmes: error: --view: ")
            raise ConfigError("--view", f"the view server on port {port}: {why}")
        return text.removeprefix("view: ")

    def _read_stops(self) -> None:
        from nmes.hardware.rtloop import set_realtime_priority

        set_realtime_priority(self._priority)  # this thread only (see the module doc)
        try:
            for raw in self._p.stdout:
                word, _, rest = raw.strip().partition(b" ")
                if word == b"stop":
                    t = time.monotonic()
                    try:
                        t_server = float(rest) if rest else None
                    except ValueError:
                        t_server = None
                    self.stop_requests.append((t, t_server))
                    if self.on_stop is not None:
                        self.on_stop(t, t_server)
        except (OSError, ValueError):
            pass

    def close(self, linger_s: float = 0.0, *, hurry: bool = False) -> None:
        """End the server (after ``linger_s``, so pages can read the last batch).

        ``hurry`` (after SIGINT/SIGTERM: the process must be gone within 1 s, R11) ends
        it with SIGTERM at once instead of letting it close its streams.
        """
        if self._p.poll() is None and linger_s > 0 and not hurry:
            time.sleep(linger_s)
        try:
            self._p.stdin.close()  # the child exits when its stdin closes
        except OSError:
            pass
        if hurry and self._p.poll() is None:
            try:
                os.killpg(self._p.pid, signal.SIGTERM)
            except (ProcessLookupError, PermissionError):
                pass
        try:
            self._p.wait(timeout=0.2 if hurry else 1.0)
            return
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(self._p.pid, signal.SIGTERM if not hurry else signal.SIGKILL)
            self._p.wait(timeout=1.0)
        except (ProcessLookupError, subprocess.TimeoutExpired, PermissionError):
            self._p.kill()
            self._p.wait()
