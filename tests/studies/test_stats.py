"""Statistics against hand-computed values (closed forms for small degrees of freedom)."""

import math

import numpy as np
import pytest

from nmes.analysis import stats


def test_mean_sd_uses_the_sample_sd():
    m, sd = stats.mean_sd([2, 4, 4, 4, 5, 5, 7, 9])
    assert m == 5.0
    assert sd == pytest.approx(math.sqrt(32 / 7))


def test_paired_one_tailed_t_matches_the_df2_closed_form():
    # d = a - b = (-1, -1, -0.4): mean -0.8, sd sqrt(0.12), t = -0.8 / (sd / sqrt 3) = -4.
    r = stats.paired_t_one_tailed([1, 2, 3.5], [2, 3, 3.9])
    assert r.statistic == pytest.approx(-4.0)
    # Student t, 2 df: CDF(t) = 1/2 + t / (2 sqrt(2 + t^2)).
    assert r.p_value == pytest.approx(0.5 - 4 / (2 * math.sqrt(18)))
    assert r.df == (2.0,) and r.significant


def test_one_tailed_direction_and_two_sided():
    a, b = [1, 2, 3.5], [2, 3, 3.9]
    less = stats.paired_t(a, b, alternative="less").p_value
    greater = stats.paired_t(a, b, alternative="greater").p_value
    two = stats.paired_t(a, b, alternative="two-sided").p_value
    assert less + greater == pytest.approx(1.0)
    assert two == pytest.approx(2 * less)


def test_paired_t_rejects_unequal_lengths():
    with pytest.raises(ValueError, match="differ in length"):
        stats.paired_t([1, 2, 3], [1, 2])


def test_one_way_anova_matches_the_hand_computed_F():
    # Means 2, 3, 6 (grand 11/3): SSB = 26, SSW = 6 -> F = (26/2)/(6/6) = 13.
    r = stats.one_way_anova({"a": [1, 2, 3], "b": [2, 3, 4], "c": [5, 6, 7]})
    assert r.statistic == pytest.approx(13.0)
    # F(2, d2) survival function: (1 + 2 F / d2)^(-d2/2) = (16/3)^-3.
    assert r.p_value == pytest.approx((16 / 3) ** -3)
    assert r.df == (2.0, 6.0)


def test_tukey_hsd_pairs_and_signs():
    g = {"a": [1, 2, 3], "b": [2, 3, 4], "c": [5, 6, 7]}
    rows = stats.tukey_hsd(g)
    assert len(rows) == 3
    ca = stats.tukey_pair(rows, "c", "a")
    assert ca["mean_diff"] == pytest.approx(4.0) and ca["p_value"] < 0.05
    assert ca["ci_low"] < 4.0 < ca["ci_high"]
    ab = stats.tukey_pair(rows, "a", "b")
    assert ab["mean_diff"] == pytest.approx(-1.0) and ab["p_value"] > 0.05
    # Tukey's test is more conservative than an unadjusted two-sample t-test.
    from scipy.stats import ttest_ind

    assert ab["p_value"] >= ttest_ind(g["a"], g["b"]).pvalue


def test_identical_groups_are_not_significant():
    x = np.array([1.0, 2.0, 3.0, 4.0])
    assert stats.one_way_anova([x, x + 0.0]).p_value == pytest.approx(1.0)


def test_same_input_claim_uses_the_one_tailed_test_and_a_5_percent_margin():
    from nmes.experiments.studies.base import same_input_claim

    old = [30.0, 31.0, 29.0, 32.0]
    slightly_more = [30.3, 31.2, 29.4, 32.1]  # +0.8 %: one-tailed (less) p ~ 1
    assert same_input_claim("c", "s", slightly_more, old, unit="V", reason="r").holds
    much_more = [v * 1.2 for v in old]  # +20 %: not "approximately the same"
    c = same_input_claim("c", "s", much_more, old, unit="V", reason="r")
    assert not c.holds and "20.0 %" in c.reason
    less = [29.0, 30.1, 28.2, 31.0]  # consistently lower: the one-tailed test rejects
    c = same_input_claim("c", "s", less, old, unit="V", reason="r")
    assert not c.holds and c.p_value < 0.05 and c.reason == "r"
