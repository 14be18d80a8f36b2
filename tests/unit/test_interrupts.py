"""OnceSignals: a stop is raised once, and never lost in a function that C calls back."""

import ctypes
import ctypes.util
import os
import signal
import time
import types

import pytest

from nmes.interrupts import OnceSignals


def _stop_here_then_spin(sig):
    os.kill(os.getpid(), sig)
    for _ in range(200_000):  # the handler runs in here
        pass
    return "finished"


def _spin_until_stopped(seconds=5.0):
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        time.sleep(0.001)
    raise AssertionError("the stop never came")


def test_a_stop_is_raised_once():
    with OnceSignals(lambda s: KeyboardInterrupt()) as stop:
        with pytest.raises(KeyboardInterrupt):
            _stop_here_then_spin(signal.SIGINT)
        _stop_here_then_spin(signal.SIGINT)  # a second one, while stopping: ignored
    assert stop.fired == signal.SIGINT


def test_a_stop_in_llvmlites_object_cache_hook_is_raised_after_it():
    # raised inside, ctypes swallowed it (the command ran on), and half-way through the
    # buffer hook it left LLVM a pointer without its length
    code = _stop_here_then_spin.__code__.replace(
        co_name="_raw_object_cache_getbuffer",
        co_filename="/site-packages/llvmlite/binding/executionengine.py")
    hook = types.FunctionType(code, globals())
    done = []
    with OnceSignals(lambda s: KeyboardInterrupt()) as stop:
        with pytest.raises(KeyboardInterrupt):
            done.append(hook(signal.SIGTERM))
            _spin_until_stopped()
    assert done == ["finished"]  # it ran to its end
    assert stop.fired == signal.SIGTERM


@pytest.mark.skipif(ctypes.util.find_library("c") is None, reason="no C library")
def test_a_stop_that_c_code_swallowed_is_delivered_again_unprinted(capsys):
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    cmp = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_int),
                           ctypes.POINTER(ctypes.c_int))
    calls = []

    def compare(a, b):  # called back by qsort, which knows nothing of Python exceptions
        if not calls:
            calls.append(1)
            _stop_here_then_spin(signal.SIGINT)
        return a[0] - b[0]

    values = (ctypes.c_int * 5)(5, 3, 1, 4, 2)
    with OnceSignals(lambda s: KeyboardInterrupt()):
        with pytest.raises(KeyboardInterrupt):
            libc.qsort(values, 5, ctypes.sizeof(ctypes.c_int), cmp(compare))
            _spin_until_stopped()
    assert "Exception ignored" not in capsys.readouterr().err
