"""Ch. 5.4 on the simulated two-link robot: Tables 5-1, 5-2, 5-3 and Figs. 5-2...5-4.

Gain protocol (ch. 5.4: "at a particular input delay value, the control gains were first
tuned for the PID/PD controllers with delay compensation and then compared with
traditional PID/PD controllers ... If the response exhibited a prolonged transient
response ..., the proportional gains were adjusted. If the response exhibited overshoot,
derivative gains were adjusted ... for each case of input delay (except at 1 ms), control
gains for the traditional PID/PD controllers were retuned (i.e., lowered) to avoid torque
saturation"):

1. The compensated controller is tuned at each delay in two passes over factors of the
   scenario gains of robot-pd-comp-100ms / robot-pid-comp-100ms: first the gain k_b /
   k_a (:data:`GRID`: overall scale x link-2 multiplier), then, at the best gain, the
   proportional factor of alpha / alpha1 (:data:`PROP`) and for the PID the integral
   factor of alpha2 (:data:`INTEG`). Of every setting tried at the delay, the completing
   one with the lowest summed RMS error is kept. At 100 ms, the delay of Tables 5-2 and
   5-3, every trial of those tables completed in the experiments, so the setting kept
   there (in both passes) is the best one for which they all complete as well
   (candidates in order of nominal RMS error). At 1 ms, where the dissertation compared
   the controllers without retuning, the setting kept is the best one with which the
   traditional controller completes too.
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
import warnings

import numpy as np

from nmes.units import DEG_PER_RAD

DELAYS_MS = (1, 2, 5, 10, 50, 100, 200)  # Table 5-1 [seed]
ROBUST_MS = 100  # the delay of Tables 5-2, 5-3 [seed]
PD_SCEN, PID_SCEN = "robot-pd-comp-100ms", "robot-pid-comp-100ms"
# Compensated gains, first pass: overall scale x link-2 multiplier of k_b / k_a.
GRID = tuple((a, b) for a in (0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0) for b in (0.5, 1.0, 2.0))
# Second pass, at the first pass's best gain: factors of alpha (PD) / alpha1 (PID), and of
# the PID's alpha2.
PROP = (0.25, 0.5, 1.0, 2.0, 4.0)
INTEG = (0.25, 1.0, 4.0, 16.0)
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


def _factors(scale):
    """A gain-setting row (or rows) (link-1 gain, link-2 gain, proportional, integral
    factor) split into the gain factors (..., 2) and the proportional and integral
    factors (..., 1)."""
    s = np.asarray(scale, dtype=float)
    if s.shape[-1:] != (4,):
        raise ValueError(f"gain setting: rows of 4 factors (link-1 gain, link-2 gain, "
                         f"proportional, integral), got shape {s.shape}")
    return s[..., :2], s[..., 2:3], s[..., 3:4]


def _comp_controller(kind, c, scale, assumed, B=None):
    """The compensated controller ``c`` with the gain setting(s) ``scale``: k_b (k_a)
    times the gain factors, alpha (alpha1) times the proportional factor and, for the
    PID, alpha2 times the integral factor."""
    from nmes.controllers.predictor import PDCompensated

    k, p, i = _factors(scale)
    if kind == "pd_comp":
        return PDCompensated(k_b=k * np.asarray(c.k_b), alpha=p * np.asarray(c.alpha),
                             B=c._B() if B is None else B, delay_s=assumed, dt=c.dt, n_out=2,
                             unit=c.unit, discretisation=c.discretisation)
    return dataclasses.replace(c, k_a=k * np.asarray(c.k_a), alpha1=p * np.asarray(c.alpha1),
                               alpha2=i * np.asarray(c.alpha2), delay_s=assumed)


def _trad_controller(family, c, scale, kp_scale, kd_scale):
    """The traditional PD / PID with the compensated gain settings ``scale`` (B, 4) and
    its Kp (with Ki, for the PID) and Kd lowered by ``kp_scale``, ``kd_scale`` (B, 1)."""
    from nmes.controllers.baseline import PD, PID, pid_like_compensated

    k, p, i = _factors(scale)
    sp, sd = np.asarray(kp_scale, float), np.asarray(kd_scale, float)
    if family == "pd":
        kb = k * np.asarray(c.k_b)  # (5-42) without its predictor: Kp = k_b alpha, Kd = k_b
        return PD(kp=sp * kb * (p * np.asarray(c.alpha)), kd=sd * kb, dt=c.dt, n_out=2,
                  unit=c.unit)
    base = pid_like_compensated(k * np.asarray(c.k_a), p * np.asarray(c.alpha1),
                                i * np.asarray(c.alpha2), dt=c.dt, n_out=2)
    return PID(kp=sp * base.kp, ki=sp * base.ki, kd=sd * base.kd, dt=c.dt, n_out=2,
               unit=c.unit)


def result_key(kind: str, d_ms: int, assumed_pct: int = 0, b_pct: int = 0) -> str:
    """The name of one robot result (controller, true delay, delay and B mismatch)."""
    return f"ch5/robot/{kind}/{d_ms}ms/delay{assumed_pct:+d}/B{b_pct:+d}"


def _rms(res, i) -> np.ndarray:
    """RMS error (deg) per link over the samples before the end (or the abort): the
    engine's streaming metric (``rms_error_deg_j1``, ``_j2``), not a second formula."""
    m = res.extras["metrics"][i]
    return np.array([m[f"rms_error_deg_j{j + 1}"] for j in range(2)])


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
        "rms_deg": np.full(2, np.inf) if aborted else _rms(res, i),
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
    # Over-estimating B (Table 5-2) raises lambda_max(k B dt) with it: for a high-gain
    # candidate the explicit sum's own loop is then unstable on purpose, the trial aborts
    # and the candidate counts as failing; the warning meant for users is not news here.
    from nmes.controllers.predictor import ExplicitSumUnstable

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExplicitSumUnstable)
        return _run(sc, build, ctrl, np.full(s.shape[0], ROBUST_MS / 1000.0))


def robot_family(*, family: str, delays_ms=DELAYS_MS, b_changes_pct=(), assumed_pcts=(),
                 series_at_ms: int = 50, every: int = 10, grid=GRID, prop=PROP, integ=INTEG,
                 trad_scales=TRAD_SCALES) -> dict:
    """Every robot trial of one controller family ("pd" or "pid") at once.

    Tables 5-1...5-3 are many short runs of the same robot that differ only in the true
    delay, the gains, the assumed delay or B; the simulator and the controllers take one
    of each per batch member, so the family runs as a few batches:

    1. the compensated controller (ch. 5.4: tuned first) with the gain grid ``grid`` at
       every delay, then the proportional (and for the PID the integral) factors
       ``prop`` x ``integ`` around each delay's best; at 100 ms with Tables 5-2 / 5-3
       asked for, the candidates in order of RMS error are run through those tables
       until one completes every trial;
    2. the traditional controller at every delay, from the compensated gains of that
       delay, Kp and Kd lowered independently (not at 1 ms);

    A gain setting is a row (link-1 gain factor, link-2 gain factor, proportional
    factor, integral factor) of the scenario's gains (:func:`_comp_controller`).
    Returns results by :func:`result_key`; the compensated record holds every setting
    tried at its delay (``"grid"``: the four factors, completed, summed RMS, and
    whether it completes every robustness trial: 1, 0, or NaN where not run), the
    traditional record its grid (``"trad_grid"``: kp_scale, kd_scale, completed, summed
    RMS). Every member is independent of its batch mates, so a result equals the same
    setting run alone.
    """
    if family not in ("pd", "pid"):
        raise ValueError(f"family: must be pd or pid (got {family!r})")
    comp = family + "_comp"
    sc, build = _base(comp, ROBUST_MS / 1000.0)
    c = build(sc, batch=1, seed=0).controller
    conds = _conditions(family, b_changes_pct, assumed_pcts)
    out: dict[str, dict] = {}

    # 1. the compensated controller: the gain grid, then the proportional / integral
    # factors around each delay's best gain
    g1 = [(a, a * b, 1.0, 1.0) for a, b in grid]
    first = _comp_stage(family, comp, sc, build, c, {d: g1 for d in delays_ms})
    failed: set = set()  # settings known to abort a robustness trial
    pick1 = {d: _pick(family, comp, sc, build, c, d, first[d], conds, {}, failed)
             for d in delays_ms}
    factors = [(p, i) for p in prop for i in (integ if family == "pid" else (1.0,))]
    around = {d: [(*pick1[d]["setting"][:2], p, i) for p, i in factors] for d in delays_ms}
    second = _comp_stage(family, comp, sc, build, c, around)
    chosen = {}
    for d_ms in delays_ms:
        cands = first[d_ms] + [x for x in second[d_ms] if x["setting"] not in
                               {y["setting"] for y in first[d_ms]}]
        best = _pick(family, comp, sc, build, c, d_ms, cands, conds, out, failed)
        chosen[d_ms] = np.array(best["setting"])
        res, i = best["res"], best["i"]
        r = _summary(res, i, scale=chosen[d_ms])
        r["grid"] = np.array([[*x["setting"], x["ok"], x["cost"],
                               _robust_mark(x["setting"], best["setting"], d_ms, conds, failed)]
                              for x in cands])
        if d_ms == series_at_ms:
            _add_series(r, res, i, every)
            if family == "pd":
                r.update(_pd_components(res, i, c, chosen[d_ms], d_ms / 1000.0, every))
        out[result_key(comp, d_ms)] = r
        if d_ms == 1:  # the traditional controller with the same gains, unretuned
            tr, ti = best["trad"]
            r = _summary(tr, ti, scale=chosen[1])
            r["trad_grid"] = np.array([[1.0, 1.0, tr.status[ti] == "completed",
                                        float(np.sum(_rms(tr, ti)))]])
            if series_at_ms == 1:
                _add_series(r, tr, ti, every)
            out[result_key(family, 1)] = r

    # 2. the traditional controller: Kp and Kd lowered independently, not at 1 ms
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


def _robust_mark(setting, kept, d_ms, conds, failed) -> float:
    """1 if ``setting`` completes every robustness trial (the kept one at 100 ms), 0 if
    it aborts one, NaN where that was not run."""
    if d_ms != ROBUST_MS or not conds:
        return np.nan
    if setting in failed:
        return 0.0
    return 1.0 if setting == kept else np.nan


def _comp_stage(family, comp, sc, build, c, settings):
    """The compensated controller with ``settings[d]`` (gain-setting rows) at each delay
    d (ms), one batch; settings whose explicit past-input sum is unstable in its own
    loop are left out. At 1 ms the traditional controller runs with each setting too,
    unretuned. Returns per delay a list of candidates (setting, batch, member, completed,
    summed RMS, and at 1 ms the traditional's (batch, member))."""
    rows = [(d, tuple(map(float, s))) for d, ss in settings.items() for s in ss
            if _own_gain(comp, c, s) < 1.0]
    g = np.array([s for _, s in rows])
    delay = np.array([d / 1000.0 for d, _ in rows])
    res = _run(sc, build, _comp_controller(comp, c, g, delay), delay)
    at1 = [k for k, (d, _) in enumerate(rows) if d == 1]
    trad = None
    if at1:
        n = len(at1)
        trad = _run(sc, build, _trad_controller(family, c, g[at1], np.ones((n, 1)),
                                                np.ones((n, 1))), np.full(n, 1e-3))
    out = {d: [] for d in settings}
    for k, (d, s) in enumerate(rows):
        done = res.status[k] == "completed"
        cand = {"setting": s, "res": res, "i": k, "ok": done,
                "cost": float(np.sum(_rms(res, k)))}
        if d == 1:
            cand["trad"] = (trad, at1.index(k))
        out[d].append(cand)
    return out


def _pick(family, comp, sc, build, c, d_ms, cands, conds, out, failed=None):
    """The kept candidate at one delay: the completing one with the lowest summed RMS; at
    1 ms the best with which the traditional controller completes too (unretuned); at
    100 ms with robustness conditions, the best that completes every one of them (its
    trials go into ``out``). None completes: the first candidate."""
    order = sorted((k for k, x in enumerate(cands) if x["ok"]),
                   key=lambda k: (cands[k]["cost"], k))
    if d_ms == 1:
        both = [k for k in order if cands[k]["trad"][0].status[cands[k]["trad"][1]]
                == "completed"]
        order = both or order
    if not order:
        return cands[0]
    if d_ms == ROBUST_MS and conds:
        g = np.array([x["setting"] for x in cands])
        k, _ = _robust_pick(family, comp, sc, build, c, g, order, conds, out, failed)
        return cands[k]
    return cands[order[0]]


def _own_gain(comp, c, scale) -> float:
    """lambda_max(k B dt) of a gain setting at q = 0 (the explicit sum needs < 1; the
    proportional and integral factors do not enter it)."""
    from nmes.controllers.predictor import own_loop_gain

    k = _factors(scale)[0] * np.asarray(c.k_b if comp == "pd_comp" else c.k_a)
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


def _robust_pick(family, comp, sc, build, c, g, order, conds, out, failed=None):
    """The first candidate (in ``order``) whose Table 5-2 / 5-3 trials all complete; its
    trials go into ``out``. ``failed``: settings (tuples) already known to abort one,
    skipped, and the ones found here added. When none does, the best nominal one is
    kept, its aborts recorded. Returns (index into g, number of candidates tried)."""
    failed = set() if failed is None else failed
    full, order = list(order), [k for k in order if tuple(g[k]) not in failed]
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
            failed.add(tuple(g[k]))
    if first is None:  # every candidate known to fail: the best one, run again
        return _robust_pick(family, comp, sc, build, c, g, full[:1], conds, out)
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


# Log-uniform ranges of the PID + compensator gain search at 100 ms (absolute values:
# k_a in N m s/rad, alpha1 and alpha2 in 1/s, per link); they span the base gains
# k_a = (25, 2.5), alpha1 = 10, alpha2 = 2 by a factor of 4-20 either way.
SEARCH_RANGES = {"k_a": ((5.0, 100.0), (0.5, 6.0)), "alpha1": ((1.0, 20.0), (1.0, 40.0)),
                 "alpha2": ((0.5, 20.0), (0.5, 40.0))}
SEARCH_ASSUMED_PCTS = (10, -10, 20, -20, 30, -30, 50, -50, 80, -80, 90, -90, 100)  # Table 5-3


def pid_gain_search(n: int = 160, seed: int = 0, *, ranges=SEARCH_RANGES,
                    assumed_pcts=SEARCH_ASSUMED_PCTS, chunk: int = 16,
                    progress: bool = False) -> list[dict]:
    """A random search beyond the study's grid for a PID + compensator gain that both
    completes every Table 5-3 trial at 100 ms and beats the traditional PID there.

    ``n`` settings are drawn log-uniformly from ``ranges`` (per link); each runs the
    nominal trial and every assumed-delay error of ``assumed_pcts`` at a 100 ms input
    delay. For the settings that complete all of them, the traditional PID with the same
    gains (:func:`~nmes.controllers.baseline.pid_like_compensated`, not retuned) runs the
    nominal trial too. Returns one record per setting (gains, "robust": completes every
    trial, "comp_rms_deg": nominal summed RMS over both links, "trad_status",
    "trad_rms_deg"), in the order drawn; ``seed`` makes it repeatable.
    """
    from tqdm import tqdm

    from nmes.controllers.baseline import pid_like_compensated
    from nmes.controllers.predictor import own_loop_gain

    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"n: a positive number of settings (got {n!r})")
    rng = np.random.default_rng(seed)
    draw = {k: np.exp(rng.uniform(np.log([lo for lo, _ in r]), np.log([hi for _, hi in r]),
                                  size=(n, 2))) for k, r in ranges.items()}
    sc, build = _base("pid_comp", ROBUST_MS / 1000.0)
    c = build(sc, batch=1, seed=0).controller
    X = c.inverse_inertia(np.zeros((1, 2)))[0]
    conds = _conditions("pid", (), (0, *assumed_pcts))
    recs = [{k: draw[k][j].copy() for k in draw} for j in range(n)]
    for r in recs:
        r.update(robust=False, comp_rms_deg=np.nan, trad_status="not run",
                 trad_rms_deg=np.nan, own_loop_gain=own_loop_gain(r["k_a"][None], X, c.dt))
    runnable = [j for j, r in enumerate(recs) if r["own_loop_gain"] < 1.0]
    m = len(conds)
    for at in tqdm(range(0, len(runnable), chunk), desc="pid gain search", unit="chunk",
                   disable=not progress):
        js = runnable[at:at + chunk]
        rep = {k: np.repeat(draw[k][js], m, axis=0) for k in draw}
        dp = np.tile([d for _, d in conds], len(js)) / 100.0
        ctrl = dataclasses.replace(c, k_a=rep["k_a"], alpha1=rep["alpha1"],
                                   alpha2=rep["alpha2"],
                                   delay_s=np.round(ROBUST_MS / 1000.0 * (1.0 + dp), 9))
        res = _run(sc, build, ctrl, np.full(len(js) * m, ROBUST_MS / 1000.0))
        for q, j in enumerate(js):
            rows = range(q * m, (q + 1) * m)
            recs[j]["robust"] = all(res.status[i] == "completed" for i in rows)
            if res.status[q * m] == "completed":  # conds[0] is the nominal trial
                recs[j]["comp_rms_deg"] = float(np.sum(_rms(res, q * m)))
    robust = [j for j in runnable if recs[j]["robust"]]
    if robust:
        trad = pid_like_compensated(draw["k_a"][robust], draw["alpha1"][robust],
                                    draw["alpha2"][robust], dt=c.dt, n_out=2)
        res = _run(sc, build, dataclasses.replace(trad, unit=c.unit),
                   np.full(len(robust), ROBUST_MS / 1000.0))
        for q, j in enumerate(robust):
            recs[j]["trad_status"] = str(res.status[q])
            if res.status[q] == "completed":
                recs[j]["trad_rms_deg"] = float(np.sum(_rms(res, q)))
    return recs
