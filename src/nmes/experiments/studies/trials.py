"""Trial functions: module-level, pure functions of their (picklable) arguments.

Each returns a dict of plain numbers and numpy arrays: per-leg metrics and the time
series the figures need, decimated to ``every`` samples. Angles stay in radians here;
the analyses convert to degrees for tables and plots.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np

from nmes.analysis.metrics import result_metrics
from nmes.controllers.base import forwarded, law_step


def merge_sections(raw: dict, sections: dict | None) -> dict:
    """Lay ``sections`` (section -> values) over raw scenario data. A section whose
    ``kind`` differs replaces the old one whole; top-level scalars are replaced."""
    out = copy.deepcopy(raw)
    for sec, vals in (sections or {}).items():
        if not isinstance(vals, dict):
            out[sec] = vals
            continue
        old = out.get(sec)
        if isinstance(old, dict) and vals.get("kind", old.get("kind")) == old.get("kind"):
            out[sec] = {**old, **vals}
        else:
            out[sec] = dict(vals)
    return out


def scenario(name: str, sections: dict | None = None):
    from nmes.experiments.registry import load_raw, validate_scenario

    return validate_scenario(merge_sections(load_raw(name), sections))


def series(res, every: int, *, extra_states: tuple[str, ...] = ()) -> dict:
    """Decimated time series of every subject: t (T',), q_des (T', n), q (B, T', n),
    u (B, T', m) (computed command), plus named plant states (B, T')."""
    sl = slice(0, None, max(1, int(every)))
    out = {
        "t": res.t[sl],
        "q_des": res.q_des[sl, 0, :],
        "q": res.q[:, sl, :],
        "u": res.u_cmd[:, sl, :],
        "end_index": res.end_index // max(1, int(every)),
    }
    for name in extra_states:
        if name in res.state_names:
            out[name] = res.x[:, sl, res.state_names.index(name)]
    return out


def inner_law(b0, n, t, dt, Y, ref, G, S, U, scr):  # bound per wrapped controller
    raise NotImplementedError


def _pre_trial_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """V = V0 + the wrapped controller's V: G row 0 holds V0, the rest its gains."""
    inner_law(b0, n, t, dt, Y, ref, G[1:], S, U, scr)
    for c in range(U.shape[0]):
        for i in range(n):
            U[c, b0 + i] = U[c, b0 + i] + G[0, b0 + i]


@dataclass(frozen=True, slots=True, kw_only=True)
class PreTrialVoltage:
    """A voltage controller started from the pre-trial voltage V0 of ch. 3.4.4.

    "For each session, a pre-trial test was performed on each volunteer to find the
    appropriate initial voltage for the controller to reduce the initial transient
    error." V = V0 + V_inner, i.e. for RISE (3-17) / NN+RISE (3-56) the integral starts
    at nu(0) = V0 instead of 0. V0 is per leg, ``(B, 1)``. The law wraps the inner
    controller's law (one compiled function per inner law).
    """

    inner: Any
    v0: np.ndarray  # V, (B, 1)
    dt = forwarded("inner", "dt")
    n_out = forwarded("inner", "n_out")
    unit = forwarded("inner", "unit")
    needs_acceleration = forwarded("inner", "needs_acceleration")
    scratch_rows = forwarded("inner", "scratch_rows")

    @property
    def law(self):
        from nmes.engine import jit

        return jit.compose(_pre_trial_law, inner_law=self.inner.law)

    def features(self, refs):
        return self.inner.features(refs)

    def gains(self, batch: int) -> np.ndarray:
        v0 = np.broadcast_to(np.asarray(self.v0, dtype=float).reshape(-1), (batch,))
        return np.ascontiguousarray(np.concatenate([v0[None, :], self.inner.gains(batch)]))

    def init(self, batch, t0, y0, ref0):
        return self.inner.init(batch, t0, y0, ref0)

    def step(self, state, t, dt, y, ref):
        return law_step(self, state, t, dt, y, ref)


def pre_trial_voltage(plant) -> np.ndarray:
    """V0 per leg (B, 1): the leg's motor threshold, the highest voltage that leaves it
    at rest (V_min of (4-6) at the trial's pulse). The pre-trial test is modelled as a
    slow amplitude ramp stopped when the leg begins to lift: the controller then starts
    where the muscle responds instead of integrating through the dead zone below it."""
    from nmes.plants.muscle import threshold_voltage

    return np.atleast_1d(np.asarray(threshold_voltage(plant.muscle), dtype=float))[:, None]


def knee_trial(*, scenario_name: str, sections: dict | None = None, cohort: dict | None = None,
               seed: int = 0, settle_s: float | None = None, every: int = 10,
               input_delay_s: float | None = None, trial: int = 0,
               pre_trial: bool = False, charge_gain: float | None = None) -> dict:
    """One trial of a knee scenario on a cohort of legs (all legs in one batched call).

    ``cohort`` = {"n_subjects", "seed", "legs"} (see :func:`subjects.cohort`); None runs
    the scenario's default subject. ``seed`` is the trial seed: sensor noise (when the
    scenario's encoder has any) is drawn from it. With a cohort and a spasticity-like
    disturbance in the scenario, the disturbance is the population's trial ``trial`` of
    each leg, scaled so that the median leg has the scenario's ``rms_nm``.
    ``pre_trial`` starts the controller from each leg's pre-trial voltage
    (:class:`PreTrialVoltage`). ``charge_gain`` g (a sensitivity, cohorts only) divides
    each leg's V_min and V_max by g: the recruitment curve over g V, as a pulse-charge
    (Weiss) law would make it at another pulse width (:func:`muscle.weiss_gain`).
    """
    import dataclasses

    from nmes.experiments.components import knee_from_config
    from nmes.experiments.registry import build
    from nmes.experiments.studies.subjects import cohort as make_cohort
    from nmes.experiments.studies.subjects import trial_disturbance

    sc = scenario(scenario_name, sections)
    if input_delay_s is not None:
        sc = sc.model_copy(update={"sim": sc.sim.model_copy(update={"input_delay_s":
                                                                    input_delay_s})})
    dist = None
    if cohort is not None:
        c = make_cohort(**cohort)
        over = dict(c.overrides)
        if charge_gain is not None:
            over["V_min"], over["V_max"] = over["V_min"] / charge_gain, over["V_max"] / charge_gain
        plant = knee_from_config(sc.plant, over)
        labels = list(c.labels)
        if sc.disturbance is not None and sc.disturbance.kind == "spasticity":
            dist = trial_disturbance(c, trial, rms_nm=sc.disturbance.rms_nm)
    else:
        plant, labels = None, ["default"]
    built = build(sc, batch=len(labels), seed=seed, plant=plant)
    if dist is not None:
        built = dataclasses.replace(built, disturbance=dist)
    if pre_trial:
        v0 = np.broadcast_to(pre_trial_voltage(built.plant), (len(labels), 1)).copy()
        built = dataclasses.replace(built, controller=PreTrialVoltage(inner=built.controller,
                                                                      v0=v0))
    res = built.simulate()
    settle = built.settle_s if settle_s is None else settle_s
    return {
        "labels": labels,
        "pre_trial_v": (built.controller.v0[:, 0].copy() if pre_trial else None),
        "metrics": result_metrics(res, settle_s=settle),
        "status": list(res.status),
        "input_unit": res.input_unit,
        **series(res, every, extra_states=("fatigue", "activation")),
    }


def scenario_trial(*, scenario_name: str, sections: dict | None = None, seed: int = 0,
                   batch: int = 1, every: int = 10, settle_s: float | None = None,
                   keep_states: bool = False) -> dict:
    """One trial of any scenario with its own plant (robot, state-delayed example)."""
    from nmes.experiments.registry import build

    sc = scenario(scenario_name, sections)
    built = build(sc, batch=batch, seed=seed)
    res = built.simulate()
    settle = built.settle_s if settle_s is None else settle_s
    out = {
        "metrics": result_metrics(res, settle_s=settle),
        "status": list(res.status),
        "input_unit": res.input_unit,
        **series(res, every),
    }
    if keep_states:
        out["x"] = res.x[:, :: max(1, every), :]
    return out
