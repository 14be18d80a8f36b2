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
