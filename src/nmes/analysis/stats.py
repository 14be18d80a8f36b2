"""The statistics the dissertation used (ch. 3.4.4, 5.5.1, 5.5.2), on scipy.stats.

- mean and sample standard deviation (ddof = 1) across legs (Tables 3-2, 3-4, 3-5);
- paired one-tailed Student's t-tests at alpha = 0.05 (Tables 3-4, 3-5, 3-7, 5-5);
- one-way ANOVA and Tukey's HSD post-hoc test (ch. 5.5.1, Figs. 5-6...5-8).

Every function returns plain floats so that results serialise to JSON unchanged.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats as _st

ALPHA = 0.05  # level of significance used throughout the dissertation


@dataclass(frozen=True, slots=True)
class TestResult:
    test: str  # e.g. "paired t (one-tailed, H1: mean(a - b) < 0)"
    statistic: float  # t or F
    p_value: float
    df: tuple[float, ...]  # degrees of freedom
    n: int  # number of observations (pairs for a paired test)

    @property
    def significant(self) -> bool:
        return bool(self.p_value < ALPHA)

    def as_dict(self) -> dict:
        return asdict(self)


def mean_sd(x) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof = 1) of a 1-D sample."""
    a = np.asarray(x, dtype=float).ravel()
    if a.size == 0:
        raise ValueError("mean_sd: empty sample")
    sd = float(np.std(a, ddof=1)) if a.size > 1 else float("nan")
    return float(np.mean(a)), sd


def _pairs(a, b) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a, dtype=float).ravel()
    b = np.asarray(b, dtype=float).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired test: samples differ in length ({a.size} vs {b.size})")
    if a.size < 2:
        raise ValueError("paired test: needs at least two pairs")
    return a, b


def paired_t(a, b, *, alternative: str = "less") -> TestResult:
    """Paired Student's t-test of d = a - b.

    ``alternative`` "less" (H1: mean d < 0, one-tailed), "greater" (one-tailed) or
    "two-sided". The dissertation's tests are one-tailed ("a is lower than b").
    """
    if alternative not in ("less", "greater", "two-sided"):
        raise ValueError(f"alternative: must be less, greater or two-sided (got {alternative!r})")
    a, b = _pairs(a, b)
    d = a - b
    n = d.size
    sd = np.std(d, ddof=1)
    if sd == 0.0:  # degenerate: every pair differs by the same amount
        m = float(np.mean(d))
        t = float("inf") * np.sign(m) if m != 0 else 0.0
        if alternative == "less":
            p = 0.0 if m < 0 else 1.0
        elif alternative == "greater":
            p = 0.0 if m > 0 else 1.0
        else:
            p = 0.0 if m != 0 else 1.0
        return TestResult(_name(alternative), float(t), float(p), (float(n - 1),), n)
    res = _st.ttest_rel(a, b, alternative=alternative)
    return TestResult(_name(alternative), float(res.statistic), float(res.pvalue),
                      (float(n - 1),), n)


def paired_t_one_tailed(a, b) -> TestResult:
    """Paired one-tailed t-test, H1: a < b on average (e.g. NN+RISE RMS < RISE RMS)."""
    return paired_t(a, b, alternative="less")


def _name(alternative: str) -> str:
    if alternative == "two-sided":
        return "paired t (two-sided)"
    sign = "<" if alternative == "less" else ">"
    return f"paired t (one-tailed, H1: mean(a - b) {sign} 0)"


def one_way_anova(groups) -> TestResult:
    """One-way ANOVA across k >= 2 groups (a mapping label -> sample, or a list)."""
    samples = [np.asarray(g, dtype=float).ravel() for g in _values(groups)]
    if len(samples) < 2 or any(s.size < 2 for s in samples):
        raise ValueError("one_way_anova: needs at least two groups of at least two values")
    res = _st.f_oneway(*samples)
    N = sum(s.size for s in samples)
    k = len(samples)
    return TestResult("one-way ANOVA", float(res.statistic), float(res.pvalue),
                      (float(k - 1), float(N - k)), N)


def tukey_hsd(groups) -> list[dict]:
    """Tukey's honestly significant difference test, every pair of groups.

    Returns rows {a, b, mean_diff (a - b), p_value, ci_low, ci_high} (95 % family-wise).
    """
    labels = list(groups) if isinstance(groups, dict) else list(range(len(groups)))
    samples = [np.asarray(g, dtype=float).ravel() for g in _values(groups)]
    res = _st.tukey_hsd(*samples)
    ci = res.confidence_interval(confidence_level=1 - ALPHA)
    out = []
    for i in range(len(samples)):
        for j in range(i + 1, len(samples)):
            out.append({
                "a": labels[i],
                "b": labels[j],
                "mean_diff": float(np.mean(samples[i]) - np.mean(samples[j])),
                "p_value": float(res.pvalue[i, j]),
                "ci_low": float(ci.low[i, j]),
                "ci_high": float(ci.high[i, j]),
            })
    return out


def tukey_pair(rows: list[dict], a, b) -> dict:
    """The row of :func:`tukey_hsd` comparing a with b (sign arranged as a - b)."""
    for r in rows:
        if r["a"] == a and r["b"] == b:
            return r
        if r["a"] == b and r["b"] == a:
            return {**r, "a": a, "b": b, "mean_diff": -r["mean_diff"],
                    "ci_low": -r["ci_high"], "ci_high": -r["ci_low"]}
    raise KeyError(f"no Tukey comparison of {a!r} with {b!r}")


def _values(groups):
    return list(groups.values()) if isinstance(groups, dict) else list(groups)
