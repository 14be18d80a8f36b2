"""Ch. 3: RISE (3.3.2: Tables 3-1...3-3, Figs. 3-1...3-6) and NN+RISE (3.4.4: Tables
3-4...3-7, Figs. 3-7...3-11) on virtual legs."""

from __future__ import annotations

import dataclasses

import numpy as np

from nmes.analysis.stats import mean_sd, paired_t
from nmes.experiments.studies import register
from nmes.units import DEG_PER_RAD

from .base import Claim, Row, StudyOutput, Trial, claim_from_test, same_input_claim

KNEE = "nmes.experiments.studies.trials:knee_trial"
# The name the project's units module uses (DESIGN.md).

# Trial conditions of every ch. 3 trial (defaults defensible from the dissertation): the
# optical encoder's quantisation only (ch. 3.3.2.1: no noise model is given), and no
# disturbance torque (the subjects were healthy and told to relax; a tau_d of the
# population's 0.3 N m would need beta = 14-73 V/s by (3-20), the controller uses 5).
TRIAL = {"sensor": {"kind": "encoder", "noise_deg": 0.0}, "disturbance": {"kind": "none"}}
# Two independent trial-variation factors, each with rows of its own (not from the
# dissertation): encoder angle noise alone, and a spasticity-like disturbance alone
# (the rms_nm of the rise-trial-15s scenario, scaled per leg by the population).
FACTORS = {
    "encoder noise 0.05 deg": {"sensor": {"kind": "encoder", "noise_deg": 0.05},
                               "disturbance": {"kind": "none"}},
    "disturbance 0.5 N m": {"sensor": {"kind": "encoder", "noise_deg": 0.0},
                            "disturbance": {"kind": "spasticity", "rms_nm": 0.5}},
}
NN_SCENARIO = "nn-rise-dual-period"


def nn_rise_gains() -> dict:
    """NN+RISE (3-54)...(3-58) gains: the one place is the nn-rise-dual-period scenario
    (its feedback gains are rise-dual-period's; Gamma1, Gamma2 chosen there)."""
    from nmes.experiments.registry import load_raw

    return dict(load_raw(NN_SCENARIO)["controller"])


NNR = nn_rise_gains()
STIM_400 = {"stimulation": {"pulse_width_us": 400.0}}


def knee(key, scenario_name, *, cohort, seed, sections=None, settle_s=None, every=10,
         trial=0, pre_trial=False, factor=None, charge_gain=None):
    secs = {**TRIAL, **(FACTORS[factor] if factor else {}), **(sections or {})}
    kw = {"scenario_name": scenario_name, "sections": secs, "cohort": cohort, "seed": seed,
          "settle_s": settle_s, "every": every, "trial": trial, "pre_trial": pre_trial}
    if charge_gain is not None:
        kw["charge_gain"] = charge_gain
    return Trial(key, KNEE, kw)


def ci(x) -> str:
    """Mean with its 95 % t-interval over the legs (the sampling interval of the mean of
    a sample of this size), as text."""
    from scipy import stats

    x = np.asarray(x, dtype=float)
    m = float(np.mean(x))
    if x.size < 2:
        return f"{m:.2f}"
    h = float(stats.t.ppf(0.975, x.size - 1) * np.std(x, ddof=1) / np.sqrt(x.size))
    return f"{m:.2f} [{m - h:.2f}, {m + h:.2f}]"


def oscillation_note(res) -> str:
    """How many legs show a sustained error oscillation (analysis.metrics.oscillation)."""
    ms = res["metrics"]
    osc = [m for m in ms if m.get("oscillating")]
    if not osc:
        return f"no leg oscillates (largest error oscillation " \
               f"{max(m['oscillation_amplitude_deg'] for m in ms):.2f} deg)"
    hz = np.median([m["oscillation_hz"] for m in osc])
    amp = max(m["oscillation_amplitude_deg"] for m in osc)
    return f"{len(osc)} of {len(ms)} legs oscillate ({hz:.1f} Hz, up to {amp:.1f} deg)"


def metric(res, name) -> np.ndarray:
    return np.array([m[name] for m in res["metrics"]], dtype=float)


def column(res, leg: int, title: str, *, unit="V") -> dict:
    return {"t": res["t"], "q_des": res["q_des"][:, 0] * DEG_PER_RAD,
            "q": res["q"][leg, :, 0] * DEG_PER_RAD, "u": res["u"][leg, :, 0], "unit": unit,
            "title": title}


def fig(columns, order=("angle", "error", "input"), suptitle=""):
    def draw(path):
        from nmes.report.study_figures import panels
        panels(path, columns, order=order, suptitle=suptitle)
    return draw


def _frame(labels, cols: dict):
    import pandas as pd
    return pd.DataFrame({"leg": list(labels), **{k: np.asarray(v) for k, v in cols.items()}})


# ----------------------------------------------------------------------------- Table 3-1
T31 = (4.35, 4.28, 4.26, 4.29)  # RMS error per trial, deg [seed]
T31_SD = 0.039  # deg, SD across the four trials [seed]
C31 = {"n_subjects": 1, "seed": 31, "legs": "left"}
T31_VARIANTS = {"": None, **{f" ({k})": k for k in FACTORS}}


def _t31_trials():
    return [knee(f"ch3/t31{('/' + f) if f else ''}/trial{i}", "rise-trial-15s", cohort=C31,
                 seed=310 + i, trial=i, factor=f)
            for f in T31_VARIANTS.values() for i in range(1, 5)]


def _t31_rms(res, f):
    return np.array([res[f"ch3/t31{('/' + f) if f else ''}/trial{i}"]["metrics"][0]
                     ["rms_error_deg"] for i in range(1, 5)])


def _t31_analyze(res):
    out = StudyOutput()
    rms = _t31_rms(res, None)
    for i in range(4):
        out.rows.append(Row(f"RMS error, trial {i + 1}", "deg", T31[i], float(rms[i])))
    m, sd = mean_sd(rms)
    out.rows.append(Row("mean of the four trials [95 % interval]", "deg", 4.295, ci(rms)))
    out.rows.append(Row("SD across the four trials", "deg", T31_SD, sd))
    spreads = {}
    for lab, f in T31_VARIANTS.items():
        if f is None:
            continue
        x = _t31_rms(res, f)
        spreads[f] = float(np.std(x, ddof=1))
        out.rows.append(Row(f"SD across the four trials{lab}", "deg", T31_SD, spreads[f]))
    slope = float(np.polyfit(np.arange(4), rms, 1)[0])
    # Judged on the published sample (one leg, four trials): the spread within twice the
    # published SD and no trend larger than that SD per trial.
    ok = bool(sd <= 2 * T31_SD and abs(slope) <= T31_SD)
    fac = "; ".join(f"with {k} alone: SD {v:.3f} deg" for k, v in spreads.items())
    out.claims.append(Claim(
        "RMS errors of four successive trials are relatively equal (no trajectory learning)",
        "Table 3-1", ok,
        f"SD {sd:.3f} deg (published {T31_SD}; criterion <= {2 * T31_SD:.3f}), trend "
        f"{(slope if abs(slope) >= 5e-4 else 0.0):+.3f} deg/trial; {fac}",  # no "-0.000"
        reason=("a virtual leg cannot learn and, with the encoder's quantisation as the only "
                "trial condition, its trials repeat: the claim holds by construction here; "
                "the factor rows show how much spread each source of trial variation adds "
                "(the published 0.039 deg bounds them)") if ok else
        "the trial conditions vary the error more than the published trials did"))
    out.tables["table_3_1"] = _frame([f"trial {i}" for i in range(1, 5)],
                                     {"rms_error_deg": rms,
                                      **{f"rms_error_deg_{k.split()[0]}": _t31_rms(res, k)
                                         for k in FACTORS}})
    out.notes.append("Judged on the published sample (one leg, four trials). Held-out "
                     "prediction: nothing was tuned on Table 3-1. The trials differ only by "
                     "the factor drawn from each trial's seed (encoder noise, or the leg's "
                     "spasticity-like disturbance of that trial); with neither they repeat.")
    return out


register("table-3-1", _t31_trials, _t31_analyze)

# ----------------------------------------------------------------------------- Table 3-2
T32 = {"A left": (2.89, 7.55), "A right": (2.36, 7.14), "B left": (2.00, 5.40),
       "B right": (2.35, 6.99), "C left": (2.07, 4.25), "C right": (2.94, 4.51),
       "D left": (3.47, 7.30), "D right": (2.89, 6.94), "E left": (3.11, 6.80),
       "E right": (3.45, 6.30)}
C32 = {"n_subjects": 5, "seed": 32, "legs": "both"}
# The calibration population (docs/population.md): 40 subjects, 80 legs. Table 3-2's mean
# and SD of the RMS error are the calibration targets [calibrated: Table 3-2].
C32_POP = {"n_subjects": 40, "seed": 3200, "legs": "both"}
N_BOOT = 2000


def _t32_trials():
    return [knee("ch3/t32/rise", "rise-dual-period", cohort=C32, seed=320),
            knee("ch3/t32/population", "rise-dual-period", cohort=C32_POP, seed=3201,
                 every=50)]


def sample_interval(x, n_subjects: int, stat, *, seed: int = 0) -> tuple[float, float]:
    """95 % interval of ``stat`` over samples of ``n_subjects`` subjects (both legs each,
    legs in pairs as in ``x``) drawn with replacement from the population's subjects."""
    x = np.asarray(x, dtype=float).reshape(-1, 2)
    rng = np.random.default_rng(seed)
    vals = [stat(x[rng.integers(0, x.shape[0], n_subjects)].ravel()) for _ in range(N_BOOT)]
    lo, hi = np.percentile(vals, [2.5, 97.5])
    return float(lo), float(hi)


def _sd(x):
    return float(np.std(x, ddof=1))


def _t32_analyze(res):
    out = StudyOutput()
    r, pop = res["ch3/t32/rise"], res["ch3/t32/population"]
    rms, sse = metric(r, "rms_error_deg"), metric(r, "max_steady_state_error_deg")
    prms, psse = metric(pop, "rms_error_deg"), metric(pop, "max_steady_state_error_deg")
    (pm, ps), (pms, pss) = mean_sd(prms), mean_sd(psse)
    iv = {k: sample_interval(v, 5, f, seed=32) for k, (v, f) in {
        "m": (prms, np.mean), "s": (prms, _sd), "ms": (psse, np.mean), "ss": (psse, _sd)}.items()}

    def pr(v, k):
        return f"{v:.2f} [{iv[k][0]:.2f}, {iv[k][1]:.2f}]"

    n = prms.size
    out.rows += [
        Row(f"population mean RMS error ({n} legs) [5-subject sampling interval] "
            "[calibrated: Table 3-2]", "deg", 2.75, pr(pm, "m")),
        Row("population SD of RMS error [5-subject sampling interval] "
            "[calibrated: Table 3-2]", "deg", 0.53, pr(ps, "s")),
        Row("population mean max SSE [5-subject sampling interval] (held out)", "deg", 6.32,
            pr(pms, "ms")),
        Row("population SD of max SSE [5-subject sampling interval] (held out)", "deg", 1.18,
            pr(pss, "ss")),
    ]
    for i, lab in enumerate(r["labels"]):
        d = T32.get(lab, (None, None))
        out.rows.append(Row(f"5-subject draw, {lab}: RMS error", "deg", d[0], float(rms[i])))
        out.rows.append(Row(f"5-subject draw, {lab}: max steady-state error (t >= 4 s)", "deg",
                            d[1], float(sse[i])))
    (mr, sr), (ms, ss) = mean_sd(rms), mean_sd(sse)
    out.rows += [Row("5-subject draw: mean RMS error", "deg", 2.75, mr),
                 Row("5-subject draw: SD RMS error", "deg", 0.53, sr),
                 Row("5-subject draw: mean max SSE", "deg", 6.32, ms),
                 Row("5-subject draw: SD max SSE", "deg", 1.18, ss)]
    osc = oscillation_note(pop)
    ok = bool(2.0 <= pm <= 3.47)
    out.claims.append(Claim(
        "RISE tracks the dual-period trajectory with a mean RMS error within the published "
        "range of legs (2.00-3.47 deg) [population expectation; calibration target]",
        "Table 3-2", ok,
        f"population mean RMS {pm:.2f} deg (SD {ps:.2f}) over {n} legs, 5-subject interval "
        f"{iv['m'][0]:.2f}-{iv['m'][1]:.2f}; the 5-subject draw {mr:.2f} deg; {osc}",
        reason="" if ok else f"the calibrated population's error level differs; {osc}"))
    ok = bool(ps <= 2 * 0.53)
    out.claims.append(Claim(
        "results are approximately equal across subjects (SD of RMS error 0.53 deg; "
        "criterion: within twice that) [population expectation; calibration target]",
        "Table 3-2, ch. 3.3.2", ok,
        f"population SD of RMS error {ps:.2f} deg, 5-subject interval "
        f"{iv['s'][0]:.2f}-{iv['s'][1]:.2f}; the 5-subject draw {sr:.2f} deg",
        reason="" if ok else f"spread too large; {osc}"))
    b = r["labels"].index("B left")
    out.figures["fig_3-1_subject_B"] = fig(
        [column(r, b, "Fig. 3-1: subject B, left leg"),
         column(r, b + 1, "Fig. 3-1: subject B, right leg")])
    out.tables["table_3_2"] = _frame(r["labels"], {"rms_error_deg": rms,
                                                   "max_sse_deg": sse})
    out.tables["table_3_2_population"] = _frame(
        pop["labels"], {"rms_error_deg": prms, "max_sse_deg": psse,
                        "rms_input_v": metric(pop, "rms_input"),
                        "oscillation_hz": metric(pop, "oscillation_hz"),
                        "oscillation_amplitude_deg": metric(pop, "oscillation_amplitude_deg")})
    out.notes.append("Calibration: the population's spreads (docs/population.md) were fitted "
                     "so that its mean and SD of the RMS error are Table 3-2's 2.75 and "
                     "0.53 deg, and its RISE RMS voltage under the Table 3-4 protocol varies "
                     "as Tables 3-4/3-5 (CV about 30 %). Those rows are marked calibrated; "
                     "every other ch. 3 number is a held-out prediction. The 5-subject "
                     "sampling interval is the 2.5-97.5 % range of the statistic over "
                     f"{N_BOOT} draws of 5 subjects (both legs) from the population.")
    return out


register("table-3-2", _t32_trials, _t32_analyze)

# ----------------------------------------------------------------------------- Table 3-3
T33 = {"6s": ("Constant 6 sec.", 2.88, 6.13), "2s": ("Constant 2 sec.", 4.11, 10.67),
       "triple": ("Triple periodic (6, 4, 2) sec.", 3.27, 7.82),
       "triple65": ("Triple periodic, higher range of motion", 5.46, 12.48)}
T33_SCEN = {"6s": "rise-single-6s", "2s": "rise-single-2s", "triple": "rise-triple-period",
            "triple65": "rise-triple-period-65deg"}
# The second reading of "triple periodic" (a sum of three sines), run beside it.
T33_ALT = ("triple_sines", "rise-triple-sines", "Triple period read as a sum of 2, 4, 6 s sines")
C33 = {"n_subjects": 5, "seed": 33, "legs": "both"}


def _t33_trials():
    return [knee(f"ch3/t33/{k}", T33_SCEN[k], cohort=C33, seed=330 + i)
            for i, k in enumerate(T33)] + \
        [knee(f"ch3/t33/{T33_ALT[0]}", T33_ALT[1], cohort=C33, seed=330 + len(T33))]


def _t33_analyze(res):
    out = StudyOutput()
    rms = {k: metric(res[f"ch3/t33/{k}"], "rms_error_deg") for k in T33}
    sse = {k: metric(res[f"ch3/t33/{k}"], "max_steady_state_error_deg") for k in T33}
    for k, (lab, a, b) in T33.items():
        out.rows.append(Row(f"{lab}: RMS error (mean of legs [95 % interval])", "deg", a,
                            ci(rms[k])))
        out.rows.append(Row(f"{lab}: max steady-state error (mean of legs [95 % interval])",
                            "deg", b, ci(sse[k])))
    alt = res[f"ch3/t33/{T33_ALT[0]}"]
    alt_rms = metric(alt, "rms_error_deg")
    out.rows.append(Row(f"{T33_ALT[2]} (sensitivity): RMS error (mean of legs)", "deg",
                        T33["triple"][1], mean_sd(alt_rms)[0]))
    out.rows.append(Row(f"{T33_ALT[2]} (sensitivity): max steady-state error (mean of legs)",
                        "deg", T33["triple"][2],
                        mean_sd(metric(alt, "max_steady_state_error_deg"))[0]))
    m = {k: float(np.mean(v)) for k, v in rms.items()}
    others = [k for k in T33 if k != "6s"]
    tests = [paired_t(rms["6s"], rms[k], alternative="less") for k in others]
    p = max(t.p_value for t in tests)
    ok = bool(all(m["6s"] < m[k] for k in others) and p < 0.05)
    t_alt = paired_t(rms["6s"], alt_rms, alternative="less")
    out.claims.append(Claim(
        "the constant 6 s period gives the lowest RMS error", "Table 3-3, ch. 3.3.2", ok,
        "mean RMS: " + ", ".join(f"{k} {m[k]:.2f}" for k in T33)
        + f" deg; paired one-tailed 6 s < each other, largest p = {p:.3g} (triple read as "
        f"a sum of sines: {float(np.mean(alt_rms)):.2f} deg, 6 s lower: p = "
        f"{t_alt.p_value:.3g})", p,
        reason="" if ok else "the 6 s error is not the lowest in this model"))
    hi = min(m["2s"], m["triple65"])
    ok = bool(hi > max(m["6s"], m["triple"]))
    out.claims.append(Claim(
        "the 2 s period and the larger range give the highest RMS errors (the triple period "
        "lies between)", "Table 3-3, ch. 3.3.2", ok,
        f"min(2 s, 65 deg) = {hi:.2f} deg > max(6 s, triple) = "
        f"{max(m['6s'], m['triple']):.2f} deg" + ("" if ok else " is false"),
        reason="" if ok else "ordering differs in this model"))
    ms = {k: float(np.mean(v)) for k, v in sse.items()}
    ok = bool(all(ms["6s"] < ms[k] for k in others))
    out.claims.append(Claim(
        "the maximum steady-state error is also lowest for the 6 s period",
        "Table 3-3, ch. 3.3.2", ok,
        "mean max SSE: " + ", ".join(f"{k} {ms[k]:.2f}" for k in T33) + " deg",
        reason="" if ok else "ordering of the maxima differs in this model"))
    figs = {"triple": "3-2", "2s": "3-3", "triple65": "3-4", "6s": "3-5"}
    for k, f in figs.items():
        r = res[f"ch3/t33/{k}"]
        out.figures[f"fig_{f}_{k}"] = fig([column(r, 0, f"Fig. {f}: {T33[k][0]}, "
                                                  f"{r['labels'][0]}")], order=("angle", "error"))
    rms[T33_ALT[0]] = alt_rms
    sse[T33_ALT[0]] = metric(alt, "max_steady_state_error_deg")
    out.tables["table_3_3"] = _frame(res["ch3/t33/6s"]["labels"],
                                     {**{f"rms_{k}_deg": v for k, v in rms.items()},
                                      **{f"max_sse_{k}_deg": v for k, v in sse.items()}})
    out.notes.append("The dissertation ran these on one leg; here every trajectory runs on "
                     "the same ten virtual legs and the claims use the mean with paired "
                     "tests. The 6 s, 2 s and triple trajectories share a 50 deg "
                     "peak-to-peak range (5-55 deg); the larger one spans 65 deg. The "
                     "triple period is read as successive 6, 4 and 2 s cycles (\"cycles of "
                     "2, 4, and 6 seconds\"); the sensitivity rows run the other reading, a "
                     "sum of three sines over the same span, which has less signal power "
                     "for its span and so a lower RMS error on this model. Held-out "
                     "prediction, judged on the population expectation (the ten legs' means "
                     "with paired tests): the claims are about trajectories, not the one "
                     "subject.")
    return out


register("table-3-3", _t33_trials, _t33_analyze)

# ----------------------------------------------------------------------------- Fig. 3-6


C36_LEG = {"n_subjects": 1, "seed": 36, "legs": "left"}
C36_POP = {"n_subjects": 5, "seed": 3600, "legs": "both"}


def _f36_trials():
    return [knee("ch3/f36/rise", "rise-steps-load", cohort=C36_LEG, seed=360),
            knee("ch3/f36/population", "rise-steps-load", cohort=C36_POP, seed=361)] + \
        [knee(f"ch3/f36/{k}", "rise-steps-load", cohort=C36_LEG, seed=360, factor=k)
         for k in FACTORS]


def _window_max(r, leg, t0, t1):
    t = r["t"]
    e = np.abs(r["q_des"][:, 0] - r["q"][leg, :, 0]) * DEG_PER_RAD
    sel = (t >= t0) & (t < t1)
    return float(np.max(e[sel]))


def _f36_windows(r, leg):
    return (max(_window_max(r, leg, 6.0, 12.0), _window_max(r, leg, 17.0, 23.0),
                _window_max(r, leg, 35.0, 40.0)), _window_max(r, leg, 23.0, 30.0))


def _f36_analyze(res):
    out = StudyOutput()
    r, pop = res["ch3/f36/rise"], res["ch3/f36/population"]
    ss, dist = _f36_windows(r, 0)
    w = [_f36_windows(pop, i) for i in range(len(pop["labels"]))]
    pss, pdist = np.array([a for a, _ in w]), np.array([b for _, b in w])
    out.rows += [Row("steady-state |error| after the steps, one leg", "deg", "within 1", ss),
                 Row("max |error| when the load is added (23-30 s), one leg", "deg", 3.0, dist),
                 Row(f"steady-state |error|, mean of {pss.size} legs [95 % interval]", "deg",
                     "within 1", ci(pss)),
                 Row(f"max |error| at the load, mean of {pdist.size} legs [95 % interval]",
                     "deg", 3.0, ci(pdist))]
    fac = {}
    for k in FACTORS:
        fac[k] = _f36_windows(res[f"ch3/f36/{k}"], 0)
        out.rows += [Row(f"steady-state |error|, one leg, with {k} alone", "deg", "within 1",
                         fac[k][0]),
                     Row(f"max |error| at the load, one leg, with {k} alone", "deg", 3.0,
                         fac[k][1])]
    why = "; ".join(f"with {k} alone {a:.2f} / {b:.2f} deg" for k, (a, b) in fac.items())
    osc = oscillation_note(pop)
    # (what, source, the legs' values, bound, where measured, one leg, why it misses)
    for what, src, legs, bound, where, one, why_not in (
            ("steady-state error within +-1 deg after each step", "Fig. 3-6", pss, 1.0,
             "in the settled windows", ss, "the legs' held error"),
            ("adding the 4.5 kg load causes at most about 3 deg error", "Fig. 3-6, ch. 3.3.2",
             pdist, 3.0, "during 23-30 s", dist, "RISE's integral catches the load too slowly")):
        m = float(np.mean(legs))
        out.claims.append(Claim(
            f"{what} [population expectation]", src, bool(m <= bound),
            f"mean over {legs.size} legs of the max |e| {where} = {m:.2f} deg (legs "
            f"{legs.min():.2f}-{legs.max():.2f}); one leg {one:.2f} deg",
            reason="" if m <= bound else f"{why_not}; {osc}"))
    out.notes.append(f"Trial-variation factors on the same leg (steady state / load): {why}.")
    out.figures["fig_3-6_steps_load"] = fig([column(r, 0, "Fig. 3-6: steps, load added "
                                                    "between 23 and 24 s")])
    out.notes.append("Settled windows: 6-12 s, 17-23 s and 35-40 s (5 s after each step). "
                     "Held-out prediction, judged on the population expectation (the figure "
                     "shows one representative leg).")
    return out


register("fig-3-6", _f36_trials, _f36_analyze)

# ----------------------------------------------------------------------------- Tables 3-4, 3-5
# Published means (SD) and one-tailed paired p-values [seed].
T34 = {"rms_error_deg": ("RMS error", "deg", (3.20, 0.45), (2.92, 0.41), 0.02),
       "max_steady_state_error_deg": ("max SSE (after 1.5 s)", "deg", (7.96, 2.18),
                                      (7.01, 1.44), 0.08),
       "rms_input": ("RMS voltage", "V", (28.48, 8.49), (28.79, 8.29), 0.28),
       "max_steady_state_input": ("max SSV (after 1.5 s)", "V", (36.04, 9.44),
                                  (35.38, 8.08), 0.22)}
T35 = {"rms_error_deg": ("RMS error", "deg", (2.97, 0.89), (2.29, 0.71), 0.00043),
       "max_steady_state_error_deg": ("max SSE (after 4 s)", "deg", (6.03, 0.88),
                                      (4.88, 0.90), 0.0033),
       "rms_input": ("RMS voltage", "V", (31.61, 5.84), (31.57, 5.85), 0.43),
       "max_steady_state_input": ("max SSV (after 4 s)", "V", (37.77, 6.69), (37.61, 6.93),
                                  0.29)}
C34 = {"n_subjects": 7, "seed": 34, "legs": [(0, "left"), (0, "right"), (1, "left"),
                                             (1, "right"), (2, "left"), (2, "right"),
                                             (3, "left"), (3, "right"), (4, "left"),
                                             (5, "left"), (6, "left")]}
C35 = {"n_subjects": 3, "seed": 35, "legs": [(0, "left"), (0, "right"), (1, "left"),
                                             (1, "right"), (2, "right")]}
T34_REF = {"reference": {"kind": "sines", "offset_deg": 30.0, "amplitudes_deg": [25.0],
                         "periods_s": [1.5]}}
T35_REF = {"reference": {"kind": "sines", "offset_deg": 37.5, "amplitudes_deg": [16.25, 16.25],
                         "periods_s": [4.0, 6.0]}}


# Ch. 3.4.5: for the 1.5 s trajectory "the update law gains are reduced" (its large
# desired acceleration drives the network). Chosen on the default subject from
# {0.02, 0.1, 0.2, 0.5, 1, 2} with Gamma2 = 0; the larger values diverged.
NNR_FAST = {**NNR, "gamma1": 0.02, "gamma2": 0.0}


# Sensitivity (not a model change): recruitment over the pulse charge by Weiss's law,
# at the 400 us of ch. 3.4 against the 100 us at which the curve is stated, for two
# chronaxies of human motor axons [recalled: 0.05-0.4 ms].
CHRONAXIES_US = (50.0, 200.0)


def _pair_trials(tag, cohort, ref, settle, nnr=NNR, *, sensitivity=True):
    # Ch. 3.4.4's protocol: a pre-trial voltage for each session, 400 us pulses.
    from nmes.plants.muscle import weiss_gain

    base = {**STIM_400, **ref}
    out = []
    for c in (None, *(CHRONAXIES_US if sensitivity else ())):
        sfx = "" if c is None else f"/chronaxie{c:g}"
        g = None if c is None else float(weiss_gain(400.0, c))
        out += [knee(f"ch3/{tag}/rise{sfx}", "rise-dual-period", cohort=cohort,
                     seed=hash_seed(tag, 1), sections=base, settle_s=settle, pre_trial=True,
                     charge_gain=g),
                knee(f"ch3/{tag}/nnrise{sfx}", "rise-dual-period", cohort=cohort,
                     seed=hash_seed(tag, 2), sections={**base, "controller": nnr},
                     settle_s=settle, trial=1, pre_trial=True, charge_gain=g)]
    return out


def _charge_rows(res, tag) -> list[Row]:
    from nmes.plants.muscle import weiss_gain

    rows = []
    for c in CHRONAXIES_US:
        a, b = res[f"ch3/{tag}/rise/chronaxie{c:g}"], res[f"ch3/{tag}/nnrise/chronaxie{c:g}"]
        x, y = metric(a, "rms_error_deg"), metric(b, "rms_error_deg")
        t = paired_t(y, x, alternative="less")
        n_osc = sum(m["oscillating"] for m in a["metrics"] + b["metrics"])
        lab = f"if recruitment followed pulse charge (chronaxie {c:g} us, g = " \
              f"{weiss_gain(400.0, c):.2f})"
        rows += [Row(f"{lab}: RMS error RISE / NN+RISE, p", "deg",
                     None, f"{np.mean(x):.2f} / {np.mean(y):.2f}, p = {t.p_value:.3g}"),
                 Row(f"{lab}: RMS voltage RISE / NN+RISE", "V", None,
                     f"{np.mean(metric(a, 'rms_input')):.1f} / "
                     f"{np.mean(metric(b, 'rms_input')):.1f}"),
                 Row(f"{lab}: trials oscillating", "1", None, f"{n_osc} of {2 * len(x)}")]
    return rows


def hash_seed(tag: str, k: int) -> int:
    """A fixed trial seed from a study tag (stable across runs and processes)."""
    return int.from_bytes(tag.encode(), "little") % 100000 * 10 + k


def _pair_analyze(res, tag, table, source, figs, strong_sse: bool):
    settle = {"t34": 1.5, "t35": 4.0}[tag]
    out = StudyOutput()
    a, b = res[f"ch3/{tag}/rise"], res[f"ch3/{tag}/nnrise"]
    cols = {}
    for k, (lab, unit, pr, pn, p_pub) in table.items():
        x, y = metric(a, k), metric(b, k)
        cols[f"{k}_rise"], cols[f"{k}_nnrise"] = x, y
        (mx, sx), (my, sy) = mean_sd(x), mean_sd(y)
        t = paired_t(y, x, alternative="less")
        out.rows += [Row(f"{lab}, RISE: mean [95 % interval]", unit, pr[0], ci(x)),
                     Row(f"{lab}, RISE: SD", unit, pr[1], sx),
                     Row(f"{lab}, NN+RISE: mean [95 % interval]", unit, pn[0], ci(y)),
                     Row(f"{lab}, NN+RISE: SD", unit, pn[1], sy),
                     Row(f"{lab}: p (one-tailed paired, NN+RISE < RISE)", "1", p_pub,
                         t.p_value)]
        if k == "rms_error_deg":
            out.claims.append(claim_from_test(
                "NN+RISE has a lower RMS error than RISE", source, t, want_significant=True,
                detail=f"mean {my:.2f} vs {mx:.2f} deg",
                reason=f"the network adds too little in this model; RISE: {oscillation_note(a)}"
                       f"; NN+RISE: {oscillation_note(b)}"))
        elif k == "max_steady_state_error_deg" and strong_sse:
            out.claims.append(claim_from_test(
                "NN+RISE has a lower maximum steady-state error than RISE", source, t,
                want_significant=True, detail=f"mean {my:.2f} vs {mx:.2f} deg",
                reason="the maxima are dominated by the disturbance and delay here"))
        elif k in ("rms_input", "max_steady_state_input"):
            what = "RMS voltages" if k == "rms_input" else "maximum steady-state voltages"
            c = same_input_claim(
                f"the {what} of RISE and NN+RISE do not differ significantly "
                "(approximately the same input)", source, y, x, unit="V",
                reason="NN+RISE uses significantly less voltage here")
            if not c.holds and k == "max_steady_state_input":
                c = dataclasses.replace(c, reason=f"{c.reason}: {_peak_growth(a, b, settle)}")
            out.claims.append(c)
    out.rows += _charge_rows(res, tag)
    cols["pre_trial_v"] = np.asarray(a["pre_trial_v"], dtype=float)
    out.tables[{"t34": "table_3_4", "t35": "table_3_5"}[tag]] = _frame(a["labels"], cols)
    out.notes.append(f"Judged on the published sample ({len(a['labels'])} legs, paired "
                     "one-tailed t-tests as in the table). Held-out prediction, except the "
                     "RISE voltage spread, one of the calibration targets. Both controllers "
                     "start from each leg's pre-trial voltage (its motor threshold, mean "
                     f"{np.mean(a['pre_trial_v']):.1f} V).")
    leg = 0
    out.figures[f"fig_{figs[0]}_rise"] = fig([column(a, leg, f"Fig. {figs[0]}: RISE, "
                                                     f"{a['labels'][leg]}")])
    out.figures[f"fig_{figs[1]}_nnrise"] = fig([column(b, leg, f"Fig. {figs[1]}: NN+RISE, "
                                                       f"{b['labels'][leg]}")])
    return out


def _peak_growth(a, b, settle) -> str:
    """Where the maximum steady-state voltages of NN+RISE fall, and how the peaks of both
    controllers changed between two 12 s windows that cover the same phases of the
    desired trajectory (6-18 s, 18-30 s: whole periods of the 1.5 s and of the 4 + 6 s
    trajectories)."""
    t = a["t"]
    sel = t >= settle
    w1, w2 = (t >= 6.0) & (t < 18.0), (t >= 18.0) & (t < 30.0)

    def growth(r):
        return float(np.mean([r["u"][i, w2, 0].max() - r["u"][i, w1, 0].max()
                              for i in range(len(r["labels"]))]))

    late = [float(t[sel][np.argmax(b["u"][i, sel, 0])]) for i in range(len(b["labels"]))]
    return (f"the NN+RISE voltage peaks keep growing (its maxima at {np.median(late):.1f} s "
            f"median; peak change from 6-18 s to 18-30 s {growth(b):+.1f} V, RISE "
            f"{growth(a):+.1f} V): the network's feedforward amplitude is still rising at "
            f"{t[-1]:.0f} s")


def _t34_trials():
    return _pair_trials("t34", C34, T34_REF, 1.5, nnr=NNR_FAST)


def _t35_trials():
    return _pair_trials("t35", C35, T35_REF, 4.0)


register("table-3-4", _t34_trials,
         lambda r: _pair_analyze(r, "t34", T34, "Table 3-4", ("3-7", "3-8"), False))
register("table-3-5", _t35_trials,
         lambda r: _pair_analyze(r, "t35", T35, "Table 3-5", ("3-9", "3-10"), True))

# ----------------------------------------------------------------------------- Table 3-7
T37_MEANS = {("rise", "ext"): 3.49, ("rise", "flex"): 2.68, ("nnrise", "ext"): 2.96,
             ("nnrise", "flex"): 2.42}
T37_P = {"rise": 0.00013, "nnrise": 0.0014}


def _t37_trials():
    return _pair_trials("t34", C34, T34_REF, 1.5, nnr=NNR_FAST, sensitivity=False) + \
        _pair_trials("t35", C35, T35_REF, 4.0, sensitivity=False)


def _t37_analyze(res):
    out = StudyOutput()
    cols = {}
    labels = []
    for ctrl, name in (("rise", "RISE"), ("nnrise", "NN+RISE")):
        ext = np.concatenate([metric(res[f"ch3/{t}/{ctrl}"], "rms_error_extension_deg")
                              for t in ("t35", "t34")])
        flx = np.concatenate([metric(res[f"ch3/{t}/{ctrl}"], "rms_error_flexion_deg")
                              for t in ("t35", "t34")])
        if not labels:
            labels = [f"{lab} (dual)" for lab in res["ch3/t35/rise"]["labels"]] + \
                     [f"{lab} (1.5 s)" for lab in res["ch3/t34/rise"]["labels"]]
        cols[f"{ctrl}_extension_deg"], cols[f"{ctrl}_flexion_deg"] = ext, flx
        out.rows += [Row(f"{name}: mean RMS error, extension [95 % interval]", "deg",
                         T37_MEANS[(ctrl, "ext")], ci(ext)),
                     Row(f"{name}: mean RMS error, flexion [95 % interval]", "deg",
                         T37_MEANS[(ctrl, "flex")], ci(flx))]
        t = paired_t(flx, ext, alternative="less")
        out.rows.append(Row(f"{name}: p (flexion < extension)", "1", T37_P[ctrl], t.p_value))
        out.claims.append(claim_from_test(
            f"{name}: RMS error is larger in the extension phase than in the flexion phase",
            "Table 3-7, ch. 3.4.5", t, want_significant=True,
            detail=f"mean {np.mean(ext):.2f} vs {np.mean(flx):.2f} deg",
            reason="in this model extension is not the harder phase"))
    out.tables["table_3_7"] = _frame(labels, cols)
    out.notes.append("Phases by the sign of q_d' after the settling time; the same trials as "
                     "table-3-4 and table-3-5 (16 legs). Held-out prediction, judged on the "
                     "published sample (16 legs, paired one-tailed tests).")
    return out


register("table-3-7", _t37_trials, _t37_analyze)

# ----------------------------------------------------------------------------- Table 3-6
T36 = {"A left": (0.7, 9.5, 2.8, 42.2), "B right": (0.6, 9.52, 2.0, 19.2)}  # [seed]
C36 = {"n_subjects": 2, "seed": 36, "legs": [(0, "left"), (1, "right")]}
# Steps with NN+RISE (ch. 3.4.4): up to about 30 deg, down 15 deg at 6 s to the 15 deg
# hold, where "an additional 10 pound load was added once the limb stabilized at 15
# degrees" (13-15 s, Fig. 3-11), then "back up an additional 15 degrees" at 20 s with the
# total 9 kg; 30 s. Each leg starts from its pre-trial voltage.
T36_SECTIONS = {**STIM_400, "controller": NNR,
                "sim": {"duration_s": 30.0},
                "plant": {"load_change_kg": 4.5, "load_change_time_s": 13.0,
                          "load_change_ramp_s": 2.0},
                "reference": {"kind": "steps", "steps_deg": [26.0, -15.0, 15.0],
                              "times_s": [1.0, 6.0, 20.0], "rise_s": 1.5}}


def _t36_trials():
    return [knee("ch3/t36/nnrise", "rise-steps-load", cohort=C36, seed=361,
                 sections=T36_SECTIONS, pre_trial=True)] + \
        [knee(f"ch3/t36/{k}", "rise-steps-load", cohort=C36, seed=361,
              sections=T36_SECTIONS, pre_trial=True, factor=k) for k in FACTORS]


def _t36_windows(r, i):
    sse = max(_window_max(r, i, 4.5, 6.0), _window_max(r, i, 10.0, 13.0),
              _window_max(r, i, 25.0, 30.0))
    return sse, _window_max(r, i, 13.0, 20.0)


def _t36_analyze(res):
    import pandas as pd

    out = StudyOutput()
    r = res["ch3/t36/nnrise"]
    rows = []
    for i, lab in enumerate(r["labels"]):
        t = r["t"]
        sse = max(_window_max(r, i, 4.5, 6.0), _window_max(r, i, 10.0, 13.0),
                  _window_max(r, i, 25.0, 30.0))
        trans = _window_max(r, i, 0.0, 30.0)
        dist = _window_max(r, i, 13.0, 20.0)
        u = r["u"][i, :, 0]
        ssv = float(np.max(u[t >= 25.0]))
        pub = T36.get(lab, (None,) * 4)
        out.rows += [Row(f"{lab}: pre-trial voltage", "V", None, float(r["pre_trial_v"][i])),
                     Row(f"{lab}: max SSE after the steps", "deg", pub[0], sse),
                     Row(f"{lab}: max transient error", "deg", pub[1], trans),
                     Row(f"{lab}: max error during the load change", "deg", pub[2], dist),
                     Row(f"{lab}: max SSV after the last step", "V", pub[3], ssv)]
        rows.append({"leg": lab, "max_sse_deg": sse, "max_transient_deg": trans,
                     "max_disturbance_error_deg": dist, "max_ssv_v": ssv})
    df = pd.DataFrame(rows)
    out.rows += [Row("max SSE, mean of the two legs [95 % interval]", "deg", 0.65,
                     ci(df.max_sse_deg)),
                 Row("max transient error, mean of the two legs [95 % interval]", "deg", 9.51,
                     ci(df.max_transient_deg)),
                 Row("max error during the load change, mean of the two legs [95 % interval]",
                     "deg", 2.4, ci(df.max_disturbance_error_deg))]
    worst_sse, worst_dist = float(df.max_sse_deg.max()), float(df.max_disturbance_error_deg.max())
    fac = {}
    for k in FACTORS:
        rk = res[f"ch3/t36/{k}"]
        q = [_t36_windows(rk, i) for i in range(len(rk["labels"]))]
        fac[k] = (max(a for a, _ in q), max(b for _, b in q))
        out.rows += [Row(f"largest max SSE, with {k} alone", "deg", 0.7, fac[k][0]),
                     Row(f"largest error during the load change, with {k} alone", "deg",
                         2.8, fac[k][1])]
    why = "; ".join(f"with {k} alone {a:.2f} / {b:.2f} deg" for k, (a, b) in fac.items())
    osc = oscillation_note(r)
    out.claims.append(Claim("NN+RISE settles within 1 deg after the step inputs "
                            "[published sample: both legs]", "Table 3-6",
                            bool(worst_sse <= 1.0), f"largest max SSE {worst_sse:.2f} deg",
                            reason="" if worst_sse <= 1.0 else
                            f"the held leg's residual error; {osc}"))
    out.claims.append(Claim("NN+RISE keeps the error below 3 deg while the load is added "
                            "[published sample: both legs]", "Table 3-6",
                            bool(worst_dist <= 3.0),
                            f"largest max error during 13-20 s {worst_dist:.2f} deg",
                            reason="" if worst_dist <= 3.0 else
                            f"the feedback catches the load too slowly; {osc}"))
    out.notes.append(f"Trial-variation factors on the same legs (SSE / load): {why}.")
    out.tables["table_3_6"] = df
    out.figures["fig_3-11_nnrise_steps_load"] = fig([column(r, 0, f"Fig. 3-11: NN+RISE, steps "
                                                            f"and load, {r['labels'][0]}")])
    out.notes.append("Settled windows: 4.5-6 s, 10-13 s and 25-30 s. Held-out prediction, "
                     "judged on the published sample (both legs).")
    return out


register("table-3-6", _t36_trials, _t36_analyze)

# ----------------------------------------------------------------------------- Fig. 3-13
F313 = {"rms_error_deg": 2.92, "rms_input": 26.88, "final_error_deg": -0.5,
        "max_transient_deg": 8.23, "max_input": 35.1}  # [seed]
# "the initial knee angle is set to zero (sitting position) ... a final desired angle of
# 90 deg (standing position)": q_d starts at 0 deg, not at the knee model's rest angle.
F313_SECTIONS = {"controller": NNR, **STIM_400,
                 "sim": {"duration_s": 15.0, "settle_s": 10.0},
                 # the trial's plant is SitToStandPlant, whose stop is at 95 deg: the
                 # scenario's range check sees the same stop
                 "plant": {"stop_extension": 1.65},
                 "reference": {"kind": "steps", "start": 0.0, "steps_deg": [90.0],
                               "times_s": [1.0], "rise_s": 4.0},
                 **TRIAL}


def _f313_trials():
    return [Trial("ch3/f313", "nmes.experiments.studies.sit_to_stand:sit_to_stand_trial",
                  {"sections": F313_SECTIONS, "seed": 313, "pre_trial": True})]


def _f313_analyze(res):
    out = StudyOutput()
    r = res["ch3/f313"]
    m = r["metrics"][0]
    t = r["t"]
    e = (r["q_des"][:, 0] - r["q"][0, :, 0]) * DEG_PER_RAD
    final = float(np.mean(e[t >= 14.0]))  # signed, e = q_d - q, over the last second
    worst = float(np.max(np.abs(e[t >= 12.0])))
    out.rows += [Row("desired angle at the start", "deg", 0.0,
                     float(r["q_des"][0, 0] * DEG_PER_RAD)),
                 Row("RMS error", "deg", F313["rms_error_deg"], m["rms_error_deg"]),
                 Row("RMS voltage", "V", F313["rms_input"], m["rms_input"]),
                 Row("final error, signed (mean over 14-15 s)", "deg", F313["final_error_deg"],
                     final),
                 Row("max |error| over 12-15 s", "deg", 0.5, worst),
                 Row("max transient |error|", "deg", F313["max_transient_deg"],
                     float(np.max(np.abs(e)))),
                 Row("max voltage", "V", F313["max_input"], m["max_abs_input"]),
                 Row("pre-trial voltage", "V", None, float(r["pre_trial_v"][0]))]
    ok = bool(abs(final) <= 0.5 and r["status"][0] == "completed")
    out.claims.append(Claim("NN+RISE raises the knee to 90 deg with the final error within "
                            "0.5 deg [published sample: one trial]", "Fig. 3-13, ch. 3.4.4",
                            ok, f"signed final error {final:+.2f} deg (published -0.5); max "
                            f"|e| over 12-15 s {worst:.2f} deg (simplified plant)",
                            reason="" if ok else "the final error is larger on this plant"))
    out.figures["fig_3-13_sit_to_stand"] = fig([column(r, 0, "Fig. 3-13: NN+RISE, "
                                                       "simplified sit-to-stand plant")])
    out.notes.append("One trial, as published: no sampling interval.")
    out.notes.append("A simplified plant (studies/sit_to_stand.py): knee extension against a "
                     "load moment that is largest seated and a passive moment resisting "
                     "hyperextension past 90 deg; not a model of rising from a chair. "
                     "Held-out prediction.")
    return out


register("fig-3-13", _f313_trials, _f313_analyze)
