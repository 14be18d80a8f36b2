"""Run studies: collect their trials (each distinct trial once), run them (in parallel
processes with ``jobs > 1``; results are identical because every trial is a pure
function of its arguments), then analyse each study and write its folder. Every study's
claims pass :func:`~nmes.experiments.studies.base.require_completed`: none holds
through a trial that did not complete."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from nmes.experiments.studies import all_studies, get_study
from nmes.experiments.studies.base import Study, StudyOutput, Trial, require_completed


def resolve(names: list[str]) -> list[Study]:
    """Studies by name; "all" (or no name) is every study. Unknown names are refused."""
    if not names or names == ["all"]:
        return all_studies()
    out, seen = [], set()
    for n in names:
        if n == "all":
            for s in all_studies():
                if s.name not in seen:
                    out.append(s)
                    seen.add(s.name)
            continue
        s = get_study(n)
        if s.name not in seen:
            out.append(s)
            seen.add(s.name)
    return out


def collect_trials(studies: list[Study]) -> dict[str, Trial]:
    trials: dict[str, Trial] = {}
    for s in studies:
        for t in s.trials():
            old = trials.get(t.key)
            if old is not None and (old.fn, old.kwargs) != (t.fn, t.kwargs):
                raise ValueError(f"trial key {t.key!r} is used for two different trials")
            trials[t.key] = t
    return trials


# Trial arguments that are seeds (``cohort`` is a dict whose "seed" draws the subjects).
SEED_KEYS = ("seed", "cohort_seed")


def _mix(base: int, seed: int) -> int:
    return int(np.random.SeedSequence([base, int(seed)]).generate_state(1)[0])


def reseed(trial: Trial, base: int) -> Trial:
    """The trial with every seed it takes mixed with ``base`` (``nmes reproduce --seed``).

    ``base`` 0 leaves the studies' own seeds (the published reproduction); another base
    draws other subjects and other noise for every trial, the same way in every process.
    Trials without a seed argument are deterministic and are returned unchanged."""
    if base == 0:
        return trial
    kw = dict(trial.kwargs)
    for k in SEED_KEYS:
        if k in kw:
            kw[k] = _mix(base, kw[k])
    if isinstance(kw.get("cohort"), dict) and "seed" in kw["cohort"]:
        kw["cohort"] = {**kw["cohort"], "seed": _mix(base, kw["cohort"]["seed"])}
    return replace(trial, kwargs=kw)


def trial_seeds(trials: dict[str, Trial]) -> dict[str, dict]:
    """The seeds each trial ran with, by trial key (for the provenance record)."""
    out = {}
    for key, t in sorted(trials.items()):
        seeds = {k: t.kwargs[k] for k in SEED_KEYS if k in t.kwargs}
        if isinstance(t.kwargs.get("cohort"), dict) and "seed" in t.kwargs["cohort"]:
            seeds["cohort.seed"] = t.kwargs["cohort"]["seed"]
        if seeds:
            out[key] = seeds
    return out


def _run_one(trial: Trial) -> tuple[str, dict, float]:
    t0 = time.perf_counter()
    res = trial.run()
    return trial.key, res, time.perf_counter() - t0


# Rough relative cost of a trial by its function (for heaviest-first scheduling only).
_COST = {"ch5_robot:robot_family": 60.0, "ch6:dcal_trial": 8.0, "trials:knee_trial": 1.0}


def _cost(t: Trial) -> float:
    c = _COST.get(t.fn.rsplit(".", 1)[-1], 1.0)
    if t.fn.endswith("knee_trial") and "nn_backstepping" in str(t.kwargs) or \
            "nn-backstepping" in str(t.kwargs):
        c = 8.0
    return c


def run_trials(trials: dict[str, Trial], *, jobs: int = 1, progress: bool = True,
               timings: dict | None = None) -> dict:
    """Results by trial key. The heaviest trials start first so that parallel workers
    finish together; the order is irrelevant to the numbers. ``timings``, when given,
    receives each trial's wall time (s) by key."""
    from tqdm import tqdm

    todo = sorted(trials.values(), key=lambda t: (-_cost(t), t.key))
    out: dict[str, dict] = {}
    bar = tqdm(total=len(todo), desc="trials", unit="trial", disable=not progress or None,
               leave=False)
    if jobs <= 1:
        for t in todo:
            key, res, sec = _run_one(t)
            out[key] = res
            if timings is not None:
                timings[key] = sec
            bar.update(1)
    else:
        from nmes.io.processes import spawn_pool

        # Ctrl-C, SIGTERM or a failed trial: the pool's workers are killed at once
        with spawn_pool(jobs) as ex:
            for key, res, sec in ex.map(_run_one, todo, chunksize=1):
                out[key] = res
                if timings is not None:
                    timings[key] = sec
                bar.update(1)
    bar.close()
    return out


def analyze(studies: list[Study], results: dict, *, progress: bool = True) -> dict[str,
                                                                                   StudyOutput]:
    from tqdm import tqdm

    outs = {}
    for s in tqdm(studies, desc="studies", unit="study", disable=not progress or None,
                  leave=False):
        mine = {t.key: results[t.key] for t in s.trials()}
        outs[s.name] = require_completed(s.analyze(mine), mine)
    return outs


def reproduce(names: list[str], out, *, jobs: int = 1, progress: bool = True,
              seed: int = 0) -> dict:
    """Run, analyse and write the report; returns the reproduction.json content.

    ``seed`` is mixed into every trial's seeds (:func:`reseed`; 0: the studies' own).
    ``out`` (a Path, or an :class:`~nmes.io.outputs.OutputClaim` claimed by the caller)
    is claimed before any trial runs and appears, complete, only at the end."""
    from nmes.io.outputs import OutputClaim
    from nmes.report.reproduction import write_all

    studies = resolve(names)
    claim = out if isinstance(out, OutputClaim) else OutputClaim(Path(out))
    with claim:
        t0 = time.perf_counter()
        timings: dict[str, float] = {}
        trials = {k: reseed(t, seed) for k, t in collect_trials(studies).items()}
        results = run_trials(trials, jobs=jobs, progress=progress, timings=timings)
        outputs = analyze(studies, results, progress=progress)
        wall = time.perf_counter() - t0
        doc = write_all(claim.tmp, studies, outputs, wall_s=wall, jobs=jobs, timings=timings,
                        seeds={"seed": seed, "trials": trial_seeds(trials)})
    return doc
