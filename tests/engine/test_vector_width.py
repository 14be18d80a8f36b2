"""The 512-bit vector preference (nmes.engine.jit) is opt-out and changes no number."""

import os
import subprocess
import sys

import pytest

PROBE = """
import hashlib
import numpy as np
from nmes.engine import jit
from nmes.experiments.registry import build, get_scenario
r = build(get_scenario("rise-dual-period", ["sim.duration_s=0.5"]), batch=70).simulate()
h = hashlib.sha1(np.ascontiguousarray(r.x).tobytes() + np.ascontiguousarray(r.u_cmd).tobytes())
print(jit.VECTOR_FEATURES is not None, h.hexdigest())
"""


def _probe(**env):
    e = {k: v for k, v in os.environ.items() if k not in (
        "NMES_VECTOR_BITS", "NUMBA_CPU_FEATURES", "NUMBA_CPU_NAME", "NUMBA_ENABLE_AVX")}
    e.update(env)
    out = subprocess.run([sys.executable, "-c", PROBE], env=e, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    wide, digest = out.stdout.split()
    return wide == "True", digest


def _host_has_avx512() -> bool:
    """The host as the engine reads it (numba's helpers)."""
    from numba.core import codegen

    codegen.initialize_llvm()
    return "+avx512f" in codegen.get_host_cpu_features().split(",")


@pytest.mark.skipif(not _host_has_avx512(), reason="no AVX-512: both widths are the same "
                    "build, so there is nothing to compare")
def test_batch_numbers_do_not_depend_on_the_vector_width():
    wide, digest = _probe()
    assert wide
    narrow, digest_256 = _probe(NMES_VECTOR_BITS="256")
    assert not narrow
    # 70 legs: one full block of 64 (vector body) and one of 6 (remainder loop)
    assert digest == digest_256


def test_opt_outs_leave_numba_alone():
    code = "from nmes.engine import jit; print(jit.VECTOR_FEATURES)"
    for env in ({"NMES_VECTOR_BITS": "256"}, {"NUMBA_CPU_FEATURES": ""}):
        e = dict(os.environ, **env)
        out = subprocess.run([sys.executable, "-c", code], env=e, capture_output=True,
                             text=True, timeout=120)
        assert out.returncode == 0, out.stderr[-2000:]
        assert out.stdout.strip() == "None", env
