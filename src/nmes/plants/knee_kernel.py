"""The knee model's terms and right-hand side, written once for every engine.

Each term of ch. 2 and 4 is one function of the state and a packed parameter vector
``p`` (indexed by the constants below), so the identical source runs vectorised under
numpy (``p`` of shape ``(N_PARAMS, B)``, or the tuple of :func:`row`:
:meth:`nmes.plants.knee.KneePlant.derivative` and the per-term functions of
:mod:`nmes.plants.muscle` and :mod:`nmes.plants.knee`) and compiled per subject inside
the engine's tick (``p`` a tuple of scalars). The per-equation reference lives in the
test suite (tests/oracle).
"""

from __future__ import annotations

import numpy as np

G = 9.81  # m/s^2, gravitational acceleration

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


def row(knee_params=None, muscle_params=None) -> tuple:
    """The parameters as a tuple indexed like the packed rows (each a float or an array),
    for evaluating single terms with numpy; fields of a part not given are NaN."""
    return tuple(np.asarray(getattr(knee_params, name, getattr(muscle_params, name, np.nan)),
                            dtype=float) for name in FIELDS)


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


def fibre_length(q, p):
    """l(q) = l_0 + l_k qk (m), linear in the flexion angle qk = pi/2 - q (Fig. 2-2)."""
    return p[L_0] + p[L_K] * (0.5 * np.pi - q)


def force_length(q, p):
    """eta1(q) = exp(-((l/l_opt - 1)/b)^2), (4-3), evaluated as exp(-z^2) with
    z = (l - l_opt) / (l_opt b): the division is by parameters only, so it is computed
    off the state's chain (once per trial in the single-subject build)."""
    z = (fibre_length(q, p) - p[L_OPT]) * (1.0 / (p[L_OPT] * p[BW]))
    return np.exp(-(z * z))


def force_velocity(dq, p):
    """eta2 = c1 atan(c2 v + c3) + c4 of (4-4), bounded below by eps_eta (``eta2_min``).

    v is the fibre *lengthening* velocity normalised by v_max: extension (q' > 0)
    shortens the quadriceps, so v = -l_k q' / v_max. With the published coefficients
    eta2(0) = 1.0, eta2 -> 0 at v = -1 (maximal shortening) and grows for lengthening,
    the physically sound reading of (4-4) (the text calls v non-negative)."""
    v = dq * (-p[L_K] / p[V_MAX_VEL])
    return np.maximum(p[C1] * np.arctan(p[C2] * v + p[C3]) + p[C4], p[ETA2_MIN])


def moment_arm(q, p):
    """Positive moment arm zeta(q) of the quadriceps at the knee (m), used in (2-5)."""
    qk = 0.5 * np.pi - q
    return p[ARM_0] + p[ARM_1] * qk * np.exp(-2.0 * qk * qk)


def cos_pennation(q, p):
    """cos a(q) of (2-6)/(4-1), constant-thickness model sin a = l_opt sin a0 / l."""
    sp = p[L_OPT] * np.sin(p[PEN_0]) / fibre_length(q, p)
    return np.sqrt(1.0 - np.minimum(sp * sp, 0.99))


def muscle_torque(q, dq, act, p):
    """Active knee torque zeta F_T for activation ``act``: (2-5), (2-6), (4-2)...(4-4)."""
    return (moment_arm(q, p) * p[F_MAX] * force_length(q, p) * force_velocity(dq, p)
            * cos_pennation(q, p) * act)


def elastic_moment(q, p):
    """M_e(q) = -k1 exp(-k2 q)(q - k3), (2-3)."""
    return -p[K1] * np.exp(-p[K2] * q) * (q - p[K3])


def viscous_moment(dq, p):
    """M_v(q') = B1 tanh(-B2 q') - B3 q', (2-4)."""
    return p[B1] * np.tanh(-p[B2] * dq) - p[B3] * dq


def stop_moment(q, dq, p):
    """Stiff one-sided springs (with contact damping) at the two mechanical stops."""
    pen = np.maximum(q - p[STOP_EXT], 0.0) + np.minimum(q - p[STOP_FLX], 0.0)
    return -p[STOP_K] * pen - p[STOP_B] * dq * (pen != 0.0)


def acceleration(t, q, dq, act, w, p):
    """q'' of the physical form of (2-1) for activation ``act`` in [0, 1] and torque w."""
    J, gc = load_and_inertia(t, p)
    tau = muscle_torque(q, dq, act, p)
    m_g = -gc * np.sin(q)  # (2-2)
    return (tau + elastic_moment(q, p) + m_g + viscous_moment(dq, p) + stop_moment(q, dq, p)
            + w) * (1.0 / J)  # 1/J depends on t only: off the state's chain


def calcium_rate(x, u, p):
    """x' of the calcium dynamics (4-5)."""
    return 0.5 * p[W_CA] * (recruitment(u, p) - x)


def fatigue_rate(x, phi, p):
    """phi' of the fatigue dynamics (4-7)."""
    return (p[PHI_MIN] - phi) * x / p[T_F] + (1.0 - phi) * (1.0 - x) / p[T_R]


def rhs_static(t, q, dq, x2, x3, u, u1, w, d0, d1, d2, d3, p):
    """(q', q'') of the static muscle, F = eta(q, q') sat[u] (2-7), (4-6): the engine's
    plant law (see :mod:`nmes.engine.tick`); states and inputs past the first are unused."""
    return dq, acceleration(t, q, dq, recruitment(u, p), w, p), 0.0 * x2, 0.0 * x3


def rhs_calcium(t, q, dq, xa, x3, u, u1, w, d0, d1, d2, d3, p):
    """(q', q'', x') with the calcium dynamics (4-5): F = F_m eta1 eta2 x (4-2)."""
    return dq, acceleration(t, q, dq, xa, w, p), calcium_rate(xa, u, p), 0.0 * x3


def rhs_fatigue(t, q, dq, xa, ph, u, u1, w, d0, d1, d2, d3, p):
    """(q', q'', x', phi') with calcium (4-5) and fatigue (4-7): F = F_m eta1 eta2 phi x."""
    return (dq, acceleration(t, q, dq, xa * ph, w, p), calcium_rate(xa, u, p),
            fatigue_rate(xa, ph, p))


__inline__ = ("load_and_inertia", "recruitment", "fibre_length", "force_length",
              "force_velocity", "moment_arm", "cos_pennation", "muscle_torque",
              "elastic_moment", "viscous_moment", "stop_moment", "acceleration",
              "calcium_rate", "fatigue_rate")
