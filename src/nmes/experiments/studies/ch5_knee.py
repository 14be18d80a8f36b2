"""Ch. 5.5 on virtual knees: the delay characterization (Table 5-4, Figs. 5-5...5-8) and
PD vs PD + compensator (Table 5-5, Figs. 5-9, 5-10)."""

from __future__ import annotations

import dataclasses

import numpy as np

from nmes.controllers.playback import Playback

COUNT_RAD = 2 * np.pi / 8192  # one count of the default encoder [code default]
ONSET_S = 0.5  # impulse onset, on the pulse grid of every tested frequency
IMPULSE_S = 0.2  # impulse length [seed, ch. 5.5.1]


def impulse_sequences(levels: np.ndarray, starts, width_s: float, dt: float,
                      duration_s: float) -> np.ndarray:
    """The open-loop stimulus of the ch. 5.5.1 protocol, one sequence per subject
    ``(B, T)``: amplitude ``levels[b, i]`` at the samples t_k in [starts[i], starts[i] +
    width_s), zero otherwise (V). Played by :class:`~nmes.controllers.playback.Playback`,
    so it runs through the engine like every other controller."""
    levels = np.atleast_2d(np.asarray(levels, dtype=float))
    T = int(round(duration_s / dt))
    t = np.arange(T) * dt
    out = np.zeros((levels.shape[0], T))
    for i, s0 in enumerate(starts):
        on = (t >= s0 - 1e-9) & (t < s0 + width_s - 1e-9)
        out[:, on] = levels[:, i:i + 1]
    return out


def _impulse_built(overrides: dict, levels: np.ndarray, starts, duration_s: float):
    from nmes.experiments.components import knee_from_config
    from nmes.experiments.registry import build
    from nmes.experiments.studies.trials import scenario

    sc = scenario("rise-dual-period", {
        "sim": {"duration_s": duration_s, "input_delay_s": 0.0},
        "stimulation": {"lower": 0.0}, "sensor": {"kind": "encoder"},
        "reference": {"kind": "steps", "start": "rest", "steps_deg": [0.0],
                      "times_s": [1.0]}})
    plant = knee_from_config(sc.plant, overrides)
    built = build(sc, batch=levels.shape[0], seed=0, plant=plant)
    prog = Playback(values=impulse_sequences(levels, starts, IMPULSE_S, built.dt, duration_s),
                    dt=built.dt)
    return dataclasses.replace(built, controller=prog)


def _first_move(res, start_s: float, window_s: float) -> np.ndarray:
    """Time (s) from ``start_s`` to the first sample whose measured angle differs from the
    one at ``start_s`` by at least one encoder count; NaN if none within the window."""
    t = res.t
    k0 = int(round(start_s / (t[1] - t[0])))
    k1 = k0 + int(round(window_s / (t[1] - t[0])))
    q = res.q_meas[:, :, 0]
    moved = np.abs(q[:, k0:k1] - q[:, k0:k0 + 1]) >= 0.5 * COUNT_RAD
    out = np.full(q.shape[0], np.nan)
    for b in range(q.shape[0]):
        idx = np.flatnonzero(moved[b])
        if idx.size:
            out[b] = idx[0] * (t[1] - t[0])
    return out


def emd_trial(*, n_subjects: int, seed: int, added_v=(5.0, 10.0, 15.0, 20.0),
              ramp_step_v: float = 0.5) -> dict:
    """Threshold search and the mechanical part of the impulse response, per subject.

    1. Threshold: 0.2 s impulses from 10 V up in ``ramp_step_v`` steps, 0.5 s apart; the
       threshold is the first level whose impulse moves the leg by one encoder count.
    2. For threshold + each added voltage, the time from stimulation onset to the first
       detectable movement with no delay line, t_m (s).
    The electromechanical delay is added by the analysis: the plant is at rest and time
    invariant before the onset, so a delay of d samples shifts the response by exactly d.
    """
    from nmes.experiments.studies.subjects import cohort

    c = cohort(n_subjects, seed, legs="left")
    B = c.size
    levels = np.arange(10.0, 40.0 + 1e-9, ramp_step_v)
    starts = [ONSET_S + 0.5 * i for i in range(levels.size)]
    res = _impulse_built(c.overrides, np.tile(levels, (B, 1)), starts,
                         starts[-1] + 0.5).simulate()
    thr = np.full(B, np.nan)
    for i, s in enumerate(starts):
        moved = _first_move(res, s, IMPULSE_S)
        new = np.isnan(thr) & np.isfinite(moved)
        thr[new] = levels[i]
    over = {k: np.repeat(v, len(added_v)) for k, v in c.overrides.items()}
    lv = (np.repeat(thr, len(added_v)) + np.tile(np.asarray(added_v), B))[:, None]
    res2 = _impulse_built(over, lv, [ONSET_S], ONSET_S + 0.6).simulate()
    tm = _first_move(res2, ONSET_S, 0.5).reshape(B, len(added_v))
    # one leg's response for Fig. 5-5 (threshold + 10 V, no delay line)
    j = list(added_v).index(10.0)
    return {"labels": list(c.labels), "threshold_v": thr, "t_mech_s": tm,
            "added_v": np.asarray(added_v), "delay_30hz_s": _leg_delays(c),
            "fig_t": res2.t, "fig_q": res2.q[j, :, 0], "fig_qm": res2.q_meas[j, :, 0]}


def _leg_delays(c) -> np.ndarray:
    """Each leg's electromechanical delay at 30 Hz (s): the population's per-leg value."""
    pop = c.population
    if pop is None:
        return np.full(c.size, 0.070)
    return np.asarray(pop.delay_s)[list(c.rows)]


def pd_knee_trial(*, scenario_name: str, subject: int, seed: int, n_trials: int,
                  cohort_seed: int) -> dict:
    """``n_trials`` trials of one virtual leg in one batch (trial-to-trial variation from
    the population), with the physical delay and the predictor's assumed delay set to
    the leg's measured delay (rounded to 1 ms)."""
    from nmes.analysis.metrics import result_metrics
    from nmes.experiments.components import knee_from_config
    from nmes.experiments.registry import build
    from nmes.experiments.studies.subjects import cohort, trial_disturbance
    from nmes.experiments.studies.trials import scenario, series
    from nmes.signals.disturbances import SumOfSinesDisturbance

    c = cohort(subject + 1, cohort_seed, legs=[(subject, "left")])
    delay = round(float(_leg_delays(c)[0]), 3)
    sec = {"sim": {"input_delay_s": delay}}
    sc = scenario(scenario_name, sec)
    if sc.controller.kind == "pd_comp":
        sc = scenario(scenario_name, {**sec, "controller": {"delay_s": delay}})
    over = {k: np.repeat(v, n_trials) for k, v in c.overrides.items()}
    built = build(sc, batch=n_trials, seed=seed, plant=knee_from_config(sc.plant, over))
    ds = [trial_disturbance(c, t + 1) for t in range(n_trials)]
    if ds[0] is not None:
        dist = SumOfSinesDisturbance(
            amplitudes=np.concatenate([d.amplitudes for d in ds]),
            omegas=np.concatenate([d.omegas for d in ds]),
            phases=np.concatenate([d.phases for d in ds]))
        built = dataclasses.replace(built, disturbance=dist)
    res = built.simulate()
    return {"delay_s": delay, "metrics": result_metrics(res, settle_s=built.settle_s),
            "label": c.labels[0], **series(res, 10)}
