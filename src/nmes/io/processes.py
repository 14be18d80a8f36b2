"""Child processes of a command (reproduce's pool, a Dask LocalCluster): started so that
a stop stays quiet, stopped fast."""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.context
import os
import signal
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


def ignore_sigint() -> None:
    """A pool worker's initializer: Ctrl-C reaches the whole process group, and the main
    process stops the workers, so they must not each print a KeyboardInterrupt
    traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class _SpawnProcess(multiprocessing.context.SpawnProcess):
    """A spawned worker that starts with SIGINT blocked (a child inherits the signal
    mask): a Ctrl-C to the process group while it was still starting, before its
    initializer (:func:`ignore_sigint`) ran, printed its KeyboardInterrupt traceback."""

    def start(self):
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            super().start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


class _SpawnContext(multiprocessing.context.SpawnContext):
    Process = _SpawnProcess


def stop_pool(ex) -> None:
    """Kill a ProcessPoolExecutor's workers now (a graceful shutdown waits for the tasks
    they are running)."""
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.kill()
    for p in procs:
        p.join(timeout=1)


@contextlib.contextmanager
def spawn_pool(workers: int):
    """A ProcessPoolExecutor of ``workers`` fresh interpreters (nothing inherited by
    accident), quiet on a stop: on any exception in the block (Ctrl-C, SIGTERM, a failed
    task) its workers are killed at once, otherwise it shuts down normally."""
    from concurrent.futures import ProcessPoolExecutor

    quiet_resource_tracker()
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=_SpawnContext(),
                             initializer=ignore_sigint)
    try:
        yield ex
    except BaseException:
        stop_pool(ex)
        raise
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


def kill_children() -> None:
    """Kill this process's multiprocessing children (pool or cluster workers)."""
    procs = multiprocessing.active_children()
    for p in procs:
        p.kill()
    for p in procs:
        p.join(timeout=1)


def exit_now(code: int) -> None:
    """Leave the process at once with ``code``: children killed, stdout/stderr flushed,
    the interpreter's teardown skipped.

    Only for when everything is already written and closed (every cleanup ran in
    ``finally`` blocks). The teardown is not bounded work: its module-finalising garbage
    collections walk numba's and scipy's object graphs, 0.7-0.9 s on this machine after
    a hardware trial (measured with gdb in ``finalize_modules``), and dask's exit
    handlers took several seconds; a stop promises an exit within 1-2 s."""
    kill_children()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)
