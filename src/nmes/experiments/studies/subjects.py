"""Virtual legs for the studies.

Uses :mod:`nmes.population` (the shared virtual-subject generator, its distributions in
docs/population.md) and its trial-to-trial variation: a cohort is ``n_subjects``
subjects with a left and a right leg, one ``SeedSequence`` child per subject (a subject
replays alone), and the result is a dict of ``(B,)`` arrays accepted by
:func:`nmes.experiments.components.knee_from_config`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class Cohort:
    labels: tuple[str, ...]  # "A left", "A right", ...
    overrides: dict  # parameter name -> (B,) array
    seed: int
    rows: tuple[int, ...] = ()  # rows of the full (2n,) cohort that were picked
    population: object = None  # the nmes.population Cohort

    @property
    def size(self) -> int:
        return len(self.labels)


_SUBJECT_NAMES = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"


def _population_legs(n_subjects: int, seed: int):
    """Legs from :mod:`nmes.population` (labels, per-leg rows, its Cohort)."""
    import nmes.population as pop

    c = pop.generate(n_subjects, seed=seed)
    over = c.overrides()
    labels = [f"{_SUBJECT_NAMES[int(i) % 26]}{'' if i < 26 else int(i) // 26} "
              f"{('left', 'right')[int(leg)]}" for i, leg in zip(c.subject, c.leg, strict=True)]
    rows = [{k: float(v[j]) for k, v in over.items()} for j in range(c.size)]
    return labels, rows, c


def cohort(n_subjects: int, seed: int, *, legs: str | list[tuple[int, str]] = "both") -> Cohort:
    """``n_subjects`` virtual subjects; ``legs`` = "both", "left", or explicit
    (subject index, "left" | "right") pairs (e.g. Table 3-4's four subjects with both
    legs and three with one)."""
    labels, rows, population = _population_legs(n_subjects, seed)
    if legs == "both":
        pick = list(range(len(rows)))
    elif legs in ("left", "right"):
        pick = [i for i, lab in enumerate(labels) if lab.endswith(legs)]
    else:
        pick = [2 * s + (0 if side == "left" else 1) for s, side in legs]
    keys = sorted(rows[0])
    over = {k: np.array([rows[i][k] for i in pick], dtype=float) for k in keys}
    return Cohort(labels=tuple(labels[i] for i in pick), overrides=over, seed=seed,
                  rows=tuple(pick), population=population)


def trial_disturbance(c: Cohort, trial: int, *, rms_nm: float | None = None):
    """The spasticity-like torque of trial ``trial`` of each picked leg (from
    :func:`nmes.population.trial_variation`).

    ``rms_nm`` is the scenario's level: each leg keeps its level relative to the
    population median (SPASTICITY_MEDIAN_NM), so the median leg gets ``rms_nm``.
    None keeps the population's own levels."""
    from nmes.population import SPASTICITY_MEDIAN_NM, trial_variation
    from nmes.signals.disturbances import SumOfSinesDisturbance

    d = trial_variation(c.population, trial=trial).disturbance
    idx = list(c.rows)
    scale = 1.0 if rms_nm is None else float(rms_nm) / SPASTICITY_MEDIAN_NM
    return SumOfSinesDisturbance(amplitudes=d.amplitudes[idx] * scale, omegas=d.omegas[idx],
                                 phases=d.phases[idx])
