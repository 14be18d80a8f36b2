"""Virtual legs for the studies.

Uses :mod:`nmes.population` (the shared virtual-subject generator, its distributions in
docs/population.md) and its trial-to-trial variation; the stand-in below is used only if
that package is absent.
Either way a cohort is ``n_subjects`` subjects with a left and a right leg, one
``SeedSequence`` child per subject (a subject replays alone), and the result is a dict
of ``(B,)`` arrays accepted by :func:`nmes.experiments.components.knee_from_config`.

Stand-in distributions (documented in docs/experiments.md; all [guess] unless noted):
a subject draws shank+foot mass m ~ N(4.3, 0.45) kg [code mean], COM distance
l ~ N(0.28, 0.015) m, I_com = 0.05 (m / 4.3) kg m^2, elastic gain k1 and viscous B3 with
a 20 % log-normal spread, muscle strength F_max with 20 %, recruitment threshold
V_min ~ U(10, 20) V [seed range], calcium rate w ~ N(25, 2.5) rad/s and fatigue constants
T_f, T_r with 15 % spreads. Each leg then varies around its subject by 5 % (strength,
threshold, passive moments).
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
    population: object = None  # the nmes.population Cohort when it is used

    @property
    def size(self) -> int:
        return len(self.labels)


_SUBJECT_NAMES = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"


def _stand_in_subject(rng: np.random.Generator) -> dict:
    m = float(np.clip(rng.normal(4.3, 0.45), 3.2, 5.6))
    return {
        "m": m,
        "l": float(np.clip(rng.normal(0.28, 0.015), 0.24, 0.32)),
        "I_com": 0.05 * m / 4.3,
        "k1": 1.7 * float(rng.lognormal(0.0, 0.2)),
        "B3": 0.4 * float(rng.lognormal(0.0, 0.2)),
        "F_max": 5200.0 * float(rng.lognormal(0.0, 0.2)),
        "V_min": float(rng.uniform(10.0, 20.0)),
        "w": float(np.clip(rng.normal(25.0, 2.5), 15.0, 35.0)),
        "T_f": 30.0 * float(rng.lognormal(0.0, 0.15)),
        "T_r": 50.0 * float(rng.lognormal(0.0, 0.15)),
    }


_LEG_VARIED = ("F_max", "V_min", "k1", "B3")


def _stand_in_legs(n_subjects: int, seed: int) -> tuple[list[str], list[dict]]:
    labels, legs = [], []
    for i, ss in enumerate(np.random.SeedSequence(seed).spawn(n_subjects)):
        rng = np.random.default_rng(ss)
        subj = _stand_in_subject(rng)
        for side in ("left", "right"):
            leg = dict(subj)
            for k in _LEG_VARIED:
                leg[k] = subj[k] * float(rng.lognormal(0.0, 0.05))
            legs.append(leg)
            labels.append(f"{_SUBJECT_NAMES[i % 26]}{'' if i < 26 else i // 26} {side}")
    return labels, legs


def _population_legs(n_subjects: int, seed: int):
    """Legs from :mod:`nmes.population` (labels, per-leg rows, its Cohort); else None."""
    try:
        import nmes.population as pop
    except ImportError:
        return None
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
    got = _population_legs(n_subjects, seed)
    if got is None:
        labels, rows = _stand_in_legs(n_subjects, seed)
        population = None
    else:
        labels, rows, population = got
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
    :func:`nmes.population.trial_variation`), or None with the stand-in generator.

    ``rms_nm`` is the scenario's level: each leg keeps its level relative to the
    population median (SPASTICITY_MEDIAN_NM), so the median leg gets ``rms_nm``.
    None keeps the population's own levels."""
    if c.population is None:
        return None
    from nmes.population import SPASTICITY_MEDIAN_NM, trial_variation
    from nmes.signals.disturbances import SumOfSinesDisturbance

    d = trial_variation(c.population, trial=trial).disturbance
    idx = list(c.rows)
    scale = 1.0 if rms_nm is None else float(rms_nm) / SPASTICITY_MEDIAN_NM
    return SumOfSinesDisturbance(amplitudes=d.amplitudes[idx] * scale, omegas=d.omegas[idx],
                                 phases=d.phases[idx])
