"""SIGINT and SIGTERM as exceptions raised once, for commands whose cleanup must run."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable


class OnceSignals:
    """Inside the block, the first SIGINT or SIGTERM raises ``make(signum)`` in the main
    thread, so every ``finally`` runs (pools shut down, temporary output removed, the
    stimulator stopped). Later signals are ignored: a second Ctrl-C while stopping must
    not cut that cleanup short. ``fired`` is the first signal's number (None before).
    Outside the main thread, where Python cannot set handlers, nothing is installed."""

    def __init__(self, make: Callable[[int], BaseException]):
        self._make = make
        self._old: dict[int, object] = {}
        self.fired: int | None = None

    def _handler(self, signum, frame):
        if self.fired is not None:
            return
        self.fired = signum
        raise self._make(signum)

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()
