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

import importlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from nmes.analysis.stats import TestResult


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
    """A claim of the dissertation, checked in simulation."""

    text: str
    source: str  # table / figure / section
    holds: bool
    statistic: str  # what was compared, with the simulated numbers
    p_value: float | None = None
    reason: str = ""  # why it does not hold (or a caveat), when known

    def as_dict(self) -> dict:
        return asdict(self)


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
