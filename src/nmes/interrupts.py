"""SIGINT and SIGTERM as exceptions raised once, for commands whose cleanup must run."""

from __future__ import annotations

import _thread
import signal
import sys
import threading
from collections.abc import Callable

# Python functions that C code calls back (llvmlite's object cache, while numba compiles).
# An exception raised in one is swallowed by ctypes ("Exception ignored on calling ctypes
# callback function"), so the stop was lost and the command ran on; and one raised
# half-way through the buffer hook leaves LLVM a pointer without its length (a crash).
_C_CALLBACKS = {("llvmlite", "_raw_object_cache_notify"),
                ("llvmlite", "_raw_object_cache_getbuffer")}
RETRY_S = 0.01  # s, until a stop that could not be raised is delivered again


def _in_c_callback(frame) -> bool:
    while frame is not None:
        code = frame.f_code
        if any(name == code.co_name and part in code.co_filename
               for part, name in _C_CALLBACKS):
            return True
        frame = frame.f_back
    return False


class OnceSignals:
    """Inside the block, the first SIGINT or SIGTERM raises ``make(signum)`` in the main
    thread, so every ``finally`` runs (pools shut down, temporary output removed, the
    stimulator stopped). Later signals are ignored: a second Ctrl-C while stopping must
    not cut that cleanup short. ``fired`` is the first signal's number (None before).
    Outside the main thread, where Python cannot set handlers, nothing is installed.

    A stop that lands in a Python function called back from C is not raised there but
    delivered again a moment later (see ``_C_CALLBACKS``); one that C code swallowed
    anyway (another callback, reported through ``sys.unraisablehook``) is delivered again
    too, and not printed."""

    def __init__(self, make: Callable[[int], BaseException]):
        self._make = make
        self._old: dict[int, object] = {}
        self._old_hook = None
        self._raised: BaseException | None = None
        self._again = False
        self.fired: int | None = None

    def _deliver_again(self) -> None:
        self._again = True
        timer = threading.Timer(RETRY_S, _thread.interrupt_main, args=(self.fired,))
        timer.daemon = True
        timer.start()

    def _handler(self, signum, frame):
        if self.fired is not None and not self._again:
            return
        if self.fired is None:
            self.fired = signum
        if _in_c_callback(frame):
            self._deliver_again()
            return
        self._again = False
        self._raised = self._make(self.fired)
        raise self._raised

    def _unraisable(self, unraisable):
        if self._raised is not None and unraisable.exc_value is self._raised:
            self._raised = None
            self._deliver_again()
            return
        self._old_hook(unraisable)

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handler)
            self._old_hook = sys.unraisablehook
            sys.unraisablehook = self._unraisable
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()
        if self._old_hook is not None:
            sys.unraisablehook = self._old_hook
            self._old_hook = None
