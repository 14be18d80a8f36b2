"""Recovery study: fit recordings simulated from known virtual subjects.

Subject i of the cohort with seed s (:func:`nmes.population.generate`, its left leg,
around the protocols' nominal knee) is run through the protocols with the encoder's
quantisation, 0.05 deg of sensor noise and the subject's own electromechanical delay
(population mean 70 ms), each placed above the threshold that ``id-threshold`` found
for the subject (as a clinician would run them); the recordings are fitted and the
estimates compared with the truth. The body segment's mass and length are taken as
measured (known to the fit); everything else the fit does not estimate stays at the
nominal value, as for a person.
"""

from __future__ import annotations

import numpy as np

from nmes.identification import fit as F
from nmes.identification import model as mdl
from nmes.identification.protocols import (
    PROTOCOLS,
    THRESHOLD_PROTOCOL,
    TOP_V,
    placement,
    shift_for,
    simulate_recording,
    threshold_from,
)


def peak_force(F_max, V_min, V_max, volts: float):
    """Force recruited at ``volts`` (the protocols' top amplitude): F_max sat[V] of (4-2),
    (4-6) (N). Below saturation only this (F_max / (V_max - V_min) with V_min) is
    identifiable, not F_max alone."""
    return F_max * np.clip((volts - V_min) / (V_max - V_min), 0.0, 1.0)


def truth(i: int, seed: int, base) -> tuple[dict, float]:
    """(plant values, delay) of subject i's left leg around ``base`` (a KneeConfig)."""
    from nmes.experiments.components import knee_from_config
    from nmes.population import generate

    nominal = knee_from_config(base)
    c = generate(1, seed=seed, first=i, nominal_knee=nominal.params,
                 nominal_muscle=nominal.muscle, nominal_delay_s=0.070)
    vals = {k: float(v[0]) for k, v in c.overrides().items()}
    return vals, float(c.delay_s[0])


def recover(i: int, *, seed: int = 2024, protocols=tuple(PROTOCOLS), names=None,
            overrides=(), starts: int = 4, place: bool = True) -> dict:
    """Fit subject i; per parameter the truth, estimate, 95 % interval, relative error.
    ``place``: run ``id-threshold`` first, place the protocols above the threshold found
    and start the fit's V_min there (else the protocols as written, from the base)."""
    from nmes.experiments.registry import get_scenario

    base = get_scenario(protocols[0], list(overrides)).plant
    vals, delay = truth(i, seed, base)
    known = {"m": vals["m"], "l": vals["l"]}
    top, threshold = TOP_V, None
    if place:
        threshold = threshold_from(simulate_recording(
            THRESHOLD_PROTOCOL, plant=vals, delay_s=delay, seed=1000 * i + 999,
            overrides=overrides))
        shift = placement(threshold)
        overrides = (*overrides, *shift)
        top += shift_for(threshold)
        known |= {"V_min": threshold, "V_max": threshold + float(base.V_max - base.V_min)}
    recs = [simulate_recording(p, plant=vals, delay_s=delay, seed=1000 * i + k,
                               overrides=overrides) for k, p in enumerate(protocols)]
    known = base.model_copy(update=known)
    names = list(names or mdl.DEFAULT_PARAMS[(bool(base.calcium), bool(base.fatigue))])
    prob = F.make_problem(recs, known, names, base_delay_s=0.070, holdout_fraction=0.0)
    res = F.fit(prob, starts=starts, seed=i)
    # the engine's delay line holds whole samples: that is the delay the recordings have
    true = {**vals, mdl.DELAY: round(delay / recs[0].dt) * recs[0].dt}
    out = {"subject": i, "seconds": res.seconds, "rms_deg": res.rms_fit_deg, "r2": res.r2,
           "warnings": res.warnings, "starts": res.starts, "threshold_v": threshold,
           "top_v": top, "params": {}}
    for n in names:
        t, v = true[n], res.values[n]
        lo, hi = res.ci95[n]
        out["params"][n] = {"truth": t, "estimate": v, "ci95": [lo, hi],
                            "covered": bool(lo <= t <= hi), "rel_error": (v - t) / t}
    if "F_max" in names and "V_min" in names:
        t = peak_force(vals["F_max"], vals["V_min"], vals["V_max"], top)
        est, (lo, hi) = _peak_force_estimate(res, known, top)
        out["params"]["peak_force"] = {"truth": t, "estimate": est, "ci95": [lo, hi],
                                       "covered": bool(lo <= t <= hi),
                                       "rel_error": (est - t) / t if t else np.nan}
    if {"k1", "k2", "k3"} <= set(names):
        from nmes.experiments.components import knee_from_config

        q = float(knee_from_config(base, vals).rest_angle(1)[0])
        t = elastic_stiffness(vals["k1"], vals["k2"], vals["k3"], q)
        est = elastic_stiffness(res.values["k1"], res.values["k2"], res.values["k3"], q)
        out["params"]["stiffness_rest"] = {"truth": t, "estimate": est, "ci95": [np.nan, np.nan],
                                           "covered": True, "rel_error": (est - t) / t}
    return out


def _peak_force_estimate(res, base, top: float) -> tuple[float, tuple[float, float]]:
    """The fit's peak force at ``top`` (V) and its 95 % interval by the delta method
    on log(peak) = log F_max + log(A - V_min) - log(V_max - V_min), with the fit's
    covariance (F_max and V_max, when both are fitted, correlate at +1: the interval of
    the combination is far narrower than either's)."""
    names = list(res.corr_names)
    fitted_vmax = "V_max" in names
    vmax = res.values["V_max"] if fitted_vmax else float(base.V_max)
    f_max, vmin = res.values["F_max"], res.values["V_min"]
    est = float(peak_force(f_max, vmin, vmax, top))
    a = top
    grad = {"F_max": 1.0,  # d log(peak) / d log F_max
            "V_min": -1.0 / (a - vmin) + 1.0 / (vmax - vmin),
            "V_max": -1.0 / (vmax - vmin)}
    # standard errors in the optimiser's coordinates (log F_max; V_min, V_max linear)
    se = {"F_max": res.se["F_max"] / f_max, "V_min": res.se["V_min"],
          "V_max": res.se["V_max"] if fitted_vmax else 0.0}
    use = [n for n in grad if n in names]
    g = np.array([grad[n] * se[n] for n in use])
    idx = [names.index(n) for n in use]
    var = float(g @ res.corr[np.ix_(idx, idx)] @ g)
    sd = np.sqrt(max(var, 0.0))
    return est, (est * float(np.exp(-F.Z95 * sd)), est * float(np.exp(F.Z95 * sd)))


def elastic_stiffness(k1, k2, k3, q):
    """-dM_e/dq of (2-3) at q (N m/rad): k1 exp(-k2 q)(1 - k2 (q - k3)). k1, k2, k3 are
    strongly correlated in a fit, this slope of the elastic moment much less."""
    return k1 * np.exp(-k2 * q) * (1.0 - k2 * (q - k3))


def summary(rows: list[dict]) -> dict:
    """Per parameter: fraction covered by its 95 % interval, fraction within 10 %, and the
    median / 90th percentile of the absolute relative error."""
    names = list(rows[0]["params"])
    out = {}
    for n in names:
        cov = np.array([r["params"][n]["covered"] for r in rows])
        err = np.abs(np.array([r["params"][n]["rel_error"] for r in rows], float))
        out[n] = {"covered": float(cov.mean()), "within_10pct": float(np.mean(err <= 0.10)),
                  "median_abs_rel_error": float(np.median(err)),
                  "p90_abs_rel_error": float(np.percentile(err, 90))}
    return out


def tracking_errors(scenario: str, plant: dict, delay_s: float, gain: str, values,
                    overrides=()) -> np.ndarray:
    """RMS tracking error (deg) of ``scenario`` on one subject (``plant`` values, delay)
    for each value of controller ``gain``: one batched engine run, one column per value."""
    import dataclasses

    from nmes.experiments.components import knee_from_config
    from nmes.experiments.registry import build, get_scenario

    sc = get_scenario(scenario, list(overrides))
    v = np.asarray(values, float)
    B = v.size
    b = build(sc, batch=B, plant=knee_from_config(sc.plant, plant))
    ctrl = dataclasses.replace(b.controller, **{gain: v.reshape(B, 1)})
    b = dataclasses.replace(b, controller=ctrl, input_delay_s=round(delay_s / b.dt) * b.dt)
    res = b.simulate()
    return np.array([m["rms_error_deg"] if s == "completed" else np.inf
                     for m, s in zip(res.extras["metrics"], res.status)])
