"""Ch. 5.4 on the simulated two-link robot: Tables 5-1, 5-2, 5-3 and Figs. 5-2...5-4.

Gain protocol (ch. 5.4: "at a particular input delay value, the control gains were first
tuned for the PID/PD controllers with delay compensation and then compared with
traditional PID/PD controllers ... for each case of input delay (except at 1 ms), control
gains for the traditional PID/PD controllers were retuned (i.e., lowered) to avoid torque
saturation"):

1. The compensated controller is tuned at each delay on a grid (:data:`GRID`: overall
   scale x link-2 multiplier of the scenario gains of robot-pd-comp-100ms /
   robot-pid-comp-100ms); the completing setting with the lowest summed RMS error is
   kept. At 100 ms, the delay of Tables 5-2 and 5-3, every trial of those tables
   completed in the experiments, so the setting kept there is the best one for which
   they all complete as well (candidates in order of nominal RMS error).
   At 1 ms, where the dissertation compared the controllers without retuning, the
   setting kept is the best one with which the traditional controller completes too.
2. The traditional controller starts from the compensated gains of its delay; except at
   1 ms, its proportional and derivative gains are lowered independently
   (:data:`TRAD_SCALES` each, a 2-D grid, then a factor-of-2 refinement around the best;
   the PID's Ki follows Kp) and the completing setting with the lowest summed RMS error
   is kept.

Grid settings for which the explicit past-input sum is unstable in its own loop
(lambda_max(k B dt) >= 1 at q = 0, :mod:`nmes.controllers.predictor`) are left out.

Each controller family runs as a few batches (:func:`robot_family`): the simulator takes
one input delay per batch member and the compensated controllers one assumed delay, B
and gain per member.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from nmes.units import DEG_PER_RAD

DELAYS_MS = (1, 2, 5, 10, 50, 100, 200)  # Table 5-1 [seed]
ROBUST_MS = 100  # the delay of Tables 5-2, 5-3 [seed]
PD_SCEN, PID_SCEN = "robot-pd-comp-100ms", "robot-pid-comp-100ms"
# Compensated-gain grid per delay: overall scale x link-2 multiplier (one batch).
GRID = tuple((a, b) for a in (0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0) for b in (0.5, 1.0, 2.0))
# Traditional retuning: Kp and Kd each lowered by these factors, independently (a 2-D
# grid), then refined by factors of 2 around the best completing pair.
TRAD_SCALES = tuple(4.0 ** -k for k in range(5))
ROBUST_CHUNK = 2  # candidates checked against Tables 5-2, 5-3 per batch


def _base(kind: str, delay_s: float):
    from nmes.experiments.registry import build
    from nmes.experiments.studies.trials import scenario

    name = PD_SCEN if kind.startswith("pd") else PID_SCEN
    sc = scenario(name, {"sim": {"input_delay_s": delay_s}})
    return sc, build


def _comp_controller(kind, c, scale, assumed, B=None):
    from nmes.controllers.predictor import PDCompensated

    sc = np.asarray(scale, dtype=float)
    if kind == "pd_comp":
        return PDCompensated(k_b=sc * np.asarray(c.k_b), alpha=c.alpha,
                             B=c._B() if B is None else B, delay_s=assumed, dt=c.dt, n_out=2,
                             unit=c.unit, discretisation=c.discretisation)
    return dataclasses.replace(c, k_a=sc * np.asarray(c.k_a), delay_s=assumed)


def _trad_controller(family, c, scale, kp_scale, kd_scale):
    """The traditional PD / PID with the compensated gains ``scale`` (B, 2) and its Kp
    (with Ki, for the PID) and Kd lowered by ``kp_scale``, ``kd_scale`` (B, 1)."""
    from nmes.controllers.baseline import PD, PID, pid_like_compensated

    sc = np.asarray(scale, dtype=float)
    sp, sd = np.asarray(kp_scale, float), np.asarray(kd_scale, float)
    if family == "pd":
        kb = sc * np.asarray(c.k_b)  # (5-42) without its predictor: Kp = k_b alpha, Kd = k_b
        return PD(kp=sp * kb * np.asarray(c.alpha), kd=sd * kb, dt=c.dt, n_out=2, unit=c.unit)
    base = pid_like_compensated(sc * np.asarray(c.k_a), c.alpha1, c.alpha2, dt=c.dt, n_out=2)
    return PID(kp=sp * base.kp, ki=sp * base.ki, kd=sd * base.kd, dt=c.dt, n_out=2,
               unit=c.unit)


def result_key(kind: str, d_ms: int, assumed_pct: int = 0, b_pct: int = 0) -> str:
    """The name of one robot result (controller, true delay, delay and B mismatch)."""
    return f"ch5/robot/{kind}/{d_ms}ms/delay{assumed_pct:+d}/B{b_pct:+d}"


def _rms(res, i) -> np.ndarray:
    """RMS error (deg) per link over the samples before the end (or the abort)."""
    end = int(res.end_index[i])
    return np.sqrt(np.mean((res.err_deg[i, :end]) ** 2, axis=0))


def _summary(res, i, *, kp_scale=1.0, kd_scale=1.0, scale=None) -> dict:
    e = res.err_deg[i]  # (T, 2)
    end = int(res.end_index[i])
    # An aborted trial's error up to the abort says nothing about tracking (the motion has
    # hardly started): it is reported as infinite RMS / peak error, and no claim may hold
    # through it (studies.base.require_completed).
    aborted = res.status[i] != "completed"
    return {
        "status": res.status[i],
        "aborted": aborted,
        "kp_scale": float(kp_scale),
        "kd_scale": float(kd_scale),
        "scale": scale,
        "rms_deg": np.full(2, np.inf) if aborted else np.sqrt(np.mean(e[:end] ** 2, axis=0)),
        "peak_deg": np.full(2, np.inf) if aborted else np.max(np.abs(e[:end]), axis=0),
        "end_s": float(res.t[min(end, res.t.size - 1)]),
    }


def _add_series(out: dict, res, i: int, every: int) -> None:
    from nmes.experiments.studies.trials import series

    s = series(res, every)
    out.update(t=s["t"], q_des=s["q_des"], q=s["q"][i], u=s["u"][i], end=int(s["end_index"][i]))


class _Batch:
    """A simulation result with its error in degrees computed once (``error`` is a
    property that recomputes the whole (B, T, n) array on each access)."""

    def __init__(self, res):
        self.res = res
        self.err_deg = res.error * DEG_PER_RAD
        self.status, self.end_index, self.t = res.status, res.end_index, res.t

    def __getattr__(self, name):
        return getattr(self.res, name)


def _run(sc, build, ctrl, delays_s):
    """One batch: member b has the physical input delay delays_s[b]."""
    d = np.asarray(delays_s, dtype=float)
    built = build(sc, batch=d.size, seed=0)
    built = dataclasses.replace(built, controller=ctrl, batch=d.size, input_delay_s=d)
    with np.errstate(over="ignore", invalid="ignore"):  # aborted members keep integrating
        return _Batch(built.simulate())


def best_completed(status, cost) -> int | None:
    """Index of the lowest cost among completed members, None when none completed."""
    ok = [i for i, s in enumerate(status) if s == "completed" and np.isfinite(cost[i])]
    return min(ok, key=lambda i: (cost[i], i)) if ok else None


def _conditions(family, b_changes_pct, assumed_pcts):
    """Tables 5-2, 5-3 at 100 ms as (B change %, delay error %); -100 % is not one: it is
    no compensation at all, the traditional controller's Table 5-1 result."""
    conds = [(int(p), 0) for p in b_changes_pct if family == "pd" and p != 0]
    conds += [(0, int(p)) for p in assumed_pcts if p != -100]
    return conds


def _robust_batch(family, comp, sc, build, c, scales, conds):
    """The robustness trials for each gain setting in ``scales`` (one batch)."""
    n = len(conds)
    s = np.repeat(np.asarray(scales, float), n, axis=0)
    bp = np.tile([b for b, _ in conds], len(scales)) / 100.0
    dp = np.tile([d for _, d in conds], len(scales)) / 100.0
    assumed = np.round(ROBUST_MS / 1000.0 * (1.0 + dp), 9)
    B = None
    if family == "pd":
        B = c._B()[None, :, :] * (1.0 + bp)[:, None, None]
    ctrl = _comp_controller(comp, c, s, assumed, B=B)
    return _run(sc, build, ctrl, np.full(s.shape[0], ROBUST_MS / 1000.0))


def robot_family(*, family: str, delays_ms=DELAYS_MS, b_changes_pct=(), assumed_pcts=(),
                 series_at_ms: int = 50, every: int = 10, grid=GRID,
                 trad_scales=TRAD_SCALES) -> dict:
    """Every robot trial of one controller family ("pd" or "pid") at once.

    Tables 5-1...5-3 are many short runs of the same robot that differ only in the true
    delay, the gains, the assumed delay or B; the simulator and the controllers take one
    of each per batch member, so the family runs as a few batches:

    1. the compensated controller with the gain grid at every delay (ch. 5.4: tuned
       first); at 100 ms with Tables 5-2 / 5-3 asked for, the candidates in order of RMS
       error are run through those tables until one completes every trial;
    2. the traditional controller at every delay, from the compensated gains of that
       delay, Kp and Kd lowered independently (not at 1 ms);

    Returns results by :func:`result_key`, plus per delay the traditional grid
    (``"trad_grid"``: kp_scale, kd_scale, completed, summed RMS) in the traditional record.
    Every member is independent of its batch mates, so a result equals the same setting
    run alone.
    """
    if family not in ("pd", "pid"):
        raise ValueError(f"family: must be pd or pid (got {family!r})")
    comp = family + "_comp"
    sc, build = _base(comp, ROBUST_MS / 1000.0)
    c = build(sc, batch=1, seed=0).controller
    delays = [d / 1000.0 for d in delays_ms]
    conds = _conditions(family, b_changes_pct, assumed_pcts)
    out: dict[str, dict] = {}

    # 1. gain grid of the compensated controller, all delays in one batch
    g = np.array([[a, a * b] for a, b in grid if _own_gain(comp, c, (a, a * b)) < 1.0])
    ng = len(g)
    member_delay = np.repeat(delays, ng)
    scales = np.tile(g, (len(delays), 1))
    res = _run(sc, build, _comp_controller(comp, c, scales, member_delay), member_delay)
    one_ms = None
    if 1 in delays_ms:  # the traditional controller with each grid setting, unretuned
        one_ms = _run(sc, build, _trad_controller(family, c, g, np.ones((ng, 1)),
                                                  np.ones((ng, 1))), np.full(ng, 1e-3))
    chosen = {}
    for j, d_ms in enumerate(delays_ms):
        idx = list(range(j * ng, (j + 1) * ng))
        cost = [float(np.sum(_rms(res, i))) for i in idx]
        status = [res.status[i] for i in idx]
        order = sorted((k for k in range(ng) if status[k] == "completed"),
                       key=lambda k: (cost[k], k))
        if d_ms == 1:
            both = [k for k in order if one_ms.status[k] == "completed"]
            order = both or order
        pick = order[0] if order else 0
        if d_ms == ROBUST_MS and conds and order:
            pick, _ = _robust_pick(family, comp, sc, build, c, g, order, conds, out)
        chosen[d_ms] = g[pick]
        best = idx[pick]
        r = _summary(res, best, scale=g[pick])
        r["grid"] = np.array([[*g[k], status[k] == "completed", cost[k]] for k in range(ng)])
        if d_ms == series_at_ms:
            _add_series(r, res, best, every)
            if family == "pd":
                r.update(_pd_components(res, best, c, g[pick], delays[j], every))
        out[result_key(comp, d_ms)] = r

    # 2. the traditional controller: Kp and Kd lowered independently, not at 1 ms
    if one_ms is not None:
        k = int(np.flatnonzero((g == chosen[1]).all(axis=1))[0])
        r = _summary(one_ms, k, scale=chosen[1])
        r["trad_grid"] = np.array([[1.0, 1.0, one_ms.status[k] == "completed",
                                    float(np.sum(_rms(one_ms, k)))]])
        if series_at_ms == 1:
            _add_series(r, one_ms, k, every)
        out[result_key(family, 1)] = r
    later = [d for d in delays_ms if d != 1]
    ts = np.array(trad_scales, dtype=float)
    coarse = [(a, b) for a in ts for b in ts]
    tried = {d: {} for d in later}  # (kp, kd) -> (batch, member)
    _trad_batch(family, sc, build, c, chosen, {d: coarse for d in later}, tried)
    fine = {}
    for d in later:
        best = _best_pair(tried[d])
        if best is not None:  # factor-of-2 neighbours of the best pair, never above 1
            fine[d] = [(min(best[0] * x, 1.0), min(best[1] * y, 1.0)) for x in (0.5, 1, 2)
                       for y in (0.5, 1, 2)]
            fine[d] = [p for p in dict.fromkeys(fine[d]) if p not in tried[d]]
    if any(fine.values()):
        _trad_batch(family, sc, build, c, chosen, fine, tried)
    for d_ms in later:
        pair = _best_pair(tried[d_ms]) or coarse[0]  # none completes: the first, aborted
        bres, i = tried[d_ms][pair]
        r = _summary(bres, i, kp_scale=pair[0], kd_scale=pair[1], scale=chosen[d_ms])
        r["trad_grid"] = np.array([[a, b, br.status[m] == "completed",
                                    float(np.sum(_rms(br, m)))]
                                   for (a, b), (br, m) in tried[d_ms].items()])
        if d_ms == series_at_ms:
            _add_series(r, bres, i, every)
        out[result_key(family, d_ms)] = r
    if ROBUST_MS in chosen and -100 in [int(p) for p in assumed_pcts]:
        # Table 5-3's -100 % row: no compensation at all = Table 5-1's traditional result
        out[result_key(comp, ROBUST_MS, -100)] = out[result_key(family, ROBUST_MS)]
    return out


def _own_gain(comp, c, scale) -> float:
    """lambda_max(k B dt) of a grid setting at q = 0 (the explicit sum needs < 1)."""
    from nmes.controllers.predictor import own_loop_gain

    k = np.asarray(scale, float) * np.asarray(c.k_b if comp == "pd_comp" else c.k_a)
    X = c._B() if comp == "pd_comp" else c.inverse_inertia(np.zeros((1, 2)))[0]
    return own_loop_gain(k, X, c.dt)


def _trad_batch(family, sc, build, c, chosen, pairs, tried):
    """Run the traditional controller for ``pairs[d]`` (kp_scale, kd_scale) at each delay
    d (ms) in one batch; record (batch, member) in ``tried[d]``."""
    rows = [(d, p) for d, ps in pairs.items() for p in ps]
    if not rows:
        return
    ctrl = _trad_controller(family, c, np.array([chosen[d] for d, _ in rows]),
                            np.array([[p[0]] for _, p in rows]),
                            np.array([[p[1]] for _, p in rows]))
    res = _run(sc, build, ctrl, np.array([d / 1000.0 for d, _ in rows]))
    for i, (d, p) in enumerate(rows):
        tried[d][p] = (res, i)


def _best_pair(tried_d):
    """The (kp_scale, kd_scale) with the lowest summed RMS among completed members."""
    items = list(tried_d.items())
    k = best_completed([br.status[m] for _, (br, m) in items],
                       [float(np.sum(_rms(br, m))) for _, (br, m) in items])
    return None if k is None else items[k][0]


def _robust_pick(family, comp, sc, build, c, g, order, conds, out):
    """The first candidate (in ``order``) whose Table 5-2 / 5-3 trials all complete; its
    trials go into ``out``. When none does, the best nominal one is kept, its aborts
    recorded. Returns (index into g, number of candidates tried)."""
    first = None
    tried = 0
    for at in range(0, len(order), ROBUST_CHUNK):
        cand = order[at:at + ROBUST_CHUNK]
        res = _robust_batch(family, comp, sc, build, c, g[cand], conds)
        n = len(conds)
        for m, k in enumerate(cand):
            tried += 1
            recs = {cond: _summary(res, m * n + i, scale=g[k]) for i, cond in enumerate(conds)}
            if first is None:
                first = (k, recs)
            if all(r["status"] == "completed" for r in recs.values()):
                _store_robust(out, comp, recs)
                return k, tried
    k, recs = first
    _store_robust(out, comp, recs)
    return k, tried


def _store_robust(out, comp, recs):
    for (bp, dp), r in recs.items():
        out[result_key(comp, ROBUST_MS, dp, bp)] = r


def _pd_components(res, i, c, scale, delay_s, every):
    """Member i's PD + compensator split into its PD part k_b (e1' + alpha e1) and its
    delay-compensating part -k_b B int_{t-tau}^t u (Fig. 5-2), from the logged
    measurements and commands (computed directly rather than by replaying the
    controller, so no rounding can feed back through the predictor's own loop)."""
    ctrl = _comp_controller("pd_comp", c, scale, delay_s)
    T = int(res.end_index[i])
    d = ctrl.assumed_delay_samples
    kb, al, B = np.asarray(ctrl.k_b), np.asarray(ctrl.alpha), ctrl._B()
    ref = res.q_des[:T]  # (T, 5, 2)
    pd = kb * ((ref[:, 1] - res.dq[i, :T]) + al * (ref[:, 0] - res.q[i, :T]))
    u = res.u_cmd[i, :T]
    # explicit form: int_{t_k - tau}^{t_k} u = dt (u_{k-1} + ... + u_{k-d}), held commands
    csum = np.concatenate([np.zeros((1, 2)), np.cumsum(u, axis=0)])
    k = np.arange(T)
    window = csum[k] - csum[np.maximum(k - d, 0)]
    comp = -kb * (ctrl.dt * window @ B.T)
    sl = slice(0, None, max(1, every))
    return {"pd_part": pd[sl], "comp_part": comp[sl]}
