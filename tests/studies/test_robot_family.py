"""The robot studies run each controller family as a few batches (one true delay,
assumed delay and B per member); a member's result must be the setting run alone."""

import dataclasses

import numpy as np
import pytest

from nmes.experiments.studies import ch5_robot as rb


@pytest.fixture(scope="module")
def family():
    return rb.robot_family(family="pd", delays_ms=(10, 50), series_at_ms=50, every=1)


def test_member_equals_the_setting_run_alone(family):
    sc, build = rb._base("pd_comp", 0.05)
    built = build(sc, batch=1, seed=0)
    got = family[rb.result_key("pd_comp", 50)]
    ctrl = rb._comp_controller("pd_comp", built.controller, got["scale"], 0.05)
    alone = dataclasses.replace(built, controller=ctrl).simulate()
    assert alone.status[0] == got["status"] == "completed"
    e = alone.error[0] * rb.DEG
    np.testing.assert_allclose(got["rms_deg"], np.sqrt(np.mean(e**2, axis=0)), rtol=1e-9)
    np.testing.assert_allclose(got["q"], alone.q[0], atol=1e-9)


def test_traditional_pd_keeps_the_largest_gain_that_completes(family):
    r10, r50 = family[rb.result_key("pd", 10)], family[rb.result_key("pd", 50)]
    assert r10["status"] == r50["status"] == "completed"
    # a longer delay never allows larger gains
    assert r50["reduction"] <= r10["reduction"] < 1.0
    # and the compensated controller beats it at 50 ms on both links (Table 5-1)
    assert np.all(family[rb.result_key("pd_comp", 50)]["rms_deg"] < r50["rms_deg"])


def test_fig_5_2_components_add_up_to_the_logged_command(family):
    r = family[rb.result_key("pd_comp", 50)]
    np.testing.assert_allclose(r["pd_part"] + r["comp_part"], r["u"], atol=1e-9)
    # the compensating term works against the PD part (Fig. 5-2)
    for j in (0, 1):
        assert np.corrcoef(r["pd_part"][:, j], r["comp_part"][:, j])[0, 1] < -0.9


def test_unknown_family_is_refused():
    with pytest.raises(ValueError, match="family: must be pd or pid"):
        rb.robot_family(family="pdd")


def test_compensator_own_loop_is_unstable_for_the_100ms_gains():
    # docs/experiments.md, "Why Tables 5-2 and 5-3 abort": with the plant's response held
    # fixed, u_k = k_b e2 - k_b B dt (u_k-1 + ... + u_k-d). Per eigenvalue g of k_b B dt the
    # characteristic polynomial is x^d + g (x^(d-1) + ... + 1).
    sc, build = rb._base("pd_comp", 0.1)
    c = build(sc, batch=1, seed=0).controller
    g = np.sort(np.linalg.eigvals(np.diag(c.k_b) @ c._B() * c.dt).real)
    np.testing.assert_allclose(g, [0.343, 1.279], atol=1e-3)
    d = 100
    moduli = [np.abs(np.roots(np.r_[1.0, np.full(d, gi)])).max() for gi in g]
    assert moduli[0] < 1.0 < moduli[1]
    assert moduli[1] == pytest.approx(1.0057, abs=1e-4)
    # one eighth of the gains: both eigenvalues well below 1, no root outside the circle
    assert all(np.abs(np.roots(np.r_[1.0, np.full(d, gi / 8)])).max() < 1.0 for gi in g)
