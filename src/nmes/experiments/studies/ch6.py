"""Ch. 6.5: RISE + DCAL on the state-delayed example (6-43), tau = 3 s and 10 s
(Figs. 6-1...6-6: tracking error, control input, parameter estimates)."""

from __future__ import annotations

import numpy as np

from nmes.experiments.studies import register
from nmes.experiments.studies.base import Claim, Row, Study, StudyOutput, Trial

TRIAL = "nmes.experiments.studies.ch6:dcal_trial"
BAND_RAD = 0.003  # steady-state error band of ch. 6.5 [seed]
SETTLE_S = 10.0  # start of the "steady state" (the dissertation does not say) [guess]
CASES = (("tau3", "dcal-tau3", 3.0, ("6-1", "6-2", "6-3")),
         ("tau10", "dcal-tau10", 10.0, ("6-4", "6-5", "6-6")))


def _trials():
    return [Trial(f"ch6/{key}", TRIAL, {"scenario_name": scen, "every": 20})
            for key, scen, _, _ in CASES]


def dcal_trial(*, scenario_name: str, every: int = 20, settle_s: float = SETTLE_S,
               keep_states: bool = False) -> dict:
    """Run the scenario, then replay its controller on the logged (ideal) measurements
    to recover the parameter estimates theta1^, theta2^ over time (Figs. 6-3, 6-6): the
    controller is a pure function of its inputs, so the replay is exact."""
    from nmes.controllers.base import Measurement
    from nmes.experiments.registry import build
    from nmes.experiments.studies.trials import scenario, series

    built = build(scenario(scenario_name), batch=1, seed=0)
    res = built.simulate()
    ctrl = built.controller
    T = res.t.size
    nan = np.full((1, 1), np.nan)
    y0 = Measurement(res.q[:, 0, :], res.dq[:, 0, :], nan)
    st = ctrl.init(1, 0.0, y0, res.q_des[0])
    theta = np.empty((T, 3))
    for k in range(int(res.end_index[0])):
        y = Measurement(res.q[:, k, :], res.dq[:, k, :], nan)
        _, st = ctrl.step(st, k * built.dt, built.dt, y, res.q_des[k])
        theta[k] = np.concatenate([st.theta1[0], st.theta2[0]])
    theta[int(res.end_index[0]):] = np.nan
    out = {"status": list(res.status), **series(res, every)}
    out["theta"] = theta[:: max(1, every)]
    return out


def _analyze(results):
    out = StudyOutput()
    import pandas as pd

    table = []
    for key, _scen, tau, figs in CASES:
        r = results[f"ch6/{key}"]
        t = r["t"]
        e = r["q"][0, :, 0] - r["q_des"][:, 0]  # ch. 6 sign: e1 = y - y_d (6-2)
        ss = t >= SETTLE_S
        emax = float(np.max(np.abs(e[ss])))
        u = r["u"][0, :, 0]
        done = r["status"][0] == "completed"
        out.rows += [
            Row(f"tau = {tau:g} s: max |e| after {SETTLE_S:g} s", "rad", BAND_RAD, emax),
            Row(f"tau = {tau:g} s: max |u|", "1", "bounded (Figs. 6-2, 6-5)",
                float(np.max(np.abs(u)))),
        ]
        out.claims.append(Claim(
            f"steady-state error within +-0.003 rad, tau = {tau:g} s",
            f"ch. 6.5, Fig. {figs[0]}", bool(done and emax <= BAND_RAD),
            f"max |e(t)| for t >= {SETTLE_S:g} s = {emax:.2e} rad",
            reason="" if emax <= BAND_RAD else "error band exceeded in simulation"))
        out.claims.append(Claim(
            f"control input bounded, tau = {tau:g} s", f"ch. 6.5, Fig. {figs[1]}",
            bool(done and np.all(np.isfinite(u))),
            f"max |u| = {np.max(np.abs(u)):.3g} over {t[-1]:.0f} s, trial {r['status'][0]}"))
        table.append({"tau_s": tau, "max_abs_error_ss_rad": emax,
                      "rms_error_rad": float(np.sqrt(np.mean(e**2))),
                      "max_abs_input": float(np.max(np.abs(u)))})

        def draw_err(path, t=t, e=e, tau=tau, f=figs[0]):
            from nmes.report.study_figures import grid_lines
            grid_lines(path, [[{"t": t, "lines": [("e", e, "C3-")], "ylabel": "error (rad)",
                                "title": f"Fig. {f}: tracking error, tau = {tau:g} s"}]])

        def draw_u(path, t=t, u=u, tau=tau, f=figs[1]):
            from nmes.report.study_figures import grid_lines
            grid_lines(path, [[{"t": t, "lines": [("u", u, "C2-")], "ylabel": "input u (1)",
                                "title": f"Fig. {f}: control input, tau = {tau:g} s"}]])

        out.figures[f"fig_{figs[0]}_error_tau{tau:g}"] = draw_err
        out.figures[f"fig_{figs[1]}_input_tau{tau:g}"] = draw_u
        th = r.get("theta")
        if th is not None:
            def draw_th(path, t=t, th=th, tau=tau, f=figs[2]):
                from nmes.report.study_figures import grid_lines
                grid_lines(path, [[{"t": t, "lines": [
                    ("theta1^", th[:, 0], "k--"), ("theta2^(1)", th[:, 1], "C0-"),
                    ("theta2^(2)", th[:, 2], "C1-.")], "ylabel": "estimate",
                    "title": f"Fig. {f}: parameter estimates, tau = {tau:g} s"}]])
            out.figures[f"fig_{figs[2]}_estimates_tau{tau:g}"] = draw_th
    e3 = results["ch6/tau3"]
    e10 = results["ch6/tau10"]
    d = float(np.max(np.abs(e3["q"][0, :, 0] - e10["q"][0, :, 0])))
    out.rows.append(Row("max |y(tau = 3 s) - y(tau = 10 s)|", "rad", "little variation", d))
    out.tables["ch6_summary"] = pd.DataFrame(table)
    out.notes.append(f"Steady state taken as t >= {SETTLE_S:g} s (not stated in ch. 6.5).")
    return out


register(Study(
    name="ch6-state-delay", mirrors="Figs. 6-1 to 6-6", chapter=6,
    title="RISE + DCAL with an unknown state delay, tau = 3 s and 10 s",
    trials=_trials, analyze=_analyze,
    description="The example plant (6-43) with the printed gains; the controller does not "
                "know the delay. Error, input and parameter estimates for both delays."))
