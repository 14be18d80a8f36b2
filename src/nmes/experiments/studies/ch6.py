"""Ch. 6.5: RISE + DCAL on the state-delayed example (6-43), tau = 3 s and 10 s
(Figs. 6-1...6-6: tracking error, control input, parameter estimates)."""

from __future__ import annotations

import numpy as np

from nmes.experiments.studies import register
from nmes.experiments.studies.base import Claim, Row, StudyOutput, Trial

TRIAL = "nmes.experiments.studies.ch6:dcal_trial"
BAND_RAD = 0.003  # steady-state error band of ch. 6.5 [seed]
SETTLE_S = 10.0  # start of the "steady state" (the dissertation does not say) [guess]
CASES = (("tau3", "dcal-tau3", 3.0, ("6-1", "6-2", "6-3")),
         ("tau10", "dcal-tau10", 10.0, ("6-4", "6-5", "6-6")))
COARSE_DT_S = 0.02  # s, a coarse fixed step (control period = RK4 step) [guess]

# Why our steady-state error is 50-100x inside the published +-0.003 rad (measured with
# the scenario dcal-tau3, 40 s, max |e| for t >= 10 s; docs/experiments.md): the initial
# state (x0 = (0, 0): 3.3e-5 rad; on the trajectory, (0, 0.75): 5.5e-5; (+-1, 0): 2.6e-5,
# 3.5e-5), the history before t = 0 (constant x0: 3.3e-5; x_d(t): 4.6e-5; (1, 0):
# 6.1e-5) and tau = 10 s (3.2e-5 with x_d history) all leave it at a few 1e-5. The step
# does not: 1 ms 3.3e-5, 10 ms 7.4e-4, 20 ms 1.7e-3, 50 ms 4.7e-3 rad. The sgn term of
# (6-14) chatters with an amplitude that grows with the sample period, so the published
# band corresponds to a fixed step of a few tens of ms (not stated in ch. 6.5).
WHY_NOTE = (
    "Why the simulated steady-state error (a few 1e-5 rad at a 1 ms step) is 50-100x "
    "inside the published +-0.003 rad: neither the initial state, nor the history before "
    "t = 0, nor the delay changes it by more than 2x; the step does: 1 ms 3.3e-5, 10 ms "
    "7.4e-4, 20 ms 1.7e-3, 50 ms 4.7e-3 rad (tau = 3 s). The sgn term of (6-14) chatters "
    "with an amplitude that grows with the sample period, so the published band fits a "
    "fixed step of a few tens of ms; ch. 6.5 does not state its step. The row 'max |e| "
    "after 10 s with a 20 ms step' reruns tau = 3 s at that step.")


def _trials():
    out = [Trial(f"ch6/{key}", TRIAL, {"scenario_name": scen, "every": 20})
           for key, scen, _, _ in CASES]
    coarse = {"sim": {"dt_s": COARSE_DT_S, "integration_step_s": COARSE_DT_S}}
    out.append(Trial("ch6/tau3-coarse-step", TRIAL, {"scenario_name": "dcal-tau3",
                                                     "every": 1, "sections": coarse}))
    return out


def dcal_trial(*, scenario_name: str, every: int = 20, settle_s: float = SETTLE_S,
               keep_states: bool = False, sections: dict | None = None) -> dict:
    """Run the scenario, then replay its controller on the logged (ideal) measurements
    to recover the parameter estimates theta1^, theta2^ over time (Figs. 6-3, 6-6): the
    controller is a pure function of its inputs, so the replay is exact."""
    from nmes.controllers.base import Measurement
    from nmes.experiments.registry import build
    from nmes.experiments.studies.trials import scenario, series

    built = build(scenario(scenario_name, sections), batch=1, seed=0)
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
            f"max |e(t)| for t >= {SETTLE_S:g} s = {emax:.2e} rad (at a 1 ms step; see the "
            "notes for why it is far inside the band)",
            reason="" if emax <= BAND_RAD else "error band exceeded in simulation",
            trials=(f"ch6/{key}",)))
        out.claims.append(Claim(
            f"control input bounded, tau = {tau:g} s", f"ch. 6.5, Fig. {figs[1]}",
            bool(done and np.all(np.isfinite(u))),
            f"max |u| = {np.max(np.abs(u)):.3g} over {t[-1]:.0f} s, trial {r['status'][0]}",
            trials=(f"ch6/{key}",)))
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
    rc = results["ch6/tau3-coarse-step"]
    ec = rc["q"][0, :, 0] - rc["q_des"][:, 0]
    emax_c = float(np.max(np.abs(ec[rc["t"] >= SETTLE_S])))
    out.rows.append(Row(f"tau = 3 s: max |e| after {SETTLE_S:g} s with a "
                        f"{1000 * COARSE_DT_S:g} ms step", "rad", BAND_RAD, emax_c))
    out.tables["ch6_summary"] = pd.DataFrame(table)
    out.notes.append(f"Steady state taken as t >= {SETTLE_S:g} s (not stated in ch. 6.5).")
    out.notes.append(WHY_NOTE)
    return out


register("ch6-state-delay", _trials, _analyze)
