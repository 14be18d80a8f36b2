"""The knee model's terms, one function per equation, in numpy: the independent reference
for the engine's single-source law (nmes.plants.knee_kernel). Written from the equations
of ch. 2 and 4 as the package had them before the law was single-sourced."""

from __future__ import annotations

import numpy as np

HALF_PI = 0.5 * np.pi


def flexion_angle(q):
    """Knee flexion angle qk = pi/2 - q (rad) from the shank angle of Fig. 2-2."""
    return HALF_PI - q


def fibre_length(p, q):
    """Fibre length l(q) = l_0 + l_k qk (m), a linear fit in the flexion angle."""
    return p.l_0 + p.l_k * flexion_angle(q)


def force_length(p, q):
    """Force-length relation eta1(q) = exp(-((l/l_opt - 1)/b)^2), (4-3)."""
    lbar = fibre_length(p, q) / p.l_opt
    return np.exp(-(((lbar - 1.0) / p.b) ** 2))


def force_velocity(p, q, dq):
    """Force-velocity relation eta2 = c1 atan(c2 v + c3) + c4, (4-4), bounded below.

    v is the fibre *lengthening* velocity normalised by v_max: extension (q' > 0)
    shortens the quadriceps, so v = -l_k q' / v_max. With the published coefficients
    eta2(0) = 1.0, eta2 -> 0 at v = -1 (maximal shortening) and grows for lengthening,
    which is the physically sound reading of (4-4) (the text calls v non-negative).
    The assumption after (4-4) bounds eta2 below by eps_eta (``eta2_min``).
    """
    v = -p.l_k * dq / p.v_max
    return np.maximum(p.c1 * np.arctan(p.c2 * v + p.c3) + p.c4, p.eta2_min)


def moment_arm(p, q):
    """Positive moment arm zeta(q) of the quadriceps at the knee (m), used in (2-5)."""
    qk = flexion_angle(q)
    return p.arm_0 + p.arm_1 * qk * np.exp(-2.0 * qk * qk)


def cos_pennation(p, q):
    """cos a(q) of (2-6)/(4-1), constant-thickness model sin a = l_opt sin a0 / l."""
    s = p.l_opt * np.sin(p.pennation_0) / fibre_length(p, q)
    return np.sqrt(1.0 - np.minimum(s * s, 0.99))


def recruitment(p, V):
    """Piecewise-linear recruitment curve sat[V] of (4-6), in [0, 1]."""
    return np.clip((V - p.V_min) / (p.V_max - p.V_min), 0.0, 1.0)


def torque_per_unit_activation(p, q, dq):
    """Knee torque at full activation: zeta(q) F_m eta1 eta2 cos a (N m).

    With activation a in [0, 1] the knee torque is tau = this * a, i.e. (2-5), (2-6)
    and (4-2) combined; Omega of (2-8) is this times d sat/dV.
    """
    return (
        moment_arm(p, q)
        * p.F_max
        * force_length(p, q)
        * force_velocity(p, q, dq)
        * cos_pennation(p, q)
    )


def activation_rate(p, x, V):
    """Calcium dynamics (4-5): 2 x' = -w x + w sat[V], so x stays in [0, 1]."""
    return 0.5 * p.w * (recruitment(p, V) - x)


def fatigue_rate(p, phi, x):
    """Fatigue dynamics (4-7): phi' = (phi_min - phi) x / T_f + (1 - phi)(1 - x) / T_r.

    For x in [0, 1] the right-hand side points inward at phi = phi_min and phi = 1, so
    phi stays in [phi_min, 1].
    """
    return (p.phi_min - phi) * x / p.T_f + (1.0 - phi) * (1.0 - x) / p.T_r


def elastic_moment(p, q):
    """M_e(q) = -k1 exp(-k2 q)(q - k3), (2-3)."""
    return -p.k1 * np.exp(-p.k2 * q) * (q - p.k3)


def elastic_potential(p, q):
    """P_e with dP_e/dq = -M_e: k1 exp(-k2 q)(-(q - k3)/k2 - 1/k2^2)."""
    return p.k1 * np.exp(-p.k2 * q) * (-(q - p.k3) / p.k2 - 1.0 / p.k2**2)


def viscous_moment(p, dq):
    """M_v(q') = B1 tanh(-B2 q') - B3 q', (2-4)."""
    return p.B1 * np.tanh(-p.B2 * dq) - p.B3 * dq


def stop_moment(p, q, dq):
    """Stiff one-sided springs (with contact damping) at the two mechanical stops."""
    over = np.maximum(q - p.stop_extension, 0.0)
    under = np.minimum(q - p.stop_flexion, 0.0)
    pen = over + under
    contact = (pen != 0.0).astype(float)
    return -p.stop_stiffness * pen - p.stop_damping * dq * contact


