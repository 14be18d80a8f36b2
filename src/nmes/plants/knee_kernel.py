"""The knee model's right-hand side in one fused function, for speed.

The per-equation functions of :mod:`nmes.plants.muscle` and :mod:`nmes.plants.knee`
are the readable reference; this module evaluates the same terms in a single pass
over a packed parameter vector, so that the identical source runs vectorised under
numpy (``p`` of shape ``(N_PARAMS, B)``) and compiled per subject under numba (``p`` of
shape ``(N_PARAMS,)``). A unit test keeps the two forms equal.
"""

from __future__ import annotations

import numpy as np

from nmes.plants.knee import G

# Packed parameter layout (knee then muscle). Order is part of the kernel ABI.
FIELDS = (
    "m", "l", "I_com", "load_mass", "load_radius", "load_change_kg", "load_change_time_s",
    "load_change_ramp_s", "k1", "k2", "k3", "B1", "B2", "B3", "stop_extension",
    "stop_flexion", "stop_stiffness", "stop_damping",
    "F_max", "l_opt", "l_0", "l_k", "b", "c1", "c2", "c3", "c4", "v_max", "eta2_min",
    "arm_0", "arm_1", "pennation_0", "V_min", "V_max", "w", "phi_min", "T_f", "T_r",
)  # fmt: skip
IDX = {name: i for i, name in enumerate(FIELDS)}
N_PARAMS = len(FIELDS)
(M, L, I_COM, LOAD, RADIUS, DLOAD, T_LOAD, RAMP, K1, K2, K3, B1, B2, B3, STOP_EXT, STOP_FLX,
 STOP_K, STOP_B, F_MAX, L_OPT, L_0, L_K, BW, C1, C2, C3, C4, V_MAX_VEL, ETA2_MIN, ARM_0,
 ARM_1, PEN_0, V_MIN, V_MAX, W_CA, PHI_MIN, T_F, T_R) = range(N_PARAMS)  # fmt: skip


def pack(knee_params, muscle_params, batch: int) -> np.ndarray:
    """Packed ``(N_PARAMS, B)`` float array from the two parameter dataclasses."""
    out = np.empty((N_PARAMS, batch))
    for i, name in enumerate(FIELDS):
        src = knee_params if hasattr(knee_params, name) else muscle_params
        out[i] = np.broadcast_to(np.asarray(getattr(src, name), dtype=float), (batch,))
    return out


def load_and_inertia(t, p):
    """(J, gravity coefficient) at time t, with the smoothstep load change of Fig. 3-6."""
    s = np.minimum(np.maximum((t - p[T_LOAD]) / p[RAMP], 0.0), 1.0)
    s = s * s * (3.0 - 2.0 * s)
    load = p[LOAD] + p[DLOAD] * s
    J = p[I_COM] + p[M] * p[L] * p[L] + load * p[RADIUS] * p[RADIUS]
    gc = (p[M] * p[L] + load * p[RADIUS]) * G
    return J, gc


def recruitment(u, p):
    """sat[u] of (4-6)."""
    return np.minimum(np.maximum((u - p[V_MIN]) / (p[V_MAX] - p[V_MIN]), 0.0), 1.0)


def acceleration(t, q, dq, act, w, p):
    """q'' of the physical form of (2-1) for activation ``act`` in [0, 1] and torque w."""
    J, gc = load_and_inertia(t, p)
    qk = 0.5 * np.pi - q
    lf = p[L_0] + p[L_K] * qk
    lbar = lf / p[L_OPT]
    eta1 = np.exp(-(((lbar - 1.0) / p[BW]) ** 2))  # (4-3)
    v = -p[L_K] * dq / p[V_MAX_VEL]
    eta2 = np.maximum(p[C1] * np.arctan(p[C2] * v + p[C3]) + p[C4], p[ETA2_MIN])  # (4-4)
    arm = p[ARM_0] + p[ARM_1] * qk * np.exp(-2.0 * qk * qk)
    sp = p[L_OPT] * np.sin(p[PEN_0]) / lf
    cos_a = np.sqrt(1.0 - np.minimum(sp * sp, 0.99))
    tau = arm * p[F_MAX] * eta1 * eta2 * cos_a * act  # (2-5), (2-6), (4-2)
    m_e = -p[K1] * np.exp(-p[K2] * q) * (q - p[K3])  # (2-3)
    m_g = -gc * np.sin(q)  # (2-2)
    m_v = p[B1] * np.tanh(-p[B2] * dq) - p[B3] * dq  # (2-4)
    pen = np.maximum(q - p[STOP_EXT], 0.0) + np.minimum(q - p[STOP_FLX], 0.0)
    m_stop = -p[STOP_K] * pen - p[STOP_B] * dq * (pen != 0.0)
    return (tau + m_e + m_g + m_v + m_stop + w) / J


def calcium_rate(x, u, p):
    """x' of the calcium dynamics (4-5) for one subject (scalars): _rhs's out[2]."""
    return 0.5 * p[W_CA] * (recruitment(u, p) - x)


def fatigue_rate(x, phi, p):
    """phi' of the fatigue dynamics (4-7) for one subject (scalars): _rhs's out[3]."""
    return (p[PHI_MIN] - phi) * x / p[T_F] + (1.0 - phi) * (1.0 - x) / p[T_R]


def _rhs(t, x, u, w, p, calcium, fatigue, out):
    """Per-subject state derivative (numba path); same terms as KneePlant.derivative."""
    out[0] = x[1]
    if calcium:
        act = x[2] * x[3] if fatigue else x[2]
        out[2] = 0.5 * p[W_CA] * (recruitment(u, p) - x[2])
        if fatigue:
            out[3] = (p[PHI_MIN] - x[3]) * x[2] / p[T_F] + (1.0 - x[3]) * (1.0 - x[2]) / p[T_R]
    else:
        act = recruitment(u, p)
    out[1] = acceleration(t, x[0], x[1], act, w, p)


def _advance(t, x, u, w, h, nsub, p, calcium, fatigue):
    """RK4 over ``nsub`` steps of ``h`` for every subject; x (B, n_x) updated in place.

    u, w: (B,) input and disturbance held over the sample; p: (N_PARAMS, B).
    """
    B, nx = x.shape
    k1 = np.empty(nx)
    k2 = np.empty(nx)
    k3 = np.empty(nx)
    k4 = np.empty(nx)
    xs = np.empty(nx)
    for b in range(B):
        pb = p[:, b]
        xb = x[b]
        for j in range(nsub):
            s = t + j * h
            _rhs(s, xb, u[b], w[b], pb, calcium, fatigue, k1)
            for i in range(nx):
                xs[i] = xb[i] + 0.5 * h * k1[i]
            _rhs(s + 0.5 * h, xs, u[b], w[b], pb, calcium, fatigue, k2)
            for i in range(nx):
                xs[i] = xb[i] + 0.5 * h * k2[i]
            _rhs(s + 0.5 * h, xs, u[b], w[b], pb, calcium, fatigue, k3)
            for i in range(nx):
                xs[i] = xb[i] + h * k3[i]
            _rhs(s + h, xs, u[b], w[b], pb, calcium, fatigue, k4)
            for i in range(nx):
                xb[i] = xb[i] + (h / 6.0) * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])


try:  # numba is an optional extra; without it the simulator uses the numpy RK4 path.
    import numba as _nb

    _jit = _nb.njit(cache=True, fastmath=False)
    load_and_inertia_nb = _jit(load_and_inertia)
    recruitment_nb = _jit(recruitment)
    # Compile the shared source with the compiled helpers bound in its globals.
    _g = dict(globals())
    _g.update(load_and_inertia=load_and_inertia_nb, recruitment=recruitment_nb)
    acceleration_nb = _jit(type(acceleration)(acceleration.__code__, _g))
    _g.update(acceleration=acceleration_nb)
    rhs_nb = _jit(type(_rhs)(_rhs.__code__, _g))
    _g.update(_rhs=rhs_nb)
    advance_nb = _jit(type(_advance)(_advance.__code__, _g))
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised where numba is absent
    advance_nb = None
    HAVE_NUMBA = False
