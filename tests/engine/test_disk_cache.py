"""numba's disk cache never fails a trial: a build it cannot save is used in the process
that compiled it, with one warning."""

from __future__ import annotations

import errno
import os

from numba.core.caching import FunctionCache

from nmes.engine import jit


def test_a_cache_that_cannot_be_written_warns_once_and_the_code_runs(monkeypatch, capsys):
    def full(self, sig, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(FunctionCache, "save_overload", full)
    monkeypatch.setattr(jit, "_CACHE_WARNED", [])

    def twice(x):
        return 2.0 * x

    def thrice(x):
        return 3.0 * x

    a = jit.cached()(twice)
    b = jit.cached()(thrice)
    assert a(1.5) == 3.0 and b(1.5) == 4.5  # (numba raised the OSError from the compile)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("nmes: warning: numba's cache in "), err
    assert f"({os.strerror(errno.ENOSPC)}): compiled code is used by this process only" in err[0]
