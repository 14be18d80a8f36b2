"""Batch simulation of virtual cohorts on the one engine (:mod:`nmes.engine`).

    trial = nmes.batch.from_built(build(get_scenario("rise-dual-period"), batch=B))
    result = nmes.batch.run(trial)          # metrics (B,), status, final states

A cohort chunk is a :class:`~nmes.engine.build.Trial` with per-subject parameters,
delays and noise streams; it runs the same compiled tick as :func:`nmes.sim.loop.simulate`.
"""

from __future__ import annotations

import numpy as np

from nmes.engine.build import METRIC_NAMES, Trial, TrialResult
from nmes.engine.build import run as _run
from nmes.errors import ConfigError

TRACE_NAMES = ("q_rad", "dq_rad_s", "q_meas_rad", "u_cmd", "u_applied")
TR_Q, TR_DQ, TR_QM, TR_UCMD, TR_UA = range(5)
BACKENDS = ("auto", "numba")

__all__ = ["METRIC_NAMES", "TRACE_NAMES", "Trial", "TrialResult", "from_built", "run"]


def from_built(built, *, input_delay_s=None, noise_seeds="scenario") -> Trial:
    """The engine trial of a built scenario (``nmes.experiments.registry.build``).

    ``input_delay_s``: None (the scenario's), a float, or one delay per subject (s).
    ``noise_seeds``: "scenario" uses the per-subject streams of
    :func:`nmes.sim.loop.simulate` (``SeedSequence(seed).spawn(B)``), so the batch run
    equals ``built.simulate()``; or a sequence of one SeedSequence per subject.
    """
    from nmes.sim.loop import make_trial

    d = built.input_delay_s if input_delay_s is None else input_delay_s
    seeds = None if isinstance(noise_seeds, str) else tuple(noise_seeds)
    return make_trial(built.plant, built.controller, built.reference, dt=built.dt,
                      duration_s=built.duration_s,
                      integration_step_s=built.integration_step_s, input_delay_s=d,
                      stimulation=built.stimulation, sensor=built.sensor,
                      disturbance=built.disturbance, x0=built.x0, batch=built.batch,
                      seed=built.seed, noise_seeds=seeds, input_limit=built.input_limit,
                      limit_policy=built.limit_policy, settle_s=built.settle_s,
                      meta={"scenario": built.scenario.name, "seed": built.seed})


def run(trial: Trial, *, backend: str = "auto", trace_every: int = 0, trace_sink=None,
        threads: bool = True, time_block: int | None = None) -> TrialResult:
    """Run ``trial``; ``trace_sink(k, t, q_des, traces)`` gets, per time block, the traced
    ticks, their times (s), the reference angle (rad) and ``traces`` ``(5, n, B)`` in the
    order of :data:`TRACE_NAMES` (joint 0, input 0)."""
    if backend not in BACKENDS:
        raise ConfigError("--engine", f"must be one of {', '.join(BACKENDS)} (got {backend!r})")
    nx = len(trial.plant.state_names)
    nq, m = trial.plant.n_q, trial.plant.n_u
    sink = None
    if trace_sink is not None:
        def sink(k, t, refs, tr):
            rows = (0, nq, nx, nx + nq, nx + nq + m)
            trace_sink(k, t, refs[:, 0, 0], np.ascontiguousarray(
                np.stack([tr[:, r, :] for r in rows])))
    return _run(trial, trace_every=trace_every, trace_sink=sink, threads=threads,
                time_block=time_block)
