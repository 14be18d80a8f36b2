"""What a study is: trials to run, and an analysis that turns their results into rows,
claims, tables and figures.

A study is scenarios x subjects x controllers. Its trials are plain data
(:class:`Trial`: a key, a module-level function named by ``"module:function"`` and
keyword arguments), so they can run in another process and give bit-identical results
there (``nmes reproduce --jobs N``). A trial's function returns a dict of numbers and
numpy arrays. The analysis gets every trial result by key and returns a
:class:`StudyOutput`.
"""

from __future__ import annotations

import csv
import importlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from nmes.analysis.stats import TestResult


def published(table: str) -> list[dict[str, Any]]:
    """The rows of a published table, ``published/<table>.csv`` (values as printed in
    the dissertation; a column of whole numbers is read as int, any other number as
    float, text as it is)."""
    with open(Path(__file__).with_name("published") / f"{table}.csv", newline="") as f:
        return [{k: _number(v) for k, v in row.items()} for row in csv.DictReader(f)]


def _number(v: str):
    for kind in (int, float):
        try:
            return kind(v)
        except ValueError:
            pass
    return v


@dataclass(frozen=True, slots=True)
class Trial:
    """One unit of simulation work. ``key`` is unique across all studies; two studies
    that need the same simulation give it the same key and it runs once."""

    key: str
    fn: str  # "package.module:function"
    kwargs: dict = field(default_factory=dict)

    def run(self) -> dict:
        mod, name = self.fn.split(":")
        return getattr(importlib.import_module(mod), name)(**self.kwargs)


@dataclass(frozen=True, slots=True)
class Claim:
    """A claim of the dissertation, checked in simulation.

    ``trials`` names the results the claim compares: trial keys, or the keys of the
    records a trial returns (a family trial's ``result_key``); ``None`` means every
    trial of the study. ``aborts_reported`` are those of them whose abort the
    dissertation itself reports; only through these may the claim hold when they abort
    (:func:`require_completed`, applied to every study by the runner).
    """

    text: str
    source: str  # table / figure / section
    holds: bool
    statistic: str  # what was compared, with the simulated numbers
    p_value: float | None = None
    reason: str = ""  # why it does not hold (or a caveat), when known
    trials: tuple[str, ...] | None = None  # the results compared; None = the whole study
    aborts_reported: tuple[str, ...] = ()  # aborts the dissertation reports itself

    def as_dict(self) -> dict:
        d = asdict(self)
        d.pop("trials")
        d.pop("aborts_reported")
        return d


@dataclass(frozen=True, slots=True)
class Row:
    """One published number set beside ours."""

    quantity: str
    unit: str
    dissertation: float | str | None
    simulated: float | str | None

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class StudyOutput:
    rows: list[Row] = field(default_factory=list)
    claims: list[Claim] = field(default_factory=list)
    tables: dict[str, Any] = field(default_factory=dict)  # name -> pandas DataFrame
    figures: dict[str, Callable[[Any], None]] = field(default_factory=dict)  # name -> f(path)
    notes: list[str] = field(default_factory=list)


@dataclass(frozen=True, slots=True)
class Study:
    name: str
    mirrors: str  # e.g. "Table 3-5, Figs. 3-9, 3-10"
    title: str
    trials: Callable[[], list[Trial]]
    analyze: Callable[[dict[str, dict]], StudyOutput]
    chapter: int = 0
    description: str = ""


# ------------------------------------------------------- no claim through an aborted trial


def _statuses(value) -> list[str]:
    st = value.get("status")
    if isinstance(st, str):
        return [st]
    return [str(x) for x in st]


def trial_statuses(results: dict[str, dict]) -> dict[str, list[str]]:
    """Status strings by key: every trial result with a ``status`` ("completed" or why
    it ended early; a list for a batch), and every record inside a result that has one
    (the records of a family trial, by their own keys). A trial's own entry collects the
    statuses of its records (and of per-member rows in a list, e.g. its metrics)."""
    out: dict[str, list[str]] = {}
    for key, res in results.items():
        if not isinstance(res, dict):
            continue
        mine = _statuses(res) if "status" in res else []
        for sub, rec in res.items():
            if isinstance(rec, dict) and "status" in rec:
                out[sub] = _statuses(rec)
                mine += out[sub]
            elif isinstance(rec, list):  # per-member records (metrics rows)
                mine += [str(r["status"]) for r in rec if isinstance(r, dict) and "status" in r]
        if mine or "status" in res:
            out[key] = mine
    return out


def aborted(statuses: dict[str, list[str]], keys=None) -> dict[str, str]:
    """The keys (all when ``keys`` is None) whose trial did not complete -> first reason."""
    keys = statuses if keys is None else keys
    out = {}
    for k in keys:
        bad = [s for s in statuses.get(k, []) if s != "completed"]
        if bad:
            out[k] = bad[0]
    return out


def require_completed(output: StudyOutput, results: dict[str, dict]) -> StudyOutput:
    """An aborted trial is a failed trial, not a larger error: a claim holds only when
    every trial it compares (:attr:`Claim.trials`, else all of the study's) completed,
    except those whose abort the dissertation reports (:attr:`Claim.aborts_reported`).
    A claim naming a result that does not exist is refused (a typo would exempt it)."""
    st = trial_statuses(results)
    claims = []
    for c in output.claims:
        if c.trials is not None:
            missing = [k for k in c.trials if k not in st]
            if missing:
                raise KeyError(f"claim {c.text!r} names results without a status: {missing}")
        bad = {k: v for k, v in aborted(st, c.trials).items() if k not in c.aborts_reported}
        if bad:
            first = next(iter(bad))
            why = (f"{len(bad)} compared trial(s) did not complete ({first}: {bad[first]}); "
                   "an aborted trial is a failed trial, not a larger error")
            c = replace(c, holds=False, reason=why if not c.reason or c.holds
                        else f"{why}; {c.reason}")
        claims.append(c)
    output.claims = claims
    return output


def claim_from_test(text: str, source: str, res: TestResult, *, want_significant: bool,
                    detail: str = "", reason: str = "") -> Claim:
    """A claim that holds when the test is (or, ``want_significant=False``, is not)
    significant at alpha = 0.05."""
    holds = res.significant if want_significant else not res.significant
    stat = f"{res.test}: t = {res.statistic:.3g}, df = {res.df[0]:g}, p = {res.p_value:.3g}"
    if res.test.startswith("one-way"):
        stat = f"{res.test}: F({res.df[0]:g}, {res.df[1]:g}) = {res.statistic:.3g}, " \
               f"p = {res.p_value:.3g}"
    if detail:
        stat = f"{detail}; {stat}"
    return Claim(text, source, bool(holds), stat, float(res.p_value), "" if holds else reason)


EQUIVALENCE = 0.05  # "approximately the same input": means within 5 % of each other


def same_input_claim(text: str, source: str, new, old, *, unit: str, reason: str) -> Claim:
    """"No significant difference" in an input measure, as the dissertation judged it:
    its paired one-tailed test (new < old, the test of its tables) is not significant,
    and the means are practically the same (within :data:`EQUIVALENCE` of the old
    mean). The two-sided p is reported beside it."""
    import numpy as np

    from nmes.analysis.stats import paired_t

    new, old = np.asarray(new, float), np.asarray(old, float)
    one = paired_t(new, old, alternative="less")
    two = paired_t(new, old, alternative="two-sided")
    rel = float((new.mean() - old.mean()) / old.mean())
    holds = bool(not one.significant and abs(rel) <= EQUIVALENCE)
    stat = (f"mean {new.mean():.2f} vs {old.mean():.2f} {unit} ({100 * rel:+.1f} %); paired "
            f"one-tailed p = {one.p_value:.3g} (as in the table), two-sided p = "
            f"{two.p_value:.3g}")
    why = ""
    if not holds:
        why = reason if abs(rel) <= EQUIVALENCE else \
            f"the means differ by {100 * rel:+.1f} % (more than {100 * EQUIVALENCE:.0f} %)"
    elif two.significant:
        why = (f"holds by the dissertation's test; a two-sided test finds the {100 * rel:+.1f} "
               "% difference significant, because virtual trials vary less than sessions do")
    return Claim(text, source, holds, stat, float(one.p_value), why)
