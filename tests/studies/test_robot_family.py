"""The robot studies run each controller family as a few batches (one true delay,
assumed delay, B and gain per member); a member's result must be the setting run alone,
and the gain protocol of ch. 5.4 must be the one documented in ch5_robot."""

import dataclasses

import numpy as np
import pytest

from nmes.experiments.studies import ch5_robot as rb
from nmes.units import DEG_PER_RAD

SMALL_GRID = ((1.0, 1.0), (4.0, 1.0))
SMALL_PROP = (0.5, 1.0, 2.0)
SMALL_TRAD = (1.0, 0.25, 0.0625)


@pytest.fixture(scope="module")
def family():
    return rb.robot_family(family="pd", delays_ms=(1, 50, 100), series_at_ms=50, every=1,
                           grid=SMALL_GRID, prop=SMALL_PROP, trad_scales=SMALL_TRAD)


def test_member_equals_the_setting_run_alone(family):
    sc, build = rb._base("pd_comp", 0.05)
    built = build(sc, batch=1, seed=0)
    got = family[rb.result_key("pd_comp", 50)]
    ctrl = rb._comp_controller("pd_comp", built.controller, got["scale"], 0.05)
    alone = dataclasses.replace(built, controller=ctrl).simulate()
    assert alone.status[0] == got["status"] == "completed"
    e = alone.error[0] * DEG_PER_RAD
    np.testing.assert_allclose(got["rms_deg"], np.sqrt(np.mean(e**2, axis=0)), rtol=1e-9)
    np.testing.assert_allclose(got["q"], alone.q[0], atol=1e-9)


def test_compensated_gains_are_the_best_completing_grid_setting(family):
    for d in (1, 50, 100):
        r = family[rb.result_key("pd_comp", d)]
        grid = r["grid"]  # 4 factors, completed, summed RMS, robustness (NaN: not run)
        done = grid[grid[:, 4] == 1]
        assert r["status"] == "completed"
        # no Table 5-2 / 5-3 trials asked for here, so 100 ms too keeps the plain best
        assert np.sum(r["rms_deg"]) == pytest.approx(done[:, 5].min(), rel=1e-12)
        assert np.isnan(grid[:, 6]).all()


def test_second_pass_varies_alpha_at_the_first_pass_best_gain(family):
    for d in (50, 100):
        grid = family[rb.result_key("pd_comp", d)]["grid"]
        first = grid[(grid[:, 2] == 1) & (grid[:, 3] == 1)]
        # the first pass: every gain of the grid at the scenario's alpha
        assert {(a, b) for a, b in first[:, :2]} == {(a, a * m) for a, m in SMALL_GRID}
        best = first[first[:, 4] == 1][np.argmin(first[first[:, 4] == 1][:, 5])]
        second = grid[(grid[:, 0] == best[0]) & (grid[:, 1] == best[1])]
        assert set(second[:, 2]) == set(SMALL_PROP)
        assert set(second[:, 3]) == {1.0}  # the PD has no integral factor
    # the factor reaches the controller: alpha x 2 at 50 ms tracks differently
    sc, build = rb._base("pd_comp", 0.05)
    c = build(sc, batch=1, seed=0).controller
    ctrl = rb._comp_controller("pd_comp", c, np.array([[1, 1, 1, 1], [1, 1, 2, 1.0]]), 0.05)
    np.testing.assert_allclose(ctrl.alpha, [c.alpha, 2 * np.asarray(c.alpha)])
    np.testing.assert_allclose(ctrl.k_b, [c.k_b, c.k_b])


def test_a_gain_setting_has_four_factors():
    sc, build = rb._base("pid_comp", 0.05)
    c = build(sc, batch=1, seed=0).controller
    with pytest.raises(ValueError, match="rows of 4 factors"):
        rb._comp_controller("pid_comp", c, np.ones((3, 2)), 0.05)
    pid = rb._comp_controller("pid_comp", c, np.array([2.0, 3.0, 0.5, 4.0]), 0.05)
    np.testing.assert_allclose(pid.k_a, [2 * c.k_a[0], 3 * c.k_a[1]])
    np.testing.assert_allclose(pid.alpha1, 0.5 * np.asarray(c.alpha1))
    np.testing.assert_allclose(pid.alpha2, 4.0 * np.asarray(c.alpha2))


def test_traditional_kp_and_kd_are_retuned_independently(family):
    r = family[rb.result_key("pd", 100)]
    grid = r["trad_grid"]  # kp_scale, kd_scale, completed, summed RMS
    # the search is two-dimensional: every (Kp, Kd) pair of the scales, not one ladder,
    # then the factor-of-2 neighbours of the best pair (never above the compensated gains)
    pairs = {(a, b) for a, b in grid[:, :2]}
    assert {(a, b) for a in SMALL_TRAD for b in SMALL_TRAD} <= pairs
    assert grid[:, :2].max() <= 1.0
    done = grid[grid[:, 2] == 1]
    assert len(done) > 0
    best = done[np.argmin(done[:, 3])]
    assert (r["kp_scale"], r["kd_scale"]) == (best[0], best[1])
    assert np.sum(r["rms_deg"]) == pytest.approx(best[3], rel=1e-12)
    # the best setting is not simply the largest gain that completes
    assert np.sum(r["rms_deg"]) <= min(c for a, b, ok, c in done if a == b)


def test_no_retuning_at_1ms(family):
    r = family[rb.result_key("pd", 1)]
    assert r["trad_grid"].shape == (1, 4)
    assert (r["kp_scale"], r["kd_scale"]) == (1.0, 1.0)
    np.testing.assert_array_equal(r["scale"], family[rb.result_key("pd_comp", 1)]["scale"])


def test_best_completed_ignores_aborted_members():
    status = ["aborted: x", "completed", "completed", "aborted: y"]
    assert rb.best_completed(status, [0.1, 2.0, 1.0, 0.2]) == 2
    assert rb.best_completed(["aborted: x"], [0.1]) is None


def test_fig_5_2_components_add_up_to_the_logged_command(family):
    r = family[rb.result_key("pd_comp", 50)]
    np.testing.assert_allclose(r["pd_part"] + r["comp_part"], r["u"], atol=1e-9)
    # the compensating term works against the PD part (Fig. 5-2)
    for j in (0, 1):
        assert np.corrcoef(r["pd_part"][:, j], r["comp_part"][:, j])[0, 1] < -0.5


def test_unknown_family_is_refused():
    with pytest.raises(ValueError, match="family: must be pd or pid"):
        rb.robot_family(family="pdd")


def test_the_old_100ms_gains_were_unstable_in_the_explicit_sum_only():
    # docs/experiments.md: k_b = (1600, 160), alpha = (10, 20) gave eigenvalues of
    # k_b B dt of 0.343 and 1.279; per eigenvalue c the explicit sum's own loop has
    # p(z) = z^d + c (z^(d-1) + ... + 1), no root at z = 1 (p(1) = 1 + c d), and for
    # c = 1.279 a root of modulus 1.00567; the implicit form has none outside the circle.
    from nmes.controllers.predictor import PDCompensated

    sc, build = rb._base("pd_comp", 0.1)
    B = build(sc, batch=1, seed=0).controller._B()
    old = PDCompensated(k_b=np.array([1600.0, 160.0]), alpha=np.array([10.0, 20.0]), B=B,
                        delay_s=0.1, dt=1e-3)
    g = np.sort(np.linalg.eigvals(np.diag(old.k_b) @ B * old.dt).real)
    np.testing.assert_allclose(g, [0.343, 1.279], atol=1e-3)
    assert old.own_loop_gain() == pytest.approx(1.279, abs=1e-3)
    d = 100
    moduli = [np.abs(np.roots(np.r_[1.0, np.full(d, gi)])).max() for gi in g]
    assert moduli[0] < 1.0 < moduli[1]
    assert moduli[1] == pytest.approx(1.00567, abs=1e-5)
    # the scenario's gains now: well inside, no warning
    new = build(sc, batch=1, seed=0).controller
    assert new.own_loop_gain() < 0.05


def test_100ms_keeps_the_best_setting_that_completes_every_robustness_trial(monkeypatch):
    # candidates in order of nominal RMS: 2 aborts one robustness trial, 0 completes all
    conds = [(0, -90), (0, 90)]
    aborting = {2: {1}}  # candidate -> indices of conds that abort

    class Fake:
        def __init__(self, cand):
            n = len(conds)
            self.status = ["aborted: input limit" if i in aborting.get(k, ()) else "completed"
                           for k in cand for i in range(n)]
            self.end_index = np.full(len(self.status), 10)
            self.err_deg = np.ones((len(self.status), 10, 2))
            self.t = np.arange(10) * 1e-3
            # the streaming metrics of those errors (the study reads its RMS there)
            self.extras = {"metrics": [{"rms_error_deg_j1": 1.0, "rms_error_deg_j2": 1.0}
                                       for _ in self.status]}

    g = np.array([[1.0, 1.0, 1.0, 1.0], [2.0, 2.0, 1.0, 1.0], [4.0, 4.0, 1.0, 1.0]])
    seen = []

    def fake_batch(family, comp, sc, build, c, scales, cs):
        cand = [int(np.flatnonzero((g == s).all(axis=1))[0]) for s in scales]
        seen.append(cand)
        return Fake(cand)

    monkeypatch.setattr(rb, "_robust_batch", fake_batch)
    monkeypatch.setattr(rb, "ROBUST_CHUNK", 1)
    out = {}
    pick, tried = rb._robust_pick("pd", "pd_comp", None, None, None, g, [2, 0, 1], conds, out)
    assert (pick, tried) == (0, 2) and seen == [[2], [0]]
    assert out[rb.result_key("pd_comp", 100, 90)]["status"] == "completed"
    # a setting already known to abort one is not run again; a new abort is recorded
    failed = {tuple(g[2])}
    seen.clear()
    aborting[0] = {0}
    pick, tried = rb._robust_pick("pd", "pd_comp", None, None, None, g, [2, 0, 1], conds, {},
                                  failed)
    assert (pick, tried) == (1, 2) and seen == [[0], [1]]
    assert failed == {tuple(g[2]), tuple(g[0])}


def test_the_100ms_reason_is_stated_only_when_measured():
    from nmes.experiments.studies.ch5 import _why_not_better

    trad = {"rms_deg": np.array([0.5, 1.0])}
    comp = {"scale": np.array([1.0, 1.0, 1.0, 1.0]),
            # 4 factors, completed, summed RMS, robustness (1 / 0 / NaN: not run)
            "grid": np.array([[32, 32, 1, 1, 1, 0.4, 0], [16, 16, 1, 1, 1, 1.2, 0],
                              [1, 1, 1, 1, 1, 3.0, 1], [2, 2, 1, 1, 0, 9.0, np.nan]])}
    why = _why_not_better(comp, trad, 100)
    assert "2 of the 4 compensated settings" in why and "aborts a Table 5-2 / 5-3" in why
    # a better setting whose robustness was never run: no such statement
    comp["grid"][0, 6] = np.nan
    assert "aborts" not in _why_not_better(comp, trad, 100)
    assert "aborts" not in _why_not_better(comp, trad, 50)


def test_pid_gain_search_records_each_setting_and_its_traditional_counterpart():
    # two settings: robust (completes every Table 5-3 trial) or not, and the traditional
    # PID with the same gains run only for the robust ones; a seed repeats the draw
    a = rb.pid_gain_search(3, seed=1, assumed_pcts=(100, -90))
    b = rb.pid_gain_search(3, seed=1, assumed_pcts=(100, -90))
    assert [x["k_a"].tolist() for x in a] == [x["k_a"].tolist() for x in b]
    for x in a:
        for k, r in rb.SEARCH_RANGES.items():
            lo, hi = np.array(r).T
            assert np.all((x[k] >= lo) & (x[k] <= hi))
        assert (x["trad_status"] != "not run") == x["robust"]
        if x["robust"]:
            assert np.isfinite(x["comp_rms_deg"])
    # a setting the study keeps at 100 ms is robust there, and the search agrees
    sc, build = rb._base("pid_comp", 0.1)
    c = build(sc, batch=1, seed=0).controller
    fixed = {k: tuple((v, v) for v in np.ravel(getattr(c, k)) * np.ones(2))
             for k in rb.SEARCH_RANGES}  # the scenario's gains, drawn exactly
    one = rb.pid_gain_search(1, ranges=fixed, assumed_pcts=(100, -90))[0]
    assert one["robust"] and one["trad_status"] == "completed"
    with pytest.raises(ValueError, match="n: a positive number"):
        rb.pid_gain_search(0)


def test_the_study_rms_is_the_engines_metric_of_the_error_traces():
    from nmes.experiments.registry import build, get_scenario

    sc = get_scenario("robot-pd-comp-100ms", ["sim.duration_s=2.0"])
    res = rb._run(sc, build, build(sc).controller, [0.05, 0.1])
    for i in range(2):
        e = res.err_deg[i, :int(res.end_index[i])]
        np.testing.assert_allclose(rb._rms(res, i), np.sqrt(np.mean(e * e, axis=0)),
                                   rtol=1e-13, atol=0.0)
        assert rb._summary(res, i)["rms_deg"].tolist() == rb._rms(res, i).tolist()
