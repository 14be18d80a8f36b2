"""Ch. 5.4 on the simulated two-link robot: Tables 5-1, 5-2, 5-3 and Figs. 5-2...5-4.

Gain protocol (ch. 5.4): the compensated controllers keep one set of gains (those of
the scenarios robot-pd-comp-50ms and robot-pid-comp-100ms, tuned in simulation); a
traditional controller starts from the same gains and, when a torque limit would abort
the trial, its gains are lowered - here by powers of two, the largest reduction
(1, 1/2, ..., 1/128) that completes is kept. Each controller family runs as a few
batches (:func:`robot_family`): the simulator takes one input delay per batch member and
the compensated controllers one assumed delay (and B) per member.
"""

from __future__ import annotations

import dataclasses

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


def result_key(kind: str, d_ms: int, assumed_pct: int = 0, b_pct: int = 0) -> str:
    """The name of one robot result (controller, true delay, delay and B mismatch)."""
    return f"ch5/robot/{kind}/{d_ms}ms/delay{assumed_pct:+d}/B{b_pct:+d}"


def _summary(res, i, *, reduction=1.0, scale=None) -> dict:
    e = res.error[i] * DEG  # (T, 2)
    end = int(res.end_index[i])
    # An aborted trial's error up to the abort says nothing about tracking (the motion has
    # hardly started): it is reported as infinite RMS / peak error.
    aborted = res.status[i] != "completed"
    return {
        "status": res.status[i],
        "aborted": aborted,
        "reduction": reduction,
        "scale": scale,
        "rms_deg": np.full(2, np.inf) if aborted else np.sqrt(np.mean(e[:end] ** 2, axis=0)),
        "peak_deg": np.full(2, np.inf) if aborted else np.max(np.abs(e[:end]), axis=0),
    }


def _add_series(out: dict, res, i: int, every: int) -> None:
    from nmes.experiments.studies.trials import series

    s = series(res, every)
    out.update(t=s["t"], q_des=s["q_des"], q=s["q"][i], u=s["u"][i], end=int(s["end_index"][i]))


def _run(sc, build, ctrl, delays_s):
    """One batch: member b has the physical input delay delays_s[b]."""
    d = np.asarray(delays_s, dtype=float)
    built = build(sc, batch=d.size, seed=0)
    built = dataclasses.replace(built, controller=ctrl, batch=d.size, input_delay_s=d)
    with np.errstate(over="ignore", invalid="ignore"):  # aborted members keep integrating
        return built.simulate()


def robot_family(*, family: str, delays_ms=DELAYS_MS, b_changes_pct=(), assumed_pcts=(),
                 series_at_ms: int = 50, every: int = 10) -> dict:
    """Every robot trial of one controller family ("pd" or "pid") at once.

    Tables 5-1...5-3 are many short runs of the same robot that differ only in the true
    delay, the gains, the assumed delay or B; the simulator and the controllers take one
    of each per batch member, so the family runs as four batches instead of ~40 trials:

    1. the compensated controller with the gain grid :data:`GRID` at every delay; the
       setting with the lowest summed RMS error among completed members is kept per delay
       (ch. 5.4: the compensated controllers were tuned first);
    2. the traditional controller at every delay with those gains scaled by
       :data:`REDUCTIONS` (the largest reduction that completes is kept);
    3. (pd) the compensated controller at 100 ms with each element of B = M^-1(0) scaled
       by (1 + change) (Table 5-2);
    4. the compensated controller at 100 ms with the assumed delay off by each percentage
       (Table 5-3).

    Returns results by :func:`result_key`. Every member is independent of its batch mates,
    so a result equals the same setting run alone.
    """
    from nmes.controllers.baseline import PD, pid_like_compensated

    if family not in ("pd", "pid"):
        raise ValueError(f"family: must be pd or pid (got {family!r})")
    comp = family + "_comp"
    sc, build = _base(comp, 0.1)
    c = build(sc, batch=1, seed=0).controller
    delays = [d / 1000.0 for d in delays_ms]
    out: dict[str, dict] = {}

    # 1. gain grid of the compensated controller, all delays in one batch
    grid = np.array([[a, a * b] for a, b in GRID])
    ng = len(grid)
    member_delay = np.repeat(delays, ng)
    scales = np.tile(grid, (len(delays), 1))
    res = _run(sc, build, _comp_controller(comp, c, scales, member_delay), member_delay)
    chosen = {}
    for j, d_ms in enumerate(delays_ms):
        best, best_cost = j * ng, np.inf
        for i in range(j * ng, (j + 1) * ng):
            if res.status[i] != "completed":
                continue
            cost = float(np.sum(np.sqrt(np.mean(res.error[i] ** 2, axis=0))))
            if cost < best_cost:
                best, best_cost = i, cost
        chosen[d_ms] = scales[best]
        r = _summary(res, best, scale=scales[best])
        if d_ms == series_at_ms:
            _add_series(r, res, best, every)
            if family == "pd":
                r.update(_pd_components(res, best, c, scales[best], delays[j], every))
        out[result_key(comp, d_ms)] = r

    # 2. the traditional controller, gains reduced until a trial completes
    red = np.array(REDUCTIONS)
    nr = len(red)
    member_delay = np.repeat(delays, nr)
    gain = np.concatenate([red[:, None] * chosen[d][None, :] for d in delays_ms])  # (7*8, 2)
    if family == "pd":
        kb = gain * np.asarray(c.k_b)
        ctrl = PD(kp=kb * np.asarray(c.alpha), kd=kb, dt=c.dt, n_out=2, unit=c.unit)
    else:
        ctrl = pid_like_compensated(gain * np.asarray(c.k_a), c.alpha1, c.alpha2, dt=c.dt,
                                    n_out=2, unit=c.unit)
    res = _run(sc, build, ctrl, member_delay)
    for j, d_ms in enumerate(delays_ms):
        idx = range(j * nr, (j + 1) * nr)
        pick = next((i for i in idx if res.status[i] == "completed"), idx[-1])
        r = _summary(res, pick, reduction=float(red[pick - j * nr]), scale=chosen[d_ms])
        if d_ms == series_at_ms:
            _add_series(r, res, pick, every)
        out[result_key(family, d_ms)] = r

    # 3., 4. mismatch of B and of the assumed delay at 100 ms, with the 100 ms gains
    if b_changes_pct or assumed_pcts:
        if 100 not in chosen:
            raise ValueError("the mismatch studies run at 100 ms: include it in delays_ms")
        scale = chosen[100]
    if b_changes_pct and family == "pd":
        ch = np.array(b_changes_pct, dtype=float) / 100.0
        Bs = c._B()[None, :, :] * (1.0 + ch)[:, None, None]
        ctrl = _comp_controller(comp, c, scale, 0.1, B=Bs)
        res = _run(sc, build, ctrl, np.full(ch.size, 0.1))
        for i, p in enumerate(b_changes_pct):
            out[result_key(comp, 100, 0, int(p))] = _summary(res, i, scale=scale)
    if assumed_pcts:
        assumed = np.array([round(0.1 * (1 + p / 100.0), 9) for p in assumed_pcts])
        ctrl = _comp_controller(comp, c, scale, assumed)
        res = _run(sc, build, ctrl, np.full(assumed.size, 0.1))
        for i, p in enumerate(assumed_pcts):
            out[result_key(comp, 100, int(p))] = _summary(res, i, scale=scale)
    return out


def _pd_components(res, i, c, scale, delay_s, every):
    """Member i's PD + compensator split into its PD part k_b (e1' + alpha e1) and its
    delay-compensating part -k_b B int_{t-tau}^t u (Fig. 5-2), from the logged
    measurements and commands. Computed directly, not by replaying the controller: the
    predictor's own loop u_k = k_b e2 - k_b B dt (u_k-1 + ... + u_k-d) has a root at
    s = 0 and, for these gains, an unstable one, so a replay driven by the logged
    measurements runs away from the logged commands on rounding differences alone."""
    ctrl = _comp_controller("pd_comp", c, scale, delay_s)
    T = int(res.end_index[i])
    d = ctrl.delay_samples
    kb, al, B = np.asarray(ctrl.k_b), np.asarray(ctrl.alpha), ctrl._B()
    ref = res.q_des[:T]  # (T, 5, 2)
    pd = kb * ((ref[:, 1] - res.dq[i, :T]) + al * (ref[:, 0] - res.q[i, :T]))
    u = res.u_cmd[i, :T]
    # int_{t_k - tau}^{t_k} u = dt (u_{k-1} + ... + u_{k-d}) for held commands
    csum = np.concatenate([np.zeros((1, 2)), np.cumsum(u, axis=0)])
    k = np.arange(T)
    window = csum[k] - csum[np.maximum(k - d, 0)]
    comp = -kb * (ctrl.dt * window @ B.T)
    sl = slice(0, None, max(1, every))
    return {"pd_part": pd[sl], "comp_part": comp[sl]}
