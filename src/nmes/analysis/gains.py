"""Sufficient gain conditions of the dissertation's theorems, checked with margins.

Each check returns :class:`GainCheck` records (condition, equation, holds, margin, note)
that go into ``metrics.json``. ``margin`` is left side minus right side of the strict
inequality in the condition's own units (> 0 means it holds). The bounds (zeta, rho, ...)
are either given by the user or estimated numerically along the desired trajectory of a
simulated plant (:func:`check_built`); estimated bounds are sampled suprema, so a
condition that "holds" with estimated bounds is evidence, not proof. Conditions that
contain free analysis constants (omega, gamma of (5-18), (5-49); beta2 of (3-79); the
split k_s = k_s1 + k_s2 of (4-44)) are reduced to the existence of those constants.

    (3-20)  RISE, Theorem 1:       beta > zeta_Nd + zeta_Nd' / alpha2
    (3-79)  NN+RISE, Theorem 2:    beta1 > z1 + z2 + (z3 + z4) / alpha2,  beta2 > z5
                                   (with alpha2 - beta2 - 1 > 0 from (3-86))
    (4-44)  NN backstepping:       min(alpha, k_s1) > zeta2
    (5-18)  PID + compensator:     alpha1 > 1/2, alpha2 > 1 + zeta2^2 gamma^2 / 4,
                                   k_a^2 < 1 / (omega tau), omega gamma^2 > 2 tau
    (5-49)  PD + compensator:      alpha > b^2 gamma^2 / 4, omega gamma^2 > 2 tau,
                                   k_b3 > (2 eta m2 (k_b1 + k_b2) + omega k_b^2 tau)
                                          / (1 - 2 eta m2)
    (6-24)  RISE + DCAL:           beta > zeta_Nd + zeta_Nd' / alpha_n,
                                   alpha_{n-1}, alpha_n > 1/2

Not a theorem's condition but a discretisation's: for the explicit past-input sum of the
predictor controllers (their default form) the own loop is stable iff
lambda_max(k B dt) < 1 (k_b B for (5-42), k_a M^-1(q0) for (5-8));
:func:`explicit_sum` reports it (nmes.controllers.predictor).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from nmes.plants.base import RigidBodyPlant


@dataclass(frozen=True, slots=True)
class GainCheck:
    condition: str
    equation: str
    holds: bool
    margin: float
    note: str = ""

    def as_dict(self) -> dict:
        d = asdict(self)
        d["holds"] = bool(d["holds"])
        d["margin"] = float(d["margin"])
        return d


def _chk(condition, equation, lhs, rhs, note=""):
    m = float(np.min(np.asarray(lhs, float) - np.asarray(rhs, float)))
    return GainCheck(condition, equation, bool(m > 0), m, note)


def rise_3_20(beta, alpha2, zeta_Nd, zeta_Nd_dot, note="") -> list[GainCheck]:
    """Theorem 1 (3-20); k_s 'sufficiently large' is not checkable and is not reported."""
    return [
        _chk(
            "beta > zeta_Nd + zeta_Nd'/alpha2",
            "(3-20)",
            beta,
            zeta_Nd + zeta_Nd_dot / np.asarray(alpha2, float),
            note,
        )
    ]


def nn_rise_3_79(beta1, alpha2, z1, z2, z3, z4, z5, note="") -> list[GainCheck]:
    """Theorem 2 (3-79); beta2 is an analysis constant, so its condition becomes the
    existence of beta2 in (zeta5, alpha2 - 1) required by (3-79) and (3-86)."""
    a2 = np.asarray(alpha2, float)
    return [
        _chk("beta1 > z1 + z2 + (z3 + z4)/alpha2", "(3-79)", beta1, z1 + z2 + (z3 + z4) / a2, note),
        _chk("exists beta2: z5 < beta2 < alpha2 - 1", "(3-79)", a2 - 1.0, z5, note),
    ]


def backstepping_4_44(alpha, ks, zeta2, note="") -> list[GainCheck]:
    """Theorem 3 (4-44) with k_s1 -> k_s (any split k_s = k_s1 + k_s2, k_s2 > 0 small)."""
    return [_chk("min(alpha, k_s1) > zeta2", "(4-44)", min(float(alpha), float(ks)), zeta2, note)]


def pid_comp_5_18(alpha1, alpha2, k_a, tau, zeta2, note="") -> list[GainCheck]:
    """Theorem 4 (5-18). omega, gamma exist iff k_a^2 tau^2 zeta2^2 < 2 (alpha2 - 1):
    gamma^2 < 4 (alpha2 - 1) / zeta2^2 and omega < 1 / (k_a^2 tau) with omega gamma^2 > 2 tau."""
    a2 = np.asarray(alpha2, float)
    ka = np.max(np.abs(np.asarray(k_a, float)))
    return [
        _chk("alpha1 > 1/2", "(5-18)", alpha1, 0.5, note),
        _chk("alpha2 > 1", "(5-18)", a2, 1.0, note),
        _chk(
            "exists omega, gamma: 2 (alpha2 - 1) > k_a^2 tau^2 zeta2^2",
            "(5-18)",
            2.0 * (a2 - 1.0),
            ka**2 * tau**2 * zeta2**2,
            note,
        ),
    ]


def pd_comp_5_49(alpha, k_b, tau, b, eta_bar, m2, note="") -> list[GainCheck]:
    """Theorem 5 (5-49) and Remark 1. With k_b1, k_b2 -> 0 the constants exist iff
    1 - 2 eta m2 > 0 and 2 alpha (1 - 2 eta m2) > k_b tau^2 b^2."""
    kb = np.max(np.abs(np.asarray(k_b, float)))
    c = 1.0 - 2.0 * eta_bar * m2
    return [
        _chk("||B - M^-1||_inf < 1/(2 m2)  (Remark 1)", "(5-49)", 1.0, 2.0 * eta_bar * m2, note),
        _chk(
            "exists omega, gamma: 2 alpha (1 - 2 eta m2) > k_b tau^2 b^2",
            "(5-49)",
            2.0 * np.asarray(alpha, float) * c,
            kb * tau**2 * b**2,
            note,
        ),
    ]


def dcal_6_24(beta, alphas, zeta_Nd, zeta_Nd_dot, note="") -> list[GainCheck]:
    """Theorem 6 (6-24); the 'alpha' of the beta condition is read as alpha_n (the filter
    of r in (6-5), as in the proof of Appendix B)."""
    an1, an = float(alphas[-2]), float(alphas[-1])
    return [
        _chk("beta > zeta_Nd + zeta_Nd'/alpha_n", "(6-24)", beta, zeta_Nd + zeta_Nd_dot / an, note),
        _chk("alpha_{n-1} > 1/2", "(6-24)", an1, 0.5, note),
        _chk("alpha_n > 1/2", "(6-24)", an, 0.5, note),
    ]


def explicit_sum(lam: float, note="") -> list[GainCheck]:
    """The explicit past-input sum's own loop, z^d + c (z^(d-1) + ... + 1) per
    eigenvalue c of k B dt, has every root inside the unit circle iff c < 1."""
    return [_chk("lambda_max(k B dt) < 1 (explicit past-input sum)", "(5-8), (5-42)", 1.0,
                 lam, note)]


# ------------------------------------------------------------ bounds along q_d numerically


def feedforward_along(plant, reference, t, *, u_guess=20.0, iters=8) -> np.ndarray:
    """The input u_d(t) that makes q'' = q_d'' on the desired trajectory (T, m).

    For plants whose state is [q, q'] only (the ch. 2 knee without calcium dynamics,
    the robot); solved per sample by Newton's method with a finite-difference slope.
    This is the 'desired' input of (3-6) or (5-7) at zero error, from which N_d and its
    derivative are bounded.
    """
    refs = reference.sample_many(t)  # (T, 5, n)
    n, m = plant.n_q, plant.n_u
    x = np.concatenate([refs[:, 0, :], refs[:, 1, :]], axis=1)
    T = len(t)
    u = np.full((T, m), float(u_guess))
    w = np.zeros((T, n))
    tt = np.asarray(t, dtype=float)  # the plant laws are elementwise in t: one batch of T

    def accel(uu):
        return plant.derivative(tt, x, uu, w, x)[:, n: 2 * n]

    for _ in range(iters):
        f0 = accel(u)
        J = np.empty((T, n, m))
        for j in range(m):
            du = np.zeros(m)
            du[j] = 1e-3 * max(1.0, float(np.max(np.abs(u))))
            J[:, :, j] = (accel(u + du) - f0) / du[j]
        res = refs[:, 2, :] - f0
        u = u + (np.linalg.pinv(J) @ res[..., None])[..., 0]  # least squares per sample
    return u


def derivative_bounds(u: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    """sup |u'| and sup |u''| by differences on the grid (the zeta_Nd, zeta_Nd' of (3-16))."""
    du = np.gradient(u, t, axis=0)
    ddu = np.gradient(du, t, axis=0)
    return float(np.max(np.abs(du))), float(np.max(np.abs(ddu)))


def _grid(built, step=0.01):
    return np.arange(0.0, built.duration_s, step)


def _dcal_bounds(plant, reference, t):
    """N_d = W' + b^-1 d' of (6-19) along x_d for the built-in (6-43) example."""
    from nmes.plants.delayed import X1SqCosX2

    dyn = plant.dynamics
    r = reference.sample_many(t)
    rt = reference.sample_many(t - plant.tau_s)
    xd = np.concatenate([r[:, 0, :], r[:, 1, :]], axis=1)
    xdt = np.concatenate([rt[:, 0, :], rt[:, 1, :]], axis=1)
    _, th2 = dyn.theta()
    Y2 = np.array([X1SqCosX2().value(row)[0] for row in xd])
    W = (dyn.delta1(xd) + dyn.delta2(xdt) + dyn.g(xd, xdt) - r[:, 2, :]) / dyn.b
    W = W[:, 0] - Y2 @ th2 + np.array([dyn.d(tk)[0, 0] for tk in t]) / dyn.b
    return derivative_bounds(W, t)


def check_built(built) -> list[GainCheck]:
    """The sufficient conditions of the built scenario's controller, with bounds estimated
    along its desired trajectory. Controllers without a theorem return []."""
    from nmes.controllers.nn_backstepping import NNBackstepping
    from nmes.controllers.nn_rise import NNRise
    from nmes.controllers.predictor import PDCompensated, PIDCompensated
    from nmes.controllers.rise import Rise
    from nmes.controllers.rise_dcal import RiseDcal
    from nmes.plants.delayed import StateDelayedPlant

    c, plant, ref = built.controller, built.plant, built.reference
    t = _grid(built)
    note = "bounds estimated along q_d (sampled suprema)"
    if isinstance(c, RiseDcal) and isinstance(plant, StateDelayedPlant):
        z, zd = _dcal_bounds(plant, ref, t)
        return dcal_6_24(c.beta, c.alphas, z, zd, note)
    if isinstance(c, PIDCompensated):
        from nmes.controllers.predictor import own_loop_gain

        q = ref.sample_many(t)[:, 0, :]
        minv = c.inverse_inertia(q)
        z2 = float(np.max(np.abs(minv).sum(axis=2)))
        out = pid_comp_5_18(c.alpha1, c.alpha2, c.k_a, c.delay_s, z2, note)
        if c.discretisation == "explicit":
            lam = max(own_loop_gain(c.k_a, m, c.dt) for m in minv[:: max(1, len(q) // 200)])
            out += explicit_sum(lam, "largest along q_d")
        return out
    if isinstance(c, PDCompensated) and isinstance(plant, RigidBodyPlant):
        q = ref.sample_many(t)[:, 0, :]
        M = plant.inertia(q)
        m2 = float(np.max(np.linalg.eigvalsh(M)))
        Bm = c._B()
        eta = float(np.max(np.abs(Bm[None] - np.linalg.inv(M)).sum(axis=2)))
        b = float(np.max(np.abs(Bm).sum(axis=1)))
        out = pd_comp_5_49(c.alpha, c.k_b, c.delay_s, b, eta, m2, note)
        if c.discretisation == "explicit":
            out += explicit_sum(c.own_loop_gain())
        return out
    if isinstance(c, NNBackstepping):
        z2 = float(np.sqrt(c.W_B * c.U_B))
        return backstepping_4_44(
            c.alpha, c.ks, z2, "zeta2 ~ ||W~||_F ||U~||_F / 4 <= sqrt(W_B U_B) from (4-37)"
        )
    if isinstance(c, (Rise, NNRise)) and len(plant.state_names) == 2 * plant.n_q:
        tt = t[:: max(1, len(t) // 600)]
        ud = feedforward_along(plant, ref, tt)
        z, zd = derivative_bounds(ud, tt)
        if isinstance(c, Rise):
            return rise_3_20(c.beta, c.alpha2, z, zd, note)
        r = ref.sample_many(tt)
        dxd = np.linalg.norm(r[:, 1:4, 0], axis=1).max()
        ddxd = np.linalg.norm(r[:, 2:5, 0], axis=1).max()
        sw, su = np.sqrt(c.W_B), np.sqrt(c.U_B)
        z2 = 4 * 0.25 * sw * su * dxd  # |N_B1| + |N_B2| from (3-69), (3-70), ||sigma'|| <= 1/4
        z4 = 0.5 * sw * su * (ddxd + su * dxd**2)  # sigma'' <= 0.1 [estimate]
        z5 = 0.25**2 * dxd**2 * (c.gamma1 * su**2 + c.gamma2 * sw**2) * 2
        return nn_rise_3_79(
            c.beta,
            c.alpha2,
            z,
            z2,
            zd,
            z4,
            z5,
            note + "; zeta2, zeta4, zeta5 from the projection bounds",
        )
    return []
