"""Batch simulation of virtual cohorts: compiled kernels and a numpy fallback.

    spec = nmes.batch.from_built(build(get_scenario("rise-dual-period"), batch=B))
    result = nmes.batch.run(spec)          # numba when installed, else numpy
"""

from nmes.batch.engine import METRIC_NAMES, TRACE_NAMES, BatchResult, run
from nmes.batch.spec import BatchSpec, from_built

__all__ = ["BatchResult", "BatchSpec", "METRIC_NAMES", "TRACE_NAMES", "from_built", "run"]
