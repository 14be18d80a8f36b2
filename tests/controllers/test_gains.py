"""Gain conditions: hand-checked margins and the metrics.json record."""

import pytest

from nmes.analysis import gains


def test_margins_by_hand():
    (c,) = gains.rise_3_20(beta=5.0, alpha2=2.0, zeta_Nd=1.0, zeta_Nd_dot=4.0)
    assert c.holds and c.margin == pytest.approx(5.0 - (1.0 + 2.0)) and c.equation == "(3-20)"
    r = gains.pid_comp_5_18(alpha1=0.4, alpha2=3.0, k_a=2.0, tau=0.1, zeta2=5.0)
    assert [x.holds for x in r] == [False, True, True]
    assert r[2].margin == pytest.approx(2 * 2.0 - 4.0 * 0.01 * 25.0)
    r = gains.pd_comp_5_49(alpha=1.0, k_b=10.0, tau=0.1, b=1.0, eta_bar=0.3, m2=1.0)
    assert r[0].margin == pytest.approx(0.4) and r[1].margin == pytest.approx(2 * 0.4 - 0.1)
    r = gains.dcal_6_24(beta=5.0, alphas=(7.0, 6.0), zeta_Nd=2.0, zeta_Nd_dot=12.0)
    assert r[0].margin == pytest.approx(1.0) and all(x.holds for x in r)
    (c,) = gains.backstepping_4_44(alpha=3.0, ks=0.5, zeta2=1.0)
    assert not c.holds and c.margin == pytest.approx(-0.5)
    d = c.as_dict()
    assert set(d) == {"condition", "equation", "holds", "margin", "note"}


def test_check_built_on_the_dcal_scenario():
    from nmes.experiments.registry import build, get_scenario

    res = gains.check_built(build(get_scenario("dcal-tau3")))
    assert [r.equation for r in res] == ["(6-24)"] * 3
    assert all(r.holds for r in res)


def test_check_built_reports_the_explicit_sum_on_the_robot():
    from nmes.experiments.registry import build, get_scenario

    res = gains.check_built(build(get_scenario("robot-pd-comp-100ms")))
    (ex,) = [r for r in res if "explicit past-input sum" in r.condition]
    # k_b = (40, 1.5), B = M^-1(0), dt = 1 ms: lambda_max = 0.0178
    assert ex.holds and ex.margin == pytest.approx(1.0 - 0.0178, abs=5e-4)
    (c,) = gains.explicit_sum(1.279)
    assert not c.holds and c.margin == pytest.approx(-0.279)
