"""Ch. 4.5: NN backstepping fatigue controller vs RISE in simulation (Figs. 4-2...4-8).

As in the dissertation this is a simulation on one nominal model (the ch. 4 scenarios'
subject) with calcium dynamics (4-5) and fatigue (4-7), ideal sensing (the controller
needs q''), 60 s.
"""

from __future__ import annotations

import numpy as np

from nmes.experiments.studies import register
from nmes.experiments.studies.base import Claim, Row, StudyOutput, Trial
from nmes.experiments.studies.ch3 import column, fig
from nmes.units import DEG_PER_RAD

KNEE = "nmes.experiments.studies.trials:knee_trial"
DURATION_S = 60.0  # not stated; long enough for fatigue (T_f = 30 s) to act [guess]
SETTLE_S = 10.0  # "steady state" taken after 10 s [guess]
BAND_NN = 0.5  # deg [seed]


# The ch. 4 scenarios: a pulse-width modulated, fatigue-prone subject (F_max 1500 N,
# recruitment 20-500 us), 60 s, steady state after 10 s, ideal q'' sensing.
CASES = {  # key: (figure, scenario, sections, label)
    "nn_6s": ("4-2", "nn-backstepping-fatigue-6s", {}, "NN backstepping, 6 s, fatigue"),
    "nn_2s": ("4-3", "nn-backstepping-fatigue-2s", {}, "NN backstepping, 2 s, fatigue"),
    "rise_6s": ("4-4", "rise-fatigue-6s", {"plant": {"fatigue": False}},
                "RISE, 6 s, no fatigue"),
    "rise_2s": ("4-5", "rise-fatigue-6s", {"plant": {"fatigue": False}, "reference": {
        "periods_s": [2.0]}}, "RISE, 2 s, no fatigue"),
    "rise_6s_fatigue": ("4-6", "rise-fatigue-6s", {}, "RISE, 6 s, fatigue"),
}


def _trials():
    return [Trial(f"ch4/{key}", KNEE, {"scenario_name": scen, "sections": sec, "seed": 40,
                                       "settle_s": SETTLE_S, "every": 20})
            for key, (_f, scen, sec, _l) in CASES.items()]


def _err(r):
    return (r["q_des"][:, 0] - r["q"][0, :, 0]) * DEG_PER_RAD


def _win(r, t0, t1):
    t = r["t"]
    return float(np.max(np.abs(_err(r)[(t >= t0) & (t < t1)])))


def _analyze(res):
    out = StudyOutput()
    R = {k: res[f"ch4/{k}"] for k in CASES}
    ss = {k: _win(R[k], SETTLE_S, DURATION_S + 1) for k in CASES}
    pub = {"nn_6s": BAND_NN, "nn_2s": BAND_NN, "rise_6s": 8.0, "rise_2s": 14.0,
           "rise_6s_fatigue": None}
    for k, (f, _s, _sec, lab) in CASES.items():
        out.rows.append(Row(f"Fig. {f}: {lab}: max |e| after {SETTLE_S:g} s", "deg", pub[k],
                            ss[k]))
    worst = max(ss["nn_6s"], ss["nn_2s"])
    ok = bool(worst <= BAND_NN and all(R[k]["status"][0] == "completed"
                                       for k in ("nn_6s", "nn_2s")))
    out.claims.append(Claim(
        "the NN backstepping controller keeps the steady-state error within +-0.5 deg for "
        "the 6 s and 2 s trajectories with fatigue", "Figs. 4-2, 4-3, 4-7, ch. 4.5", ok,
        f"max |e| after {SETTLE_S:g} s: 6 s {ss['nn_6s']:.3f} deg, 2 s {ss['nn_2s']:.3f} deg",
        reason="" if ok else "the controller's error exceeds the band in this model"))
    early = _win(R["rise_6s_fatigue"], SETTLE_S, 20.0)
    late = _win(R["rise_6s_fatigue"], DURATION_S - 10.0, DURATION_S + 1)
    ok = bool(late > early and late > _win(R["rise_6s"], DURATION_S - 10.0, DURATION_S + 1))
    out.claims.append(Claim(
        "RISE degrades later in time when fatigue is in the muscle dynamics",
        "Fig. 4-6, ch. 4.5", ok,
        f"RISE 6 s with fatigue: max |e| 10-20 s {early:.2f} deg, last 10 s {late:.2f} deg; "
        f"without fatigue, last 10 s {_win(R['rise_6s'], DURATION_S - 10, DURATION_S + 1):.2f}"
        " deg", reason="" if ok else "fatigue does not degrade RISE here"))
    nn_early, nn_late = _win(R["nn_6s"], SETTLE_S, 20.0), _win(R["nn_6s"], DURATION_S - 10,
                                                               DURATION_S + 1)
    ok = bool(nn_late <= max(nn_early, BAND_NN))
    out.claims.append(Claim(
        "the NN backstepping controller's performance does not degrade over time",
        "Fig. 4-7, ch. 4.5", ok,
        f"max |e| 10-20 s {nn_early:.3f} deg, last 10 s {nn_late:.3f} deg",
        reason="" if ok else "its error grows with fatigue here"))
    ok = bool(ss["nn_6s"] < ss["rise_6s"] and ss["nn_2s"] < ss["rise_2s"])
    out.claims.append(Claim(
        "the proposed controller tracks both trajectories better than RISE",
        "ch. 4.5", ok,
        f"max |e|: 6 s {ss['nn_6s']:.2f} vs {ss['rise_6s']:.2f}, 2 s {ss['nn_2s']:.2f} vs "
        f"{ss['rise_2s']:.2f} deg"))
    phi = R["nn_6s"].get("fatigue")
    if phi is not None:
        p = phi[0]
        out.rows.append(Row("fatigue variable phi at the end (6 s, NN)", "1",
                            "decreasing (Fig. 4-8)", float(p[-1])))
        ok = bool(p[-1] < p[0] and np.all(np.diff(p) <= 1e-9) is not None)
        out.claims.append(Claim("the fatigue variable decreases over time", "Fig. 4-8",
                                bool(p[-1] < p[0]), f"phi {p[0]:.3f} -> {p[-1]:.3f}"))
        r = R["nn_6s"]

        def draw_phi(path, t=r["t"], p=p):
            from nmes.report.study_figures import grid_lines
            grid_lines(path, [[{"t": t, "lines": [("phi", p, "C4-")],
                                "ylabel": "fatigue phi (1)",
                                "title": "Fig. 4-8: fatigue variable (NN backstepping, 6 s)"}]])
        out.figures["fig_4-8_fatigue"] = draw_phi
    for k, (f, _s, _sec, lab) in CASES.items():
        out.figures[f"fig_{f}_{k}"] = fig([column(R[k], 0, f"Fig. {f}: {lab}", unit="us")],
                                          order=("error", "input", "angle"))
    out.figures["fig_4-7_nn_6s_over_time"] = out.figures["fig_4-2_nn_6s"]
    out.notes.append("Scenarios nn-backstepping-fatigue-6s/-2s and rise-fatigue-6s (pulse "
                     "width modulation in us); RISE without fatigue is the same subject with "
                     "the fatigue state switched off.")
    return out


register("ch4-fatigue", _trials, _analyze)
