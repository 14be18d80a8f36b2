"""Preloaded into each Dask worker of the LocalCluster ``nmes cohort --backend dask``
starts: Ctrl-C reaches the whole process group, and the command stops its workers
itself, so a worker must not print a KeyboardInterrupt traceback of its own."""

from __future__ import annotations

import signal
import threading


def dask_setup(worker) -> None:  # the name dask's preload mechanism calls
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
