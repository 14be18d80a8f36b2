"""Ch. 5: the robot (Tables 5-1...5-3, Figs. 5-2...5-4) and the knee (Tables 5-4, 5-5,
Figs. 5-5...5-10)."""

from __future__ import annotations

import numpy as np

from nmes.experiments.studies import register
from nmes.experiments.studies.ch5_robot import DELAYS_MS, ROBUST_MS
from nmes.experiments.studies.ch5_robot import result_key as _key
from nmes.units import DEG_PER_RAD

from .base import Claim, Row, StudyOutput, Trial, claim_from_test, published, same_input_claim

ROBOT = "nmes.experiments.studies.ch5_robot:robot_family"
CTRLS = ("pid", "pid_comp", "pd", "pd_comp")
LABEL = {"pid": "PID", "pid_comp": "PID + CPTR", "pd": "PD", "pd_comp": "PD + CPTR"}

# The published tables [seed] (studies/published/*.csv), degrees. Table 5-1: delay_ms ->
# controller -> (link1, link2); Table 5-2: elementwise change of B (%) -> (link1, link2),
# PD + CPTR at 100 ms; Table 5-3: delay error (%) -> (PD+CPTR link1, link2, PID+CPTR link1,
# link2). The rows keep the printed order (the trials run in it).
T51_RMS: dict[int, dict[str, tuple[float, float]]] = {}
T51_PEAK: dict[int, dict[str, tuple[float, float]]] = {}
for _r in published("table_5_1"):
    _d, _k = _r["delay_ms"], _r["controller"]
    T51_RMS.setdefault(_d, {})[_k] = (_r["rms_link1_deg"], _r["rms_link2_deg"])
    T51_PEAK.setdefault(_d, {})[_k] = (_r["peak_link1_deg"], _r["peak_link2_deg"])
T52 = {r["b_change_pct"]: (r["rms_link1_deg"], r["rms_link2_deg"])
       for r in published("table_5_2")}
T53 = {r["delay_error_pct"]: (r["pd_comp_link1_deg"], r["pd_comp_link2_deg"],
                              r["pid_comp_link1_deg"], r["pid_comp_link2_deg"])
       for r in published("table_5_3")}


def _family_trial(family: str) -> Trial:
    """All robot runs of one controller family (Tables 5-1...5-3) in one trial."""
    kw = {"family": family, "delays_ms": list(DELAYS_MS), "assumed_pcts": list(T53),
          "b_changes_pct": list(T52) if family == "pd" else [], "series_at_ms": 50,
          "every": 10}
    return Trial(f"ch5/robot/{family}-family", ROBOT, kw)


def _robot_trials():
    return [_family_trial("pd"), _family_trial("pid")]


def _flat(results) -> dict:
    """Robot results by :func:`result_key`, from the family trials."""
    out = {}
    for r in results.values():
        out.update(r)
    return out


# ----------------------------------------------------------------------------- Table 5-1


def _t51_trials():
    return _robot_trials()


def _status_note(*recs):
    bad = [r["status"] for r in recs if r["status"] != "completed"]
    return f" [{'; '.join(bad)}]" if bad else ""


def _ratio(a, b) -> float:
    """Largest link ratio a / b of two RMS pairs (inf when either trial aborted)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.asarray(a, float) / np.asarray(b, float)
    return float(np.nanmax(np.where(np.isfinite(r), r, np.inf)))


def _t51_analyze(results):
    import pandas as pd

    results = _flat(results)
    out = StudyOutput()
    table = []
    get = {(k, d): results[_key(k, d)] for d in DELAYS_MS for k in CTRLS}
    for what, col, pub in (("RMS error", "rms_deg", T51_RMS),
                           ("peak |error|", "peak_deg", T51_PEAK)):
        for d in DELAYS_MS:
            for k in CTRLS:
                for j in (0, 1):
                    out.rows.append(Row(f"{what}, {LABEL[k]}, {d} ms, link {j + 1}", "deg",
                                        pub[d][k][j], float(get[(k, d)][col][j])))
    for d in DELAYS_MS:
        for k in CTRLS:
            r = get[(k, d)]
            trad = not k.endswith("_comp")
            table.append({"delay_ms": d, "controller": LABEL[k], "status": r["status"],
                          "gain_scale_link1": float(r["scale"][0]),
                          "gain_scale_link2": float(r["scale"][1]),
                          "prop_factor": float(r["scale"][2]),
                          "integ_factor": float(r["scale"][3]) if _is_pid(k) else np.nan,
                          "kp_scale": r["kp_scale"] if trad else np.nan,
                          "kd_scale": r["kd_scale"] if trad else np.nan,
                          "rms_link1_deg": float(r["rms_deg"][0]),
                          "rms_link2_deg": float(r["rms_deg"][1]),
                          "published_rms_link1_deg": T51_RMS[d][k][0],
                          "published_rms_link2_deg": T51_RMS[d][k][1],
                          "peak_link1_deg": float(r["peak_deg"][0]),
                          "peak_link2_deg": float(r["peak_deg"][1])})
    for d in (50, 100, 200):
        for base in ("pid", "pd"):
            a, b = get[(base + "_comp", d)], get[(base, d)]
            ok = bool(np.all(a["rms_deg"] < b["rms_deg"]))
            out.claims.append(Claim(
                f"{LABEL[base]} + compensator has lower RMS error than {LABEL[base]} on both "
                f"links at {d} ms", "Table 5-1", ok,
                f"RMS link 1: {a['rms_deg'][0]:.3f} vs {b['rms_deg'][0]:.3f} deg, link 2: "
                f"{a['rms_deg'][1]:.3f} vs {b['rms_deg'][1]:.3f} deg (traditional Kp x"
                f"{b['kp_scale']:g}, Kd x{b['kd_scale']:g}){_status_note(a, b)}",
                reason="" if ok else _why_not_better(a, b, d),
                trials=(_key(base + "_comp", d), _key(base, d))))
    small = [(d, base) for d in (1, 2, 5, 10) for base in ("pid", "pd")]
    ratio = max(_ratio(get[(b + "_comp", d)]["rms_deg"], get[(b, d)]["rms_deg"])
                for d, b in small)
    inv = max(_ratio(get[(b, d)]["rms_deg"], get[(b + "_comp", d)]["rms_deg"])
              for d, b in small)
    out.claims.append(Claim(
        "at small delays (1-10 ms) the compensated controllers perform comparably to the "
        "traditional ones: RMS error at most twice the traditional's on every link "
        "(published: at most 1.47 times)", "Table 5-1", bool(ratio < 2.0),
        f"largest ratio compensated / traditional = {ratio:.2f}; traditional / compensated "
        f"up to {inv:.2f} (published 5.74, PD at 10 ms, link 2)",
        reason="" if ratio < 2.0 else "the compensated controller is markedly worse at a "
        "small delay", trials=tuple(_key(k, d) for d, b in small for k in (b, b + "_comp"))))
    one = [get[(b, 1)] for b in ("pid", "pd")]
    same = all(r["kp_scale"] == r["kd_scale"] == 1.0 for r in one)
    out.claims.append(Claim(
        "at 1 ms the traditional controllers run with the compensated controllers' gains, "
        "not retuned, and complete", "ch. 5.4", bool(same),
        "traditional PID, PD at 1 ms: " + ", ".join(
            f"Kp x{r['kp_scale']:g}, Kd x{r['kd_scale']:g}, {r['status']}" for r in one),
        trials=(_key("pid", 1), _key("pd", 1))))
    out.tables["table_5_1"] = pd.DataFrame(table)
    _t51_figures(out, get)
    out.notes.append(GAIN_NOTE)
    return out


def _is_pid(k: str) -> bool:
    return k.startswith("pid")


def _why_not_better(comp, trad, d) -> str:
    """Why the compensated controller loses at delay d, from the settings tried there
    (``comp["grid"]``: four factors, completed, summed RMS, robustness 1 / 0 / NaN)."""
    g = comp["grid"]
    cost = float(np.sum(trad["rms_deg"]))
    beat = g[(g[:, 4] == 1) & (g[:, 5] < cost)]
    if d == ROBUST_MS and len(beat) and np.all(beat[:, 6] == 0):
        return (f"{len(beat)} of the {len(g)} compensated settings tried at {d} ms track "
                f"better than the traditional controller (best summed RMS "
                f"{beat[:, 5].min():.3f} vs {cost:.3f} deg), and every one of them aborts a "
                f"Table 5-2 / 5-3 trial; the best setting that completes all of them (gain "
                f"x{comp['scale'][0]:g}, x{comp['scale'][1]:g}, proportional x"
                f"{comp['scale'][2]:g}) is so low that the traditional controller with "
                f"the same gains completes at {d} ms and tracks better")
    return "the compensated controller is not better on every link with the protocol's gains"


GAIN_NOTE = (
    "Gains (ch. 5.4): at each delay the compensated controller is tuned in two passes over "
    "factors of the scenario gains, first the gain (overall scale 0.5-32 x link-2 "
    "multiplier 0.5-2), then at the best gain the proportional factor of alpha (0.25-4) "
    "and for the PID the integral factor of alpha2 (0.25-16); the completing setting with "
    "the lowest summed RMS error is kept; at 100 ms, the delay of Tables 5-2 and 5-3, it "
    "must also complete every trial of those tables, as all of the experiments' did. The "
    "traditional controller starts from the compensated gains of its delay; except at "
    "1 ms its Kp (with Ki) and Kd are lowered independently by 1, 1/4, ..., 1/256 and "
    "refined by factors of 2, and the completing setting with the lowest summed RMS "
    "error is kept. 20 s trials; a trial reaching a torque limit (240 / 20 N m) is "
    "aborted and counts as failed, never as a larger error.")


def _t51_figures(out, get):
    def fig53(path):
        from nmes.report.study_figures import grid_lines
        cells = []
        for j in (0, 1):
            row = []
            for base in ("pid", "pd"):
                a, b = get[(base + "_comp", 50)], get[(base, 50)]
                ea = (a["q_des"][:, j] - a["q"][:, j]) * DEG_PER_RAD
                eb = (b["q_des"][:, j] - b["q"][:, j]) * DEG_PER_RAD
                row.append({"t": a["t"], "lines": [(f"{LABEL[base]} + CPTR", ea, "C0-"),
                                                   (LABEL[base], eb, "C3-.")],
                            "ylabel": f"link {j + 1} error (deg)",
                            "title": f"Fig. 5-3: {LABEL[base]}, link {j + 1}, 50 ms"})
            cells.append(row)
        grid_lines(path, cells)

    def fig54(path):
        from nmes.report.study_figures import grid_lines
        cells = []
        for j in (0, 1):
            row = []
            for base in ("pid", "pd"):
                a = get[(base + "_comp", 50)]
                row.append({"t": a["t"], "lines": [("torque", a["u"][:, j], "C2-")],
                            "ylabel": f"link {j + 1} torque (N m)",
                            "title": f"Fig. 5-4: {LABEL[base]} + CPTR, link {j + 1}, 50 ms"})
            cells.append(row)
        grid_lines(path, cells)

    a = get[("pd_comp", 50)]

    def fig52(path):
        from nmes.report.study_figures import grid_lines
        cells = [[{"t": a["t"], "lines": [
            ("PD component", a["pd_part"][:, j], "k:"),
            ("delay-compensating term", a["comp_part"][:, j], "C1--"),
            ("net torque", a["pd_part"][:, j] + a["comp_part"][:, j], "C0-")],
            "ylabel": f"link {j + 1} torque (N m)",
            "title": f"Fig. 5-2: PD + CPTR components, link {j + 1}, 50 ms"} for j in (0, 1)]]
        grid_lines(path, cells)

    out.figures["fig_5-2_pd_comp_components_50ms"] = fig52
    out.figures["fig_5-3_errors_50ms"] = fig53
    out.figures["fig_5-4_torques_50ms"] = fig54
    pdp, cp = a["pd_part"], a["comp_part"]
    corr = [float(np.corrcoef(pdp[:, j], cp[:, j])[0, 1]) for j in (0, 1)]
    opp = [float(np.mean(np.sign(pdp[:, j]) != np.sign(cp[:, j]))) for j in (0, 1)]
    out.claims.append(Claim(
        "the delay-compensating term is opposite in sign to the PD component (Fig. 5-2)",
        "Fig. 5-2, ch. 5.4", bool(min(opp) > 0.5 and max(corr) < 0),
        f"correlation PD vs compensating term: link 1 {corr[0]:.2f}, link 2 {corr[1]:.2f}; "
        f"fraction of samples with opposite sign: {opp[0]:.2f}, {opp[1]:.2f}",
        reason="" if min(opp) > 0.5 else "not opposite in sign most of the time",
        trials=(_key("pd_comp", 50),)))


register("table-5-1", _t51_trials, _t51_analyze)

# ----------------------------------------------------------------------------- Table 5-2


def _t52_trials():
    return [_family_trial("pd")]  # B is PD + compensator's only


def _t52_analyze(results):
    import pandas as pd

    results = _flat(results)
    out = StudyOutput()
    key = {p: _key("pd_comp", 100, 0, p) for p in T52}
    rms = {p: results[key[p]]["rms_deg"] for p in T52}
    st = {p: results[key[p]]["status"] for p in T52}
    for p in T52:
        for j in (0, 1):
            out.rows.append(Row(f"RMS error, B {p:+d} %, link {j + 1}", "deg", T52[p][j],
                                float(rms[p][j])))
    out.tables["table_5_2"] = pd.DataFrame(
        [{"B_change_pct": p, "status": st[p], "rms_link1_deg": float(rms[p][0]),
          "rms_link2_deg": float(rms[p][1]), "published_rms_link1_deg": T52[p][0],
          "published_rms_link2_deg": T52[p][1]} for p in T52])
    done = [p for p in T52 if st[p] == "completed"]
    out.claims.append(Claim(
        "every trial of Table 5-2 completes (B varied by -75 ... +100 %)", "Table 5-2",
        len(done) == len(T52), f"{len(done)} of {len(T52)} completed"
        + "".join(f"; B {p:+d} %: {st[p]}" for p in T52 if st[p] != "completed"),
        trials=tuple(key.values())))
    r100 = rms[100] / rms[0]
    pub = np.array(T52[100]) / np.array(T52[0])
    ok = bool(np.all(r100 <= 1.25))
    best = min(done, key=lambda p: float(np.sum(rms[p])), default=0)
    out.claims.append(Claim(
        "no significant degradation when B over-approximates M^-1 by 100 % (RMS within 25 % "
        "of nominal on both links)", "Table 5-2, ch. 5.4", ok,
        f"RMS(+100 %) / RMS(0 %) = {r100[0]:.2f}, {r100[1]:.2f} (published {pub[0]:.2f}, "
        f"{pub[1]:.2f}); lowest summed RMS at B {best:+d} %",
        reason="" if ok else f"here the error grows steadily with B above M^-1 and is "
        f"lowest at B {best:+d} % (summed RMS " + ", ".join(
            f"{p:+d} %: {np.sum(rms[p]):.2f}" for p in sorted(done)) + " deg): with these "
        "gains a weaker predictor tracks better, so doubling it costs accuracy",
        trials=(key[0], key[100])))
    r75 = rms[-75] / rms[0]
    ok = bool(np.all(r75 > 1.0))
    out.claims.append(Claim(
        "underestimating B by 75 % increases the tracking error (both links)",
        "Table 5-2, ch. 5.4", ok, f"RMS(-75 %) / RMS(0 %) = {r75[0]:.2f}, {r75[1]:.2f} "
        f"(published {T52[-75][0] / T52[0][0]:.2f}, {T52[-75][1] / T52[0][1]:.2f})",
        reason="" if ok else "in this model a smaller B does not hurt on every link",
        trials=(key[0], key[-75])))
    return out


register("table-5-2", _t52_trials, _t52_analyze)

# ----------------------------------------------------------------------------- Table 5-3


def _t53_trials():
    return _robot_trials()


def _t53_analyze(results):
    import pandas as pd

    results = _flat(results)
    out = StudyOutput()
    key = {(k, p): _key(k, 100, p) for p in T53 for k in ("pd_comp", "pid_comp")}
    g = {kp: results[v] for kp, v in key.items()}
    rows = []
    for p in T53:
        for i, k in enumerate(("pd_comp", "pid_comp")):
            for j in (0, 1):
                out.rows.append(Row(f"RMS error, {LABEL[k]}, delay {p:+d} %, link {j + 1}",
                                    "deg", T53[p][2 * i + j], float(g[(k, p)]["rms_deg"][j])))
            rows.append({"delay_error_pct": p, "controller": LABEL[k],
                         "status": g[(k, p)]["status"],
                         "rms_link1_deg": float(g[(k, p)]["rms_deg"][0]),
                         "rms_link2_deg": float(g[(k, p)]["rms_deg"][1]),
                         "published_rms_link1_deg": T53[p][2 * i],
                         "published_rms_link2_deg": T53[p][2 * i + 1]})
    out.tables["table_5_3"] = pd.DataFrame(rows)
    bad = [(k, p) for (k, p) in key if g[(k, p)]["status"] != "completed"]
    out.claims.append(Claim(
        "every trial of Table 5-3 completes (assumed delay off by -90 ... +100 %; -100 % is "
        "the traditional controller of Table 5-1)", "Table 5-3", not bad,
        f"{len(key) - len(bad)} of {len(key)} completed" + "".join(
            f"; {LABEL[k]} {p:+d} %: {g[(k, p)]['status']}" for k, p in bad),
        trials=tuple(key.values())))
    base = g[("pd_comp", 0)]["rms_deg"]
    over = {p: _ratio(g[("pd_comp", p)]["rms_deg"], base) for p in (80, 90, 100)}
    pub = {p: max(T53[p][0] / T53[0][0], T53[p][1] / T53[0][1]) for p in over}
    ok = bool(all(o > 2.0 for o in over.values()))
    out.claims.append(Claim(
        "PD + compensator: the error increases significantly (more than doubles on a link) "
        "when the delay is overestimated by 80 % or more", "Table 5-3, ch. 5.4", ok,
        "largest link ratio RMS/RMS(0 %) at +80, +90, +100 %: "
        + ", ".join(f"{o:.2f}" for o in over.values()) + " (published "
        + ", ".join(f"{o:.2f}" for o in pub.values()) + ")",
        reason="" if ok else "the error grows with the overestimate but by much less than "
        "in the experiments: with gains low enough for every robustness trial to complete, "
        "the predictor's excess (B int over an extra 80-100 ms of commands) is a small "
        "correction of a slow loop",
        trials=tuple(key[("pd_comp", p)] for p in (0, 80, 90, 100))))
    worse = []
    for k in ("pd_comp", "pid_comp"):
        for p in (-50, -30, -20, -10, 10, 20, 30, 50):
            worse.append(float(np.max(g[(k, p)]["rms_deg"])))
    out.rows.append(Row("largest RMS error with delay uncertainty up to +-50 %", "deg",
                        2.513, max(worse)))
    steps = (0, 30, 50, 80, 100)
    mono = [float(np.max(g[("pd_comp", p)]["rms_deg"])) for p in steps]
    ok = bool(all(b >= a * 0.95 for a, b in zip(mono, mono[1:], strict=False)))
    out.claims.append(Claim(
        "PD + compensator: tracking degrades with increasing overestimation of the delay "
        "(0, +30, +50, +80, +100 %)", "Table 5-3, ch. 5.4", ok,
        "max-link RMS: " + ", ".join(f"{m:.3f}" for m in mono) + " deg (published "
        + ", ".join(f"{max(T53[p][:2]):.3f}" for p in steps) + ")",
        reason="" if ok else "not monotone in this model",
        trials=tuple(key[("pd_comp", p)] for p in steps)))
    if bad:
        out.notes.append("Trials aborted at a torque limit (failed, shown as infinite "
                         "error): " + ", ".join(f"{LABEL[k]} {p:+d} %" for k, p in bad))
    out.notes.append("The -100 % row is the traditional controller's Table 5-1 result at "
                     "100 ms (its retuned gains), as in the dissertation, whose -100 % row "
                     "repeats Table 5-1's traditional numbers.")
    return out


register("table-5-3", _t53_trials, _t53_analyze)

# ----------------------------------------------------------------------------- Table 5-4
KNEE5 = "nmes.experiments.studies.ch5_knee"
FREQS = (30, 40, 50, 60, 70, 80, 90, 100)
PWS = (100, 200, 300, 400, 500, 600, 700, 800, 900, 1000)
ADDED = (5, 10, 15, 20)
# Table 5-4 [seed]: (frequency Hz, pulse width us, added V) -> (tau1, tau2, tau3) s.
T54 = {(30, 100, 10): (0.069, 0.053, 0.073), (40, 100, 10): (0.076, 0.064, 0.077),
       (50, 100, 10): (0.073, 0.069, 0.075), (60, 100, 10): (0.062, 0.074, 0.06),
       (70, 100, 10): (0.064, 0.066, 0.051), (80, 100, 10): (0.062, 0.059, 0.077),
       (90, 100, 10): (0.062, 0.057, 0.048), (100, 100, 10): (0.055, 0.061, 0.059),
       (30, 200, 10): (0.065, 0.066, 0.094), (30, 300, 10): (0.07, 0.072, 0.079),
       (30, 400, 10): (0.065, 0.065, 0.09), (30, 500, 10): (0.058, 0.056, 0.071),
       (30, 600, 10): (0.05, 0.073, 0.064), (30, 700, 10): (0.065, 0.077, 0.058),
       (30, 800, 10): (0.065, 0.067, 0.061), (30, 900, 10): (0.071, 0.053, 0.055),
       (30, 1000, 10): (0.057, 0.083, 0.065), (30, 100, 5): (0.081, 0.061, 0.061),
       (30, 100, 15): (0.068, 0.079, 0.087), (30, 100, 20): (0.082, 0.084, 0.059)}


def impulse_sd_s() -> float:
    """Pooled within-setting SD of single impulses in Table 5-4 (s): the per-impulse
    variation of the virtual delay."""
    dev = [np.var(v, ddof=1) for v in T54.values()]
    return float(np.sqrt(np.mean(dev)))


def _t54_trials():
    return [Trial("ch5/emd", f"{KNEE5}:emd_trial", {"n_subjects": 10, "seed": 54})]


def _t54_delays(r):
    """Detected delays (s) per (setting) -> (subjects, 3 impulses), and the settings."""
    from nmes.plants.emd import EmdParams, mean_delay_s

    p = EmdParams()
    rng = np.random.default_rng(np.random.SeedSequence(5400))
    sd = impulse_sd_s()
    base = r["delay_30hz_s"]  # (S,) each leg's delay at 30 Hz
    settings = [(f, 100, 10) for f in FREQS] + [(30, w, 10) for w in PWS[1:]] + \
               [(30, 100, a) for a in ADDED if a != 10]
    out = {}
    ai = {a: i for i, a in enumerate(r["added_v"].astype(int))}
    for f, w, a in settings:
        emd = base + (mean_delay_s(p, f) - mean_delay_s(p, 30))
        jitter = rng.normal(0.0, sd, (base.size, 3))
        tm = r["t_mech_s"][:, ai[a]][:, None]
        out[(f, w, a)] = np.round(np.maximum(emd[:, None] + jitter, 0.0), 3) + tm
    return out


def _t54_analyze(res):
    import pandas as pd

    from nmes.analysis.stats import one_way_anova, tukey_hsd, tukey_pair

    out = StudyOutput()
    r = res["ch5/emd"]
    d = _t54_delays(r)
    avg = {k: v.mean(axis=1) for k, v in d.items()}  # per-subject averages of 3 impulses
    for k, pub in T54.items():
        out.rows.append(Row(f"subject {r['labels'][0]}: avg delay at {k[0]} Hz, {k[1]} us, "
                            f"threshold + {k[2]} V", "s", round(float(np.mean(pub)), 3),
                            float(avg[k][0])))
    fg = {f"{f} Hz": avg[(f, 100, 10)] for f in FREQS}
    pg = {f"{w} us": avg[(30, w, 10)] for w in PWS}
    vg = {f"+{a} V": avg[(30, 100, a)] for a in ADDED}
    out.rows += [Row("mean delay at 30 Hz (10 subjects)", "s", 0.076, float(np.mean(fg["30 Hz"]))),
                 Row("mean delay at 100 Hz (10 subjects)", "s", 0.051,
                     float(np.mean(fg["100 Hz"])))]
    af, ap, av = one_way_anova(fg), one_way_anova(pg), one_way_anova(vg)
    out.rows += [Row("ANOVA p, frequency", "1", 1.50372e-10, af.p_value),
                 Row("ANOVA p, pulse width", "1", 0.6870, ap.p_value),
                 Row("ANOVA p, voltage", "1", 0.072, av.p_value)]
    out.claims.append(claim_from_test("the delay differs across stimulation frequencies",
                                      "ch. 5.5.1, Fig. 5-6", af, want_significant=True))
    tk = tukey_pair(tukey_hsd(fg), "30 Hz", "100 Hz")
    ok = bool(tk["mean_diff"] > 0 and tk["p_value"] < 0.05)
    out.claims.append(Claim("the delay is longer at 30 Hz than at 100 Hz (Tukey)",
                            "ch. 5.5.1, Fig. 5-6", ok,
                            f"Tukey HSD: 30 - 100 Hz = {1000 * tk['mean_diff']:.1f} ms, "
                            f"p = {tk['p_value']:.3g}", tk["p_value"]))
    out.claims.append(claim_from_test(
        "pulse width has no significant effect on the delay", "ch. 5.5.1, Fig. 5-8", ap,
        want_significant=False))
    out.claims.append(claim_from_test(
        "voltage has no significant effect on the delay", "ch. 5.5.1, Fig. 5-7", av,
        want_significant=False,
        reason="a stronger impulse moves the leg sooner: the detection time falls with "
               "voltage in the model"))
    rows = []
    for (f, w, a), v in d.items():
        for s, lab in enumerate(r["labels"]):
            rows.append({"subject": lab, "frequency_hz": f, "pulse_width_us": w,
                         "added_v": a, "tau1_s": v[s, 0], "tau2_s": v[s, 1], "tau3_s": v[s, 2],
                         "avg_tau_s": v[s].mean()})
    out.tables["table_5_4_all_subjects"] = pd.DataFrame(rows)
    out.tables["thresholds"] = pd.DataFrame({"subject": r["labels"],
                                             "threshold_v": r["threshold_v"],
                                             "delay_30hz_s": r["delay_30hz_s"]})
    from nmes.report.study_figures import bars, grid_lines

    def mk(groups, xlabel, fname, title, pub):
        def draw(path):
            bars(path, list(groups), [1000 * np.mean(v) for v in groups.values()],
                 [1000 * np.std(v, ddof=1) for v in groups.values()], xlabel=xlabel,
                 ylabel="delay (ms)", title=title, published=pub)
        out.figures[fname] = draw

    mk(fg, "frequency", "fig_5-6_delay_vs_frequency",
       "Fig. 5-6: delay across frequencies (10 subjects)",
       [76.0] + [np.nan] * 6 + [51.0])
    mk(vg, "added voltage", "fig_5-7_delay_vs_voltage",
       "Fig. 5-7: delay across voltages (10 subjects)", None)
    mk(pg, "pulse width", "fig_5-8_delay_vs_pulse_width",
       "Fig. 5-8: delay across pulse widths (10 subjects)", None)
    d0 = float(r["delay_30hz_s"][0])
    t = r["fig_t"] - 0.5
    n = int(round(d0 / (t[1] - t[0])))
    q = np.concatenate([np.full(n, r["fig_q"][0]), r["fig_q"][:-n or None]]) * DEG_PER_RAD
    sel = (t >= -0.05) & (t <= 0.3)

    def fig55(path):
        grid_lines(path, [[{"t": t[sel], "lines": [
            ("stimulation on", np.where(t[sel] >= 0, 1.0, 0.0) * 2 + q[sel].min(), "k--"),
            ("leg angle", q[sel], "C0-")], "ylabel": "angle (deg)",
            "title": f"Fig. 5-5: impulse at threshold + 10 V, delay {1000 * d0:.0f} ms"}]])
    out.figures["fig_5-5_typical_delay"] = fig55
    out.notes.append("Detected delay = the leg's electromechanical delay (population, shifted "
                     "with frequency by nmes.plants.emd) + a per-impulse variation with the "
                     f"pooled within-setting SD of Table 5-4 ({1000 * impulse_sd_s():.1f} ms) "
                     "+ the simulated time to the first encoder count. The frequency effect "
                     "is built into the delay model (fitted to ch. 5.5.1's means); pulse width "
                     "does not enter the muscle model, so no effect can appear.")
    return out


register("table-5-4", _t54_trials, _t54_analyze)

# ----------------------------------------------------------------------------- Table 5-5
T55 = [("A", (4.48, 5.26), (31.49, 33.18), (11.84, 11.51), (42.95, 42.02)),
       ("A", (7.63, 3.52), (29.30, 32.26), (20.41, 9.04), (50, 44.38)),
       ("B", (8.48, 6.35), (20.93, 22.93), (25.78, 9.611), (45.1, 27.43)),
       ("B", (6.54, 5.96), (24.72, 22.65), (10.79, 10.72), (31.28, 26.51)),
       ("C", (3.11, 2.85), (25.58, 26.17), (12.84, 5.68), (43.68, 38.8)),
       ("C", (5.91, 2.61), (23.65, 27.60), (16.66, 5.6), (49.33, 36.7))]
T55_MEAN = {"rms_error_deg": (6.03, 4.43, 0.003), "rms_input": (25.95, 27.47, 0.095),
            "max_steady_state_error_deg": (16.37, 8.69, 0.008),
            "max_abs_input": (43.72, 35.97, 0.040)}
T55_LABEL = {"rms_error_deg": ("RMS error", "deg"), "rms_input": ("RMS voltage", "V"),
             "max_steady_state_error_deg": ("max SSE", "deg"),
             "max_abs_input": ("max voltage", "V")}
N_TRIALS_55 = 4  # "two to four trials for each controller" [seed: at most four]


def paired_power(d, n: int, alpha: float = 0.05) -> float:
    """Power of the paired one-tailed t-test (H1: mean < 0) at standardised effect
    d = mean(diff) / sd(diff) with n pairs: P(T < t_alpha), T ~ noncentral t(n - 1,
    d sqrt(n))."""
    from scipy import stats as st

    if not np.isfinite(d):
        return 1.0 if d < 0 else 0.0
    df = n - 1
    return float(st.nct.cdf(st.t.ppf(alpha, df), df, d * np.sqrt(n)))


def n_for_power(d, power: float = 0.8, n_max: int = 1000) -> int | None:
    """The fewest pairs giving ``power`` at effect d (None: more than n_max or d >= 0)."""
    if not d < 0:
        return None
    return next((n for n in range(2, n_max + 1) if paired_power(d, n) >= power), None)


def _effect(new, old) -> float:
    diff = np.asarray(new, float) - np.asarray(old, float)
    sd = float(np.std(diff, ddof=1))
    return float(np.mean(diff) / sd) if sd > 0 else float(-np.inf * np.sign(-np.mean(diff)))


def _published_55(k: str) -> tuple[np.ndarray, np.ndarray]:
    """Per-subject means of the best two (PD, PD + CTR) of Table 5-5 for one measure."""
    col = {"rms_error_deg": 1, "rms_input": 2, "max_steady_state_error_deg": 3,
           "max_abs_input": 4}[k]
    subj = sorted({r[0] for r in T55})
    pd_ = np.array([np.mean([r[col][0] for r in T55 if r[0] == s]) for s in subj])
    pc = np.array([np.mean([r[col][1] for r in T55 if r[0] == s]) for s in subj])
    return pd_, pc


def power_note(pc, pd_, k: str) -> str:
    """Power of the one-tailed test beside a verdict, ours and the published data's."""
    n = len(pc)
    d = _effect(pc, pd_)
    need = n_for_power(d)
    ppd, ppc = _published_55(k)
    dp = _effect(ppc, ppd)
    return (f"power at n = {n}: {paired_power(d, n):.2f} (effect d = {d:.2f}; 80 % power "
            f"needs n = {need if need else '> 1000 or no effect in that direction'}); "
            f"published data, also n = {len(ppc)} subjects: d = {dp:.2f}, power "
            f"{paired_power(dp, len(ppc)):.2f}")


def _t55_trials():
    return [Trial(f"ch5/t55/{ctrl}/s{s}", f"{KNEE5}:pd_knee_trial",
                  {"scenario_name": scen, "subject": s, "seed": 550 + 10 * s + i,
                   "n_trials": N_TRIALS_55, "cohort_seed": 55})
            for s in range(3)
            for i, (ctrl, scen) in enumerate((("pd", "knee-pd-2s"),
                                              ("pdc", "knee-pd-comp-2s")))]


def _t55_analyze(res):
    import pandas as pd

    from nmes.analysis.stats import paired_t

    out = StudyOutput()
    best = {}
    rows = []
    for s in range(3):
        for ctrl in ("pd", "pdc"):
            r = res[f"ch5/t55/{ctrl}/s{s}"]
            ms = sorted(r["metrics"], key=lambda m: m["rms_error_deg"])[:2]  # best two
            best[(ctrl, s)] = ms
            for j, m in enumerate(ms):
                rows.append({"subject": r["label"], "controller": ctrl, "rank": j + 1,
                             "delay_s": r["delay_s"],
                             **{k: m[k] for k in T55_MEAN}})
    for k, (pub_pd, pub_c, pub_p) in T55_MEAN.items():
        lab, unit = T55_LABEL[k]
        pd_ = np.array([np.mean([m[k] for m in best[("pd", s)]]) for s in range(3)])
        pc = np.array([np.mean([m[k] for m in best[("pdc", s)]]) for s in range(3)])
        out.rows += [Row(f"{lab}, PD: mean of best two, 3 subjects", unit, pub_pd,
                         float(pd_.mean())),
                     Row(f"{lab}, PD + CTR: mean", unit, pub_c, float(pc.mean()))]
        if k == "rms_input":
            t = paired_t(pc, pd_, alternative="less")
            out.rows.append(Row(f"{lab}: p (one-tailed, PD + CTR < PD)", "1", pub_p,
                                t.p_value))
            out.claims.append(same_input_claim(
                "RMS voltages of PD and PD + compensator do not differ significantly",
                "Table 5-5", pc, pd_, unit="V",
                reason="PD + compensator uses significantly less voltage here"))
        else:
            t = paired_t(pc, pd_, alternative="less")
            out.rows.append(Row(f"{lab}: p (one-tailed, PD + CTR < PD)", "1", pub_p,
                                t.p_value))
            note = power_note(pc, pd_, k)
            out.claims.append(claim_from_test(
                f"PD + compensator gives a lower {lab} than PD", "Table 5-5, ch. 5.5.2", t,
                want_significant=True,
                detail=f"mean {pc.mean():.2f} vs {pd_.mean():.2f} {unit}; {note}",
                reason="not significant with three subjects; the published subject count "
                       "is also three, so matching it cannot change the verdict (see the "
                       "power and the n it would need)"))
    out.tables["table_5_5_best_two"] = pd.DataFrame(rows)
    from nmes.experiments.studies.ch3 import column, fig

    rc, rp = res["ch5/t55/pdc/s2"], res["ch5/t55/pd/s2"]
    out.figures["fig_5-9_pd_comp"] = fig([column(rc, 0, f"Fig. 5-9: PD + compensator, "
                                                 f"{rc['label']}")])
    out.figures["fig_5-10_pd"] = fig([column(rp, 0, f"Fig. 5-10: PD, {rp['label']}")])
    out.notes.append("Each virtual subject's delay is the population's value for the leg; "
                     "the compensator assumes that measured value. Four trials per "
                     "controller, the best two (lowest RMS error) kept; statistics on the "
                     "per-subject averages of the best two, as ch. 5.5.2.")
    return out


register("table-5-5", _t55_trials, _t55_analyze)
