"""Quadriceps muscle: force-length, force-velocity, recruitment, calcium and fatigue.

Equations (4-2)...(4-7) of the dissertation. Chapter 2 lumps the same relations into
the unknown function eta(q, q') of F = eta V (2-7); here eta is built from them
(:func:`static_force`), and chapter 4 adds the activation state x and the fatigue
state phi (:func:`activation_rate`, :func:`fatigue_rate`).

Angles: ``q`` is the shank angle from the vertical (rad, extension positive, Fig. 2-2);
the muscle-geometry relations below were published in the knee flexion angle
``qk = pi/2 - q`` (0 at full extension), and are converted here.

All functions are pure and broadcast over a leading batch axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nmes.plants import knee_kernel as kk


@dataclass(frozen=True, slots=True, kw_only=True)
class MuscleParams:
    """Quadriceps (vasti) parameters. Status in brackets (see docs/parameters.md)."""

    F_max: float | np.ndarray = 5200.0  # N, max isometric force F_m of (4-2) [code]
    l_opt: float | np.ndarray = 0.086  # m, optimal fibre length [code]
    l_0: float | np.ndarray = 0.04  # m, fibre length at full extension, l = l_0 + l_k qk [code]
    l_k: float | np.ndarray = 0.034  # m/rad, fibre length slope in flexion angle [code]
    b: float | np.ndarray = 0.45  # 1, force-length width b of (4-3) [code]
    c1: float | np.ndarray = 0.54  # force-velocity (4-4) coefficients [code]
    c2: float | np.ndarray = 5.69
    c3: float | np.ndarray = 0.51
    c4: float | np.ndarray = 0.745
    v_max: float | np.ndarray = 0.48  # m/s, max contraction velocity normalising v [code]
    eta2_min: float | np.ndarray = 0.05  # 1, lower bound eps_eta of (4-4)'s assumption [guess]
    arm_0: float | np.ndarray = 0.025  # m, moment arm at full extension [code]
    arm_1: float | np.ndarray = 0.07  # m/rad, zeta = arm_0 + arm_1 qk exp(-2 qk^2) [code]
    pennation_0: float | np.ndarray = 0.2  # rad, pennation at optimal length a0 [guess]
    V_min: float | np.ndarray = 15.0  # V, recruitment threshold of (4-6) [seed range 10-20 V]
    # V, recruitment saturation of (4-6). Calibrated [guess] so that the default subject
    # holds its range with RMS 25-40 V and maxima near 50 V, as in Tables 3-4 and 3-5.
    V_max: float | np.ndarray = 200.0
    # Calcium dynamics (4-5): natural frequency w. [code T_ca = 0.04 s + derived]
    w: float | np.ndarray = 25.0  # rad/s
    # Fatigue (4-7) [code: library defaults for the Riener form, not fitted values]
    phi_min: float | np.ndarray = 0.2  # 1
    T_f: float | np.ndarray = 30.0  # s
    T_r: float | np.ndarray = 50.0  # s


# The terms below are those the engine compiles (nmes.plants.knee_kernel), evaluated
# with numpy for one parameter set (fields may be floats or (B,) arrays).


def fibre_length(p: MuscleParams, q):
    """Fibre length l(q) = l_0 + l_k qk (m), a linear fit in the flexion angle."""
    return kk.fibre_length(q, kk.row(muscle_params=p))


def force_length(p: MuscleParams, q):
    """Force-length relation eta1(q) of (4-3): :func:`knee_kernel.force_length`."""
    return kk.force_length(q, kk.row(muscle_params=p))


def force_velocity(p: MuscleParams, q, dq):
    """Force-velocity relation eta2 of (4-4), bounded below: see
    :func:`knee_kernel.force_velocity` for the reading of v's sign."""
    return kk.force_velocity(dq, kk.row(muscle_params=p)) + 0.0 * np.asarray(q)


def moment_arm(p: MuscleParams, q):
    """Positive moment arm zeta(q) of the quadriceps at the knee (m), used in (2-5)."""
    return kk.moment_arm(q, kk.row(muscle_params=p))


def cos_pennation(p: MuscleParams, q):
    """cos a(q) of (2-6)/(4-1), constant-thickness model sin a = l_opt sin a0 / l."""
    return kk.cos_pennation(q, kk.row(muscle_params=p))


def recruitment(p: MuscleParams, V):
    """Piecewise-linear recruitment curve sat[V] of (4-6), in [0, 1]."""
    return kk.recruitment(V, kk.row(muscle_params=p))


def weiss_gain(pulse_width_us, chronaxie_us, reference_us: float = 100.0):
    """How much more a pulse of ``pulse_width_us`` recruits per volt than one of
    ``reference_us``, if recruitment followed the pulse charge by Weiss's
    strength-duration law (threshold charge Q = I_rh (t + chronaxie), Weiss 1901
    [recalled]): V_th(t) / V_th(t_ref) = (1 + c / t) / (1 + c / t_ref), so a curve stated
    at t_ref (the 100 us of ch. 3.3) is the same curve over V g with g = (1 + c / t_ref)
    / (1 + c / t). Not used by :func:`recruitment`: the studies use it as a sensitivity
    (docs/experiments.md)."""
    c = chronaxie_us
    return (1.0 + c / reference_us) / (1.0 + c / pulse_width_us)


def threshold_voltage(p: MuscleParams):
    """The highest voltage that recruits nothing: V_min of (4-6)."""
    return p.V_min


def torque_per_unit_activation(p: MuscleParams, q, dq):
    """Knee torque at full activation: zeta(q) F_m eta1 eta2 cos a (N m).

    With activation a in [0, 1] the knee torque is tau = this * a, i.e. (2-5), (2-6)
    and (4-2) combined; Omega of (2-8) is this times d sat/dV.
    """
    return kk.muscle_torque(q, dq, 1.0, kk.row(muscle_params=p))


def activation_rate(p: MuscleParams, x, V):
    """Calcium dynamics (4-5): 2 x' = -w x + w sat[V], so x stays in [0, 1]."""
    return kk.calcium_rate(x, V, kk.row(muscle_params=p))


def fatigue_rate(p: MuscleParams, phi, x):
    """Fatigue dynamics (4-7): phi' = (phi_min - phi) x / T_f + (1 - phi)(1 - x) / T_r.

    For x in [0, 1] the right-hand side points inward at phi = phi_min and phi = 1, so
    phi stays in [phi_min, 1].
    """
    return kk.fatigue_rate(x, phi, kk.row(muscle_params=p))
