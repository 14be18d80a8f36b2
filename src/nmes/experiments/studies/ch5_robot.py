"""Ch. 5.4 on the simulated two-link robot: Tables 5-1, 5-2, 5-3 and Figs. 5-2...5-4.

Gain protocol (ch. 5.4): the compensated controllers keep one set of gains (those of
the scenarios robot-pd-comp-50ms and robot-pid-comp-100ms, tuned in simulation); a
traditional controller starts from the same gains and, when a torque limit would abort
the trial, its gains are lowered - here by powers of two, the largest reduction
(1, 1/2, ..., 1/128) that completes is kept. All eight reductions run as one batch.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

DEG = 180.0 / np.pi
DELAYS_MS = (1, 2, 5, 10, 50, 100, 200)  # Table 5-1 [seed]
REDUCTIONS = tuple(2.0 ** -k for k in range(8))
PD_SCEN, PID_SCEN = "robot-pd-comp-50ms", "robot-pid-comp-100ms"


def _base(kind: str, delay_s: float):
    from nmes.experiments.registry import build
    from nmes.experiments.studies.trials import scenario

    name = PD_SCEN if kind.startswith("pd") else PID_SCEN
    sc = scenario(name, {"sim": {"input_delay_s": delay_s}})
    return sc, build


# Compensated-gain grid per delay: overall scale x link-2 multiplier (9 settings, one batch).
GRID = tuple((a, b) for a in (0.5, 1.0, 2.0) for b in (1.0, 2.0, 4.0))


def _comp_controller(kind, c, scale, assumed, B=None):
    from nmes.controllers.predictor import PDCompensated

    sc = np.asarray(scale, dtype=float)
    if kind == "pd_comp":
        return PDCompensated(k_b=sc * np.asarray(c.k_b), alpha=c.alpha,
                             B=c._B() if B is None else B, delay_s=assumed, dt=c.dt, n_out=2,
                             unit=c.unit)
    return dataclasses.replace(c, k_a=sc * np.asarray(c.k_a), delay_s=assumed)


@functools.lru_cache(maxsize=64)
def tuned_scale(kind: str, delay_s: float) -> tuple[float, float]:
    """Per-link gain scale of the compensated controller at this delay: the setting of
    :data:`GRID` with the lowest summed RMS error of the two links among trials that
    complete (ch. 5.4: gains were tuned for the compensated controllers first)."""
    sc, build = _base(kind, delay_s)
    built = build(sc, batch=len(GRID), seed=0)
    scales = np.array([[a, a * b] for a, b in GRID])
    ctrl = _comp_controller(kind, built.controller, scales, delay_s)
    with np.errstate(over="ignore", invalid="ignore"):
        res = dataclasses.replace(built, controller=ctrl).simulate()
    best, best_cost = 0, np.inf
    for i, st in enumerate(res.status):
        if st != "completed":
            continue
        cost = float(np.sum(np.sqrt(np.mean(res.error[i] ** 2, axis=0))))
        if cost < best_cost:
            best, best_cost = i, cost
    return float(scales[best, 0]), float(scales[best, 1])


def robot_trial(*, kind: str, delay_s: float, assumed_delay_s: float | None = None,
                B_change: float = 0.0, every: int = 10, components: bool = False) -> dict:
    """One robot trial. kind: "pd", "pd_comp", "pid", "pid_comp". ``assumed_delay_s``
    is the predictor's delay (default: the true one); ``B_change`` scales every element
    of B = M^-1(0) by (1 + B_change) (Table 5-2)."""
    from nmes.controllers.baseline import PD, pid_like_compensated
    from nmes.experiments.studies.trials import series

    sc, build = _base(kind, delay_s)
    assumed = delay_s if assumed_delay_s is None else assumed_delay_s
    built = build(sc, batch=1, seed=0)
    c = built.controller
    if kind not in ("pd", "pd_comp", "pid", "pid_comp"):
        raise ValueError(f"kind: must be pd, pd_comp, pid or pid_comp (got {kind!r})")
    scale = np.array(tuned_scale(kind if kind.endswith("_comp") else kind + "_comp", delay_s))
    if kind == "pd_comp":
        ctrl = _comp_controller(kind, c, scale, assumed, B=c._B() * (1.0 + B_change))
        batch = 1
    elif kind == "pid_comp":
        ctrl = _comp_controller(kind, c, scale, assumed)
        batch = 1
    elif kind == "pd":
        r = np.array(REDUCTIONS)[:, None]
        kb = r * (scale * np.asarray(c.k_b))[None, :]
        ctrl = PD(kp=kb * np.asarray(c.alpha), kd=kb, dt=c.dt, n_out=2, unit=c.unit)
        batch = len(REDUCTIONS)
    else:
        r = np.array(REDUCTIONS)[:, None]
        ctrl = pid_like_compensated(r * (scale * np.asarray(c.k_a))[None, :], c.alpha1,
                                    c.alpha2, dt=c.dt, n_out=2, unit=c.unit)
        batch = len(REDUCTIONS)
    built = dataclasses.replace(built, controller=ctrl, batch=batch)
    with np.errstate(over="ignore", invalid="ignore"):  # aborted members keep integrating
        res = built.simulate()
    done = [s == "completed" for s in res.status]
    pick = next((i for i, d in enumerate(done) if d), batch - 1)
    e = res.error[pick] * DEG  # (T, 2)
    end = int(res.end_index[pick])
    # An aborted trial's error up to the abort says nothing about tracking (the motion has
    # hardly started): it is reported as infinite RMS / peak error.
    aborted = res.status[pick] != "completed"
    out = {
        "status": res.status[pick],
        "aborted": aborted,
        "reduction": REDUCTIONS[pick] if batch > 1 else 1.0,
        "scale": scale,
        "rms_deg": np.full(2, np.inf) if aborted else np.sqrt(np.mean(e[:end] ** 2, axis=0)),
        "peak_deg": np.full(2, np.inf) if aborted else np.max(np.abs(e[:end]), axis=0),
    }
    if every:
        s = series(res, every)
        out.update(t=s["t"], q_des=s["q_des"], q=s["q"][pick], u=s["u"][pick],
                   end=int(s["end_index"][pick]))
    if components and kind == "pd_comp":
        out.update(_pd_components(ctrl, res, every))
    return out


def _pd_components(ctrl, res, every):
    """Replay the PD + compensator on the logged measurements: its PD part
    k_b (e1' + alpha e1) and its delay-compensating part -k_b B int u (Fig. 5-2)."""
    from nmes.controllers.base import Measurement

    T = int(res.end_index[0])
    st = ctrl.init(1, 0.0, None, res.q_des[0])
    pd = np.empty((T, 2))
    comp = np.empty((T, 2))
    nan = np.full((1, 2), np.nan)
    kb, al = np.asarray(ctrl.k_b), np.asarray(ctrl.alpha)
    for k in range(T):
        ref = res.q_des[k]
        e1 = ref[0] - res.q[0, k]
        pd[k] = kb * ((ref[1] - res.dq[0, k]) + al * e1)
        comp[k] = -kb * ctrl.predictor_term(st)[0]
        _, st = ctrl.step(st, k * ctrl.dt, ctrl.dt, Measurement(res.q[:, k], res.dq[:, k], nan),
                          ref)
    sl = slice(0, None, max(1, every))
    return {"pd_part": pd[sl], "comp_part": comp[sl]}
