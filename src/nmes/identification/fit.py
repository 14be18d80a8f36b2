"""Least-squares identification of the knee model from recordings.

The residuals are model angle minus measured angle (rad) at every ``stride``-th sample
of the fitted segments. Starts (the base values and draws around them) are screened in
one batched run; the best is refined by scipy's ``least_squares`` (trust-region
reflective, bounded, log coordinates for positive parameters) and then by damped
Gauss-Newton steps with several damping factors tried in one batched run. A refined fit
whose residual stays above the recordings' own noise (:func:`noise_floor`; a local
minimum, typically along the k1-k3 valley of (2-3)) sends the next-best start to be
refined too, until one reaches it, two end at the same cost (the floor is then the
model's) or the starts run out. Every
Jacobian is a forward difference whose columns are one batched engine run. The delay is
continuous in those passes (the held amplitude shifted by cubic interpolation), then
profiled over whole samples, as the engine delays, with the rest refitted at each and
polished to convergence at the best.
Uncertainty is the Gauss-Newton covariance s^2 (J^T J)^-1 (the delay's from the
profile's curvature); from it come the standard errors, 95 % intervals (transformed
back from log coordinates), correlations and the identifiability warnings. The
held-out segments are predicted, never fitted.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from nmes.errors import ConfigError
from nmes.identification import model as mdl
from nmes.units import DEG_PER_RAD

REL_SE_WARN = 0.5  # a relative standard error above this: poorly determined
# A fit whose residual RMS exceeds the noise floor by more than this factor has not found
# the minimum that explains the data down to the sensor's noise: at the global minimum
# the recovery study's fits sit at 1.00-1.01 times the floor, the local minima it found
# at 1.19-1.25 (subjects 14 and 42 of seed 2024, thresholds 43-45 V).
FLOOR_FACTOR = 1.05
# Damped Gauss-Newton steps after the trust-region pass, at most (each stops once a step
# gains less than 1e-7 of the cost). In the 50-subject recovery study 14 fits used more
# than 12; with up to 40 two of them ended at lower cost (subject 14: residual RMS
# 0.0520 -> 0.0515 deg, the noise floor; 16: 0.05153 -> 0.05151), and the fit of the
# benchmark's subject, which stops sooner, is unchanged (562 candidate runs).
POLISH_STEPS = 40
CORR_WARN = 0.95
Z95 = 1.959963984540054


@dataclass
class FitResult:
    names: list
    z: np.ndarray
    values: dict  # name -> estimate (SI units of PARAMS, delay in s)
    se: dict
    ci95: dict
    corr: np.ndarray
    corr_names: list
    warnings: list
    rms_fit_deg: float
    r2: float
    prediction: list  # per recording: {"recording", "rms_deg", "samples"} of held-out parts
    prediction_rms_deg: float | None
    n_residuals: int
    evaluations: int
    seconds: float
    starts: list = field(default_factory=list)
    predicted: list = field(default_factory=list)  # (T_dec,) rad per recording, at the fit


class _Counter:
    def __init__(self):
        self.runs = 0
        self.candidates = 0


def check_excitation(recordings, names) -> None:
    """Refuse (one line, exit 2) a parameter the recordings cannot say anything about."""
    span = max(float(np.ptp(r.q)) for r in recordings) * DEG_PER_RAD
    if span < 1.0:
        raise ConfigError("recording", f"the angle moves {span:.2f} deg at most: nothing to fit "
                                       "(no excitation)")
    stim = [n for n in names if mdl.PARAMS[n][3] != "passive"]
    amp_span = max(float(np.ptp(r.amplitude)) for r in recordings)
    if stim and amp_span < 1.0:
        raise ConfigError("--params", f"{', '.join(stim)}: the stimulation amplitude never "
                                      f"changes (span {amp_span:.2f} V): no excitation for them")
    fat = [n for n in names if mdl.PARAMS[n][3] == "fatigue"]
    if fat:
        longest = max(_longest_on(r) for r in recordings)
        if longest < 20.0:
            raise ConfigError("--params", f"{', '.join(fat)}: no sustained stimulation (the "
                                          f"longest is {np.floor(longest * 100) / 100:.2f} s, "
                                          "need >= 20 s, e.g. the "
                                          "id-sustained protocol): no excitation for fatigue")


def _longest_on(rec) -> float:
    """Longest stretch (s) with the amplitude above half its maximum."""
    on = rec.amplitude > 0.5 * max(float(np.max(rec.amplitude)), 1e-9)
    best = run = 0
    for v in on:
        run = run + 1 if v else 0
        best = max(best, run)
    return best * rec.dt


def noise_floor(recordings) -> float:
    """The recordings' white measurement noise (rad): the standard deviation of the
    angle's second differences over sqrt(6) (for white noise var(d2 q) = 6 sigma^2),
    pooled over recordings. At 1 kHz the motion's own second difference (q'' dt^2) is
    far below an encoder's noise, so this is the residual RMS a right model reaches;
    at low sample rates the motion inflates it, and fewer starts are refined, not more."""
    d2 = np.concatenate([np.diff(np.asarray(r.q, float), 2) for r in recordings])
    return float(np.std(d2) / np.sqrt(6.0))


def _residuals(problem, preds, which="fit"):
    meas = mdl.measured(problem)
    masks = problem.fit_masks if which == "fit" else problem.holdout_masks
    parts = []
    for p, m, mk in zip(preds, meas, masks):
        parts.append((p - m[None, :])[:, mk])
    return np.concatenate(parts, axis=1)  # (B, N)


def fit(problem: mdl.Problem, *, starts: int = 4, refine: int = 1, seed: int = 0,
        max_nfev: int = 25, polish: int = POLISH_STEPS, progress=None) -> FitResult:
    """Fit ``problem``; see the module doc."""
    from scipy.optimize import least_squares

    t_start = time.perf_counter()
    names = list(problem.names)
    p = len(names)
    cnt = _Counter()

    def resid(Z):
        cnt.runs += 1
        cnt.candidates += Z.shape[0]
        return _residuals(problem, mdl.predict(problem, Z))

    lo, hi = mdl.z_bounds(names)
    inner_lo, inner_hi = lo + 1e-9, hi - 1e-9

    def base_value(n):
        return problem.base_delay_s if n == mdl.DELAY else getattr(problem.base, n)

    z0 = np.clip([float(mdl.to_z(n, base_value(n))) for n in names], inner_lo, inner_hi)
    # Starts: the base values and draws around them (log-normal 30 %, or 10 % of the range).
    rng = np.random.default_rng(seed)
    scale = np.array([0.3 if mdl.PARAMS[n][0] == "log" else 0.1 * (mdl.PARAMS[n][2]
                                                                   - mdl.PARAMS[n][1])
                      for n in names])
    Z0 = np.vstack([z0] + [np.clip(z0 + scale * rng.standard_normal(p), inner_lo, inner_hi)
                           for _ in range(max(starts, 1) - 1)])
    if mdl.DELAY in names:  # the starts' delays from a coarse grid (one batched run)
        # Start k takes the k-th best grid delay: with the rest at the base values the grid
        # minimum can lie a sample-step away from the truth, and a fit started there may
        # settle where the calcium rate w makes up for the wrong delay (the recovery
        # study's subject 14: 84 ms with w +11 % for 76 ms, 1.3 times the noise floor).
        i = names.index(mdl.DELAY)
        grid = np.arange(0.02, 0.1601, 0.01)
        Zg = np.repeat(z0[None, :], grid.size, axis=0)
        Zg[:, i] = grid
        by_cost = grid[np.argsort(np.sum(resid(Zg) ** 2, axis=1))]
        Z0[:, i] = by_cost[np.arange(len(Z0)) % grid.size]
    costs = 0.5 * np.sum(resid(Z0) ** 2, axis=1)
    ranked = [int(i) for i in np.argsort(costs)]
    n_min = max(1, min(refine, len(Z0)))
    start_log = [{"initial_cost": float(c)} for c in costs]
    # the cost a fit down to the noise would have: 0.5 N (factor sigma)^2
    n_res = sum(int(np.count_nonzero(m)) for m in problem.fit_masks)
    floor_cost = 0.5 * n_res * (FLOOR_FACTOR * noise_floor(problem.recordings)) ** 2

    def fun(z):
        return resid(z[None, :])[0]

    def jac(z):
        Zp, step = _perturbed(z, hi)
        R = resid(np.vstack([z[None, :], Zp]))
        return ((R[1:] - R[0][None, :]) / step[:, None]).T

    best, ends = None, []
    for k, i in enumerate(ranked):
        # enough: the minimum count refined, and either down to the noise or two starts
        # ending at the same cost (then the floor is the model's, not a local minimum)
        if k >= n_min and (best.cost <= floor_cost or _repeated(ends)):
            break
        sol = least_squares(fun, Z0[i], jac=jac, bounds=(lo, hi), method="trf",
                            x_scale="jac", max_nfev=max_nfev, xtol=1e-10, ftol=1e-10)
        z_end, cost_end, lm = _levenberg_marquardt(resid, sol.x, lo, hi, polish)
        start_log[int(i)]["nfev"] = int(sol.nfev)
        start_log[int(i)]["status"] = int(sol.status)  # scipy's: 0 max_nfev, 1-4 converged
        start_log[int(i)]["lm_steps"] = lm
        if lm:
            sol.x, sol.cost = z_end, cost_end
        start_log[int(i)]["final_cost"] = float(sol.cost)
        ends.append(float(sol.cost))
        if progress:
            progress(k + 1, len(ranked))
        if best is None or sol.cost < best.cost:
            best = sol
    z = best.x
    profile = None
    if mdl.DELAY in names:
        i, dt = names.index(mdl.DELAY), problem.recordings[0].dt
        if best.cost > floor_cost:  # maybe the delay-calcium valley: look further along it
            z = _wide_delay(resid, z, float(best.cost), lo, hi, i, dt, polish)
        z, profile = _profile_delay(resid, z, lo, hi, i, dt)
        # The profile refits the rest at each delay with a few passes only; at the chosen
        # delay they are polished to convergence, as the continuous pass was (the 50-
        # subject study: stopped after the profile's passes, the calcium rate w sat
        # 0.45 standard errors below the truth on average, the peak force 0.31).
        z, _, _ = _levenberg_marquardt(resid, z, lo, hi, polish, fixed=i)
    return _statistics(problem, resid, z, names, cnt, t_start, start_log, profile)


def _repeated(costs, rel: float = 0.01) -> bool:
    """Two refined starts ended within ``rel`` of the lowest cost."""
    c = sorted(costs)
    return len(c) >= 2 and c[1] <= c[0] * (1.0 + rel)


def _levenberg_marquardt(resid, z, lo, hi, steps: int, fixed: int | None = None):
    """Levenberg-Marquardt steps from ``z``, several damping factors tried at once (one
    batched engine run per step). The trust-region passes crawl along the valley of the
    delay and the calcium rate (both delay the onset) and along the k1-k3 direction of
    (2-3); damped steps of every size from one Jacobian cross them. ``fixed``: the index
    of a parameter held where it is (the profiled delay)."""
    lams = np.array([1e-8, 1e-6, 1e-4, 1e-2, 1.0])
    free = np.ones(z.size, bool)
    if fixed is not None:
        free[fixed] = False
    done = 0
    cost = None
    for _ in range(steps):
        Zp, step = _perturbed(z, hi)
        R = resid(np.vstack([z[None, :], Zp[free]]))
        r = R[0]
        cost = 0.5 * float(r @ r) if cost is None else cost
        J = ((R[1:] - r[None, :]) / step[free][:, None]).T  # the free columns
        A, g = J.T @ J, J.T @ r
        D = np.diag(np.maximum(np.diag(A), 1e-300))
        dz = np.stack([-np.linalg.solve(A + lam * D, g) for lam in lams])
        if fixed is None:
            Zc = np.clip(z[None, :] + dz, lo, hi)
        else:
            Zc = np.repeat(z[None, :], lams.size, axis=0)
            Zc[:, free] += dz
            Zc = np.clip(Zc, lo, hi)
        c = 0.5 * np.sum(resid(Zc) ** 2, axis=1)
        j = int(np.argmin(c))
        if not c[j] < cost:
            break
        improved = (cost - c[j]) / cost
        z, cost = Zc[j], float(c[j])
        done += 1
        if improved < 1e-7:
            break
    return z, cost, done


def _lm_candidates(J, r, z, free, lo, hi, lams):
    """Damped Gauss-Newton candidates (one per damping factor) moving only ``free``."""
    Jf = J[:, free]
    A, g = Jf.T @ Jf, Jf.T @ r
    D = np.diag(np.maximum(np.diag(A), 1e-300))
    out = np.repeat(z[None, :], len(lams), axis=0)
    for k, lam in enumerate(lams):
        out[k, free] += -np.linalg.solve(A + lam * D, g)
    return np.clip(out, lo, hi)


def _profile_delay(resid, z, lo, hi, idx: int, dt: float, half: int = 1, steps: int = 2,
                   moves: int = 3):
    """The delay as the engine has it, whole samples: the profile cost of the delays
    within ``half`` samples of the estimate, the other parameters refitted at each
    (batched damped Gauss-Newton, ``steps`` passes), and the best; while the best lies at
    the window's edge, the window moves to centre on it (at most ``moves`` times).
    Interpolating the held amplitude between samples (as the continuous fit does) is not
    physical: its cost ripples within a sample and leaves the delay biased by a fraction
    of one, with the calcium rate compensating; the profile removes that. Returns
    (z, profile dict)."""
    n_lo = int(np.ceil(lo[idx] / dt - 1e-9))
    n_hi = int(np.floor(hi[idx] / dt + 1e-9))
    done: dict[int, tuple[float, np.ndarray]] = {}  # whole-sample delay -> (cost, z)
    centre, zc = int(round(z[idx] / dt)), z
    for _ in range(moves + 1):
        ns = [n for n in range(centre - half, centre + half + 1)
              if n_lo <= n <= n_hi and n not in done]
        if ns:
            Zs, costs = _profile_points(resid, zc, lo, hi, idx, np.array(ns) * dt, steps)
            done.update({n: (float(c), zk) for n, c, zk in zip(ns, costs, Zs)})
        best = min(done, key=lambda n: done[n][0])
        at_edge = (best == min(done) and best > n_lo) or (best == max(done) and best < n_hi)
        if not at_edge:
            break
        centre, zc = best, done[best][1]
    ns = sorted(done)
    k = ns.index(min(done, key=lambda n: done[n][0]))
    return done[ns[k]][1], {"delays_s": [n * dt for n in ns],
                            "costs": [done[n][0] for n in ns], "best": k}


def _wide_delay(resid, z, cost: float, lo, hi, idx: int, dt: float, polish: int,
                offsets=(-10, -8, -6, -4, -2, 2, 4, 6, 8, 10), steps: int = 3):
    """For a fit that ended above the noise floor: the profile cost at delays 2-10
    samples either side (the rest refitted, ``steps`` batched damped Gauss-Newton passes);
    from a lower point, Levenberg-Marquardt again. The continuous passes and the
    +-1-sample profile stay in the valley where a wrong delay is made up by the calcium
    rate w (the recovery study's subjects 14 and 42: 83-84 ms with w +10 % for 75-76 ms);
    this crosses to the next. Returns the better z."""
    n0 = int(round(z[idx] / dt))
    ns = [n0 + k for k in offsets if lo[idx] <= (n0 + k) * dt <= hi[idx]]
    if not ns:
        return z
    Zs, costs = _profile_points(resid, z, lo, hi, idx, np.array(ns) * dt, steps)
    k = int(np.argmin(costs))
    if not costs[k] < cost:
        return z
    z2, c2, _ = _levenberg_marquardt(resid, Zs[k], lo, hi, polish)
    return z2 if c2 < cost else z


def _profile_points(resid, z, lo, hi, idx: int, delays, steps: int):
    """The other parameters refitted at each fixed ``delays`` (s), from ``z``: ``steps``
    passes of batched damped Gauss-Newton. Returns (Zs, costs)."""
    lams = np.array([1e-6, 1e-4, 1e-2, 1.0])
    free = np.ones(z.size, bool)
    free[idx] = False
    Zs = np.repeat(z[None, :], len(delays), axis=0)
    Zs[:, idx] = delays
    p = z.size
    costs = None
    for _ in range(steps):
        pts, steps_ = [], []
        for zk in Zs:
            Zp, st = _perturbed(zk, hi)
            pts.append(np.vstack([zk[None, :], Zp[free]]))
            steps_.append(st[free])
        R = resid(np.vstack(pts)).reshape(len(delays), 1 + int(free.sum()), -1)
        c_now = 0.5 * np.sum(R[:, 0] ** 2, axis=1)
        cands = []
        for k in range(len(delays)):
            J = np.zeros((R.shape[2], p))
            J[:, free] = ((R[k, 1:] - R[k, 0][None, :]) / steps_[k][:, None]).T
            cands.append(_lm_candidates(J, R[k, 0], Zs[k], free, lo, hi, lams))
        C = 0.5 * np.sum(resid(np.vstack(cands)) ** 2, axis=1).reshape(len(delays), lams.size)
        new = np.array(cands)[np.arange(len(delays)), np.argmin(C, axis=1)]
        better = C.min(axis=1) < c_now
        Zs[better] = new[better]
        costs = np.where(better, C.min(axis=1), c_now)
        if not better.any():
            break
    return Zs, costs


def _profile_se(profile, s2):
    """(delay, standard error, warnings) from the profile: SSE(d) = SSE_min + (d - d^)^2
    s^2 / se^2 near the minimum, the curvature from the best delay and its neighbours."""
    d = np.asarray(profile["delays_s"])
    c = 2.0 * np.asarray(profile["costs"])  # SSE
    k = profile["best"]
    warn = []
    if k == 0 or k == d.size - 1:
        warn.append("delay_s: the best whole-sample delay is at the edge of its profile")
        return float(d[k]), float("inf"), warn
    h = d[k + 1] - d[k]
    curv = (c[k + 1] - 2.0 * c[k] + c[k - 1]) / (h * h)  # d^2 SSE / dd^2 = 2 s^2 / se^2
    se = float(np.sqrt(2.0 * s2 / curv)) if curv > 0 else float("inf")
    # a whole-sample delay is known to +- half a sample at best
    return float(d[k]), max(se, h / np.sqrt(12.0)), warn


def _perturbed(z, hi):
    """Forward-difference points (p, p) and their steps (backward at an upper bound)."""
    h = 1e-4 * np.maximum(1.0, np.abs(z))
    Zp = z[None, :] + np.diag(h)
    over = np.diag(Zp) > hi
    Zp[over, over] = z[over] - h[over]
    return Zp, np.diag(Zp) - z


def _statistics(problem, resid, z, names, cnt, t_start, start_log, profile=None) -> FitResult:
    lo, hi = mdl.z_bounds(names)
    Zp, step = _perturbed(z, hi)
    if profile is not None:  # the delay is whole samples: its column is not a derivative
        keep = [n != mdl.DELAY for n in names]
        Zp, step = Zp[keep], step[keep]
    Z = np.vstack([z[None, :], Zp])
    preds = mdl.predict(problem, Z)
    cnt.runs += 1
    cnt.candidates += Z.shape[0]
    R = _residuals(problem, preds)
    r0 = R[0]
    J = ((R[1:] - r0[None, :]) / step[:, None]).T
    cnames = [n for n in names if profile is None or n != mdl.DELAY]
    N = r0.size
    k = J.shape[1]
    sse = float(r0 @ r0)
    s2 = sse / max(N - k, 1)
    JTJ = J.T @ J
    cov = s2 * np.linalg.pinv(JTJ)
    se_c = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se_c, se_c)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    values, se, ci, warnings = {}, {}, {}, []
    zc = z if profile is None else z[[n != mdl.DELAY for n in names]]
    for i, n in enumerate(cnames):
        zi = float(zc[i])
        v = float(mdl.from_z(n, zi))
        if mdl.PARAMS[n][0] == "log":
            s = v * float(se_c[i])
            c = [float(np.exp(zi - Z95 * se_c[i])), float(np.exp(zi + Z95 * se_c[i]))]
        else:
            s = float(se_c[i])
            c = [v - Z95 * s, v + Z95 * s]
        values[n], se[n], ci[n] = v, s, c
        lo_i, hi_i = mdl.z_bounds([n])
        if abs(zi - lo_i[0]) < 1e-6 or abs(zi - hi_i[0]) < 1e-6:
            warnings.append(f"{n}: at the bound of its range ({mdl.PARAMS[n][1]:g}.."
                            f"{mdl.PARAMS[n][2]:g} {mdl.PARAMS[n][4]}); not determined")
    # Parameters the data do not determine: no effect, a large relative error, or a
    # correlation so strong that only a combination is determined.
    norms = np.sqrt(np.diag(JTJ))
    for i, n in enumerate(cnames):
        v = values[n]
        rel = se[n] / abs(v) if v else np.inf
        if norms[i] < 1e-12 * max(1.0, norms.max()):
            warnings.append(f"{n}: the recordings do not depend on it (no excitation)")
        elif rel > REL_SE_WARN:
            warnings.append(f"{n}: poorly determined (standard error {100 * rel:.0f} % of the "
                            "estimate)")
        for j in range(i + 1, len(cnames)):
            if abs(corr[i, j]) > CORR_WARN:
                warnings.append(f"{n} and {cnames[j]}: correlation {corr[i, j]:+.3f}; the data "
                                "determine a combination of them better than each")
    if profile is not None:
        d, sd, warn = _profile_se(profile, s2)
        values[mdl.DELAY], se[mdl.DELAY] = d, sd
        ci[mdl.DELAY] = [d - Z95 * sd, d + Z95 * sd]
        warnings += warn
        k = len(cnames)
        full = np.zeros((k + 1, k + 1))  # the delay's row: profiled, so no correlations
        full[:k, :k] = corr
        full[k, k] = 1.0
        corr = full
        cnames = [*cnames, mdl.DELAY]
    floor = noise_floor(problem.recordings)
    rms = float(np.sqrt(sse / max(N, 1)))
    if rms > FLOOR_FACTOR * floor:
        warnings.append(f"residual RMS {rms * DEG_PER_RAD:.4f} deg is {rms / floor:.2f} times "
                        f"the recordings' noise ({floor * DEG_PER_RAD:.4f} deg): a local "
                        "minimum or a model that does not explain the data (more --starts)")
    meas = mdl.measured(problem)
    allfit = np.concatenate([m[mk] for m, mk in zip(meas, problem.fit_masks)])
    sst = float(np.sum((allfit - allfit.mean()) ** 2))
    r2 = 1.0 - sse / sst if sst > 0 else float("nan")
    pred_rows = []
    tot, cnt_h = 0.0, 0
    for rec, pr, m, mk in zip(problem.recordings, preds, meas, problem.holdout_masks):
        if mk.any():
            e = (pr[0] - m)[mk]
            pred_rows.append({"recording": rec.name, "samples": int(mk.sum()),
                              "rms_deg": float(np.sqrt(np.mean(e**2)) * DEG_PER_RAD)})
            tot += float(e @ e)
            cnt_h += int(mk.sum())
    return FitResult(
        names=names, z=z, values=values, se=se, ci95=ci,
        corr=corr, corr_names=cnames, warnings=warnings,
        rms_fit_deg=float(np.sqrt(sse / N) * DEG_PER_RAD), r2=r2, prediction=pred_rows,
        prediction_rms_deg=float(np.sqrt(tot / cnt_h) * DEG_PER_RAD) if cnt_h else None,
        n_residuals=int(N), evaluations=cnt.candidates, seconds=time.perf_counter() - t_start,
        starts=start_log, predicted=[pr[0] for pr in preds])


def make_problem(recordings, base, names, *, base_delay_s: float,
                 holdout_fraction: float = 0.2, holdout_recordings=(),
                 stride_s: float = 0.01) -> mdl.Problem:
    """The fit problem: the last ``holdout_fraction`` of each fitted recording and every
    recording in ``holdout_recordings`` (indices) are held out."""
    recs = tuple(recordings)
    dts = {round(r.dt, 12) for r in recs}
    if len(dts) > 1:
        raise ConfigError("recording", f"all recordings must share one sample period (got "
                                       f"{', '.join(f'{d:g}' for d in sorted(dts))} s)")
    if not 0.0 <= holdout_fraction < 0.9:
        raise ConfigError("--holdout", f"must be in [0, 0.9) (got {holdout_fraction})")
    dt = recs[0].dt
    stride = max(1, int(round(stride_s / dt)))
    fit_m, hold_m = [], []
    for i, r in enumerate(recs):
        n = (r.T + stride - 1) // stride
        if i in holdout_recordings:
            fit_m.append(np.zeros(n, bool))
            hold_m.append(np.ones(n, bool))
            continue
        cut = int(round(n * (1.0 - holdout_fraction)))
        f = np.arange(n) < cut
        fit_m.append(f)
        hold_m.append(~f)
    if not any(m.any() for m in fit_m):
        raise ConfigError("--holdout", "nothing is left to fit")
    return mdl.Problem(recordings=recs, base=base, names=tuple(names),
                       base_delay_s=base_delay_s, stride=stride, fit_masks=tuple(fit_m),
                       holdout_masks=tuple(hold_m))
