"""Child processes of a command (reproduce's pool, a Dask LocalCluster): started so that
a stop stays quiet, stopped fast."""

from __future__ import annotations

import multiprocessing
import sys


def quiet_resource_tracker() -> None:
    """Start multiprocessing's resource tracker with its UserWarnings ignored.

    After SIGTERM or Ctrl-C the workers are killed and the command leaves at once; the
    tracker then removes the semaphores they held (as it should) but also prints a
    three-line "leaked semaphore objects" warning, where a stop promises one line. The
    tracker takes its warning options from this interpreter when it starts."""
    from multiprocessing import resource_tracker

    opt = "ignore::UserWarning"
    sys.warnoptions.append(opt)
    try:
        resource_tracker.ensure_running()
    finally:
        sys.warnoptions.remove(opt)


def kill_children() -> None:
    """Kill this process's multiprocessing children (pool or cluster workers)."""
    procs = multiprocessing.active_children()
    for p in procs:
        p.kill()
    for p in procs:
        p.join(timeout=1)
