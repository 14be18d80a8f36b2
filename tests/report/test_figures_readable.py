"""The run figure and the study figures are made to be read (issue 16, item 6).

Checked on the drawn figures (captured before saving): the title carries the scenario,
the overrides and the seed; the steady-state window is shaded from settle_s; the error
panels state e = q_d - q; the applied input is drawn over the computed one; every joint
of a two-link result has its panels and its metrics (the numbers compute_metrics gives);
no legend overlaps any axes' data area. ``nmes run``'s summary prints the gain-condition
verdicts that fail and the oscillation warning.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import nmes.report.figures as figures
import nmes.report.study_figures as study_figures
from nmes.analysis.metrics import compute_metrics
from nmes.cli import format_metrics
from nmes.report.figures import legend_overlaps, outside_legend, run_title, trial_figure
from nmes.report.study_figures import bars, grid_lines, panels


@pytest.fixture
def drawn(monkeypatch):
    """The figures the report functions finish, kept open for inspection."""
    figs = []

    def keep(fig, path, dpi):
        fig.savefig(path, dpi=dpi)
        figs.append(fig)

    monkeypatch.setattr(figures, "_finish", keep)
    monkeypatch.setattr(study_figures, "_finish", keep)
    yield figs
    plt = figures._plt()
    for f in figs:
        plt.close(f)


def fake_result(n_joints: int, n_inputs: int, *, T: int = 2001, dt: float = 0.005):
    t = np.arange(T) * dt
    q_des = np.zeros((T, 5, n_joints))
    q = np.zeros((1, T, n_joints))
    for j in range(n_joints):
        q_des[:, 0, j] = 0.4 * np.sin(2 * np.pi * t / (3 + j))
        q_des[:, 1, j] = np.gradient(q_des[:, 0, j], dt)
        q[0, :, j] = q_des[:, 0, j] - 0.02 * (j + 1) * np.sin(2 * np.pi * t / 3.1)
    u = np.stack([10 + 5 * np.sin(t * (k + 1)) for k in range(n_inputs)], -1)[None]
    ua = np.clip(np.round(u / 2) * 2, 0, 13)  # quantised and capped: differs visibly
    return SimpleNamespace(t=t, end_index=np.array([T]), q=q, q_des=q_des, u_cmd=u,
                           u_applied=ua, input_unit="V")


def _lines(ax):
    return {ln.get_label(): ln for ln in ax.get_lines()}


def test_run_title_names_scenario_seed_and_overrides():
    t = run_title("rise-dual-period", "Table 3-2", seed=7, overrides=["controller.ks=20",
                                                                      "sim.duration_s=5"])
    assert t == ("rise-dual-period (Table 3-2)\nseed 7; overrides: controller.ks=20, "
                 "sim.duration_s=5")
    assert run_title("x", seed=0).endswith("overrides: none")


def test_knee_run_figure(drawn, tmp_path):
    res = fake_result(1, 1)
    title = run_title("rise-dual-period", "Table 3-2", seed=3, overrides=["controller.ks=20"])
    trial_figure(res, tmp_path / "f.png", settle_s=4.0, title=title)
    (fig,) = drawn
    assert (tmp_path / "f.png").stat().st_size > 10_000
    assert fig._suptitle.get_text() == title
    angle, err, inp = fig.axes
    # steady state shaded on every panel, from settle_s to the end
    for a in fig.axes:
        spans = [p for p in a.patches if p.get_facecolor()[:3] == pytest.approx((0.9,) * 3)]
        assert len(spans) == 1
        x0, x1 = spans[0].get_x(), spans[0].get_x() + spans[0].get_width()
        assert x0 == pytest.approx(4.0) and x1 == pytest.approx(res.t[-1])
    # the sign convention is on the error panel, and the line is q_d - q
    labels = [t.get_text() for t in err.get_legend().get_texts()]
    assert "e = q_d - q" in labels and "below q_d" in err.get_legend().get_title().get_text()
    e_line = _lines(err)["e = q_d - q"]
    np.testing.assert_allclose(e_line.get_ydata(),
                               np.degrees(res.q_des[:, 0, 0] - res.q[0, :, 0]))
    # the metrics above the error panel are those of metrics.json
    m = compute_metrics(res.t, res.q_des[:, 0, 0], res.q[0, :, 0], res.u_cmd[0, :, 0],
                        settle_s=4.0)
    assert f"RMS error {m['rms_error_deg']:.2f} deg" in err.get_title(loc="left")
    assert f"max steady-state error {m['max_steady_state_error_deg']:.2f} deg" in \
        err.get_title(loc="left")
    # the applied input is drawn over the computed one, in a contrasting colour
    ln = _lines(inp)
    comp, appl = ln["computed"], ln["applied (limits, hold, delay)"]
    assert appl.get_zorder() > comp.get_zorder()
    assert appl.get_color() != comp.get_color() and appl.get_alpha() in (None, 1.0)
    np.testing.assert_array_equal(appl.get_ydata(), res.u_applied[0, :, 0])
    assert legend_overlaps(fig) == []
    _inside_the_figure(fig)


def test_two_link_run_figure_has_every_joint_and_its_metrics(drawn, tmp_path):
    res = fake_result(2, 2)
    res.input_unit = "N m"
    trial_figure(res, tmp_path / "f.png", settle_s=2.0, title="robot")
    (fig,) = drawn
    assert len(fig.axes) == 6  # angle + error per joint, one panel per input
    for j in range(2):
        err = fig.axes[2 * j + 1]
        m = compute_metrics(res.t, res.q_des[:, 0, j], res.q[0, :, j], res.u_cmd[0, :, j],
                            settle_s=2.0)
        assert err.get_title(loc="left").startswith(f"joint {j + 1}: RMS error "
                                                    f"{m['rms_error_deg']:.2f} deg")
        assert fig.axes[2 * j].get_ylabel() == f"joint {j + 1} (deg)"
        assert fig.axes[4 + j].get_ylabel() == f"input {j + 1} (N m)"
    assert legend_overlaps(fig) == []
    _inside_the_figure(fig)


def _inside_the_figure(fig):
    """Every legend and axes title lies inside the figure (fixed margins, no layout engine)."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    fb = fig.bbox
    for a in fig.axes:
        items = [a.get_legend(), a.title, a._left_title, a.yaxis.label]
        for it in items:
            if it is None or (hasattr(it, "get_text") and not it.get_text()):
                continue
            b = it.get_window_extent(r)
            assert b.x0 >= fb.x0 - 0.5 and b.x1 <= fb.x1 + 0.5, it
            assert b.y0 >= fb.y0 - 0.5 and b.y1 <= fb.y1 + 0.5, it


def test_study_figures_keep_legends_off_the_data(drawn, tmp_path):
    res = fake_result(1, 1)
    t = res.t
    col = {"t": t, "q_des": np.degrees(res.q_des[:, 0, 0]), "q": np.degrees(res.q[0, :, 0]),
           "u": res.u_cmd[0, :, 0], "unit": "V", "title": "Fig. 3-6"}
    panels(tmp_path / "p.png", [col, dict(col, title="other leg")], suptitle="Fig. 3-6")
    cells = [[{"t": t, "lines": [("PD", np.sin(t), "C0-"), ("PD + CPTR", np.cos(t), "C3-.")],
               "ylabel": "link 1 error (deg)", "title": "Fig. 5-3"}] * 2] * 2
    grid_lines(tmp_path / "g.png", cells)
    bars(tmp_path / "b.png", ["a", "b", "c"], [1, 2, 3], [0.1, 0.2, 0.3], xlabel="x",
         ylabel="y", published=[1.1, np.nan, 2.9])
    assert len(drawn) == 3
    for fig in drawn:
        assert legend_overlaps(fig) == []
        assert any(a.get_legend() is not None for a in fig.axes)


def test_the_overlap_check_sees_a_legend_over_the_data():
    plt = figures._plt()
    fig, (a, b) = plt.subplots(2, 1)
    a.plot([0, 1], [0, 1], label="line")
    a.legend(loc="upper right")  # inside: over the data area
    b.plot([0, 1], [1, 0], label="other")
    outside_legend(b)
    assert legend_overlaps(fig) == ["legend of axes 0 overlaps the data area of axes 0"]
    plt.close(fig)


def test_run_summary_prints_failing_gain_conditions_and_the_oscillation_warning():
    m = {"status": "completed", "rms_error_deg": 6.4, "settle_s": 4.0,
         "max_steady_state_error_deg": 16.0, "oscillating": True,
         "oscillation_amplitude_deg": 8.1, "oscillation_hz": 2.2,
         "gain_conditions": [
             {"condition": "beta > zeta_Nd + zeta_Nd'/alpha2", "equation": "(3-20)",
              "holds": False, "margin": -35.2, "note": "bounds estimated along q_d"},
             {"condition": "lambda < 1", "equation": "(5-8)", "holds": True, "margin": 0.2,
              "note": ""}]}
    out = format_metrics(m, "V")
    assert "warning: the error oscillates after settling" in out
    assert ("warning: gain condition (3-20) does not hold: beta > zeta_Nd + zeta_Nd'/alpha2 "
            "(margin -35.2; bounds estimated along q_d)") in out
    assert "(5-8)" not in out  # conditions that hold are not warned about
    ok = dict(m, oscillating=False, gain_conditions=[m["gain_conditions"][1]])
    out = format_metrics(ok, "V")
    assert "warning" not in out and "gain conditions: all 1 hold ((5-8))" in out


def test_run_summary_has_per_joint_rows_for_two_link_metrics():
    m = {"status": "completed"}
    for j, (rms, osc) in enumerate([(0.25, False), (0.40, True)], start=1):
        m.update({f"rms_error_deg_j{j}": rms, f"settle_s_j{j}": 1.0,
                  f"max_steady_state_error_deg_j{j}": 2 * rms, f"oscillating_j{j}": osc})
    out = format_metrics(m, "N m")
    assert "joint 1: RMS error" in out and "joint 2: max steady-state error (t >= 1 s)" in out
    assert "warning: joint 2: the error oscillates" in out
    assert "joint 1: the error oscillates" not in out
