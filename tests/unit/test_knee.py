"""The knee model of ch. 2 at reference points, its invariants and its two code paths."""

import dataclasses

import numpy as np
import pytest

from nmes.plants import muscle as mus
from nmes.plants.base import check_plant
from nmes.plants.knee import KneeParams, KneePlant, elastic_moment, viscous_moment
from oracle.integrators import rk4_step

DEG = np.pi / 180


def test_plant_conformance():
    for plant in (KneePlant(), KneePlant(calcium=True), KneePlant(calcium=True, fatigue=True)):
        assert check_plant(plant)


def test_reference_values_of_the_muscle_relations():
    p = mus.MuscleParams()
    # (4-4) with the published coefficients: 0.54 atan(0.51) + 0.745 = 0.99967 at v = 0.
    assert mus.force_velocity(p, 0.5, 0.0) == pytest.approx(0.54 * np.arctan(0.51) + 0.745)
    # Maximal shortening (v = -1, q' = v_max / l_k) gives the lower bound eps_eta.
    assert mus.force_velocity(p, 0.5, 0.48 / 0.034) == pytest.approx(p.eta2_min)
    # (4-3) peaks at the optimal length: l = 0.04 + 0.034 qk = 0.086 at qk = 1.3529 rad.
    q_opt = np.pi / 2 - (0.086 - 0.04) / 0.034
    assert mus.force_length(p, q_opt) == pytest.approx(1.0)
    # Hanging leg (q = 0, qk = pi/2): l = 0.04 + 0.034 pi/2 = 0.09341 m.
    lbar = (0.04 + 0.034 * np.pi / 2) / 0.086
    assert mus.force_length(p, 0.0) == pytest.approx(np.exp(-(((lbar - 1) / 0.45) ** 2)))
    # Full extension (qk = 0): l = 0.04 m, far below optimal, about 0.243.
    assert mus.force_length(p, np.pi / 2) == pytest.approx(0.2435, abs=1e-3)
    # Moment arm 0.025 m at full extension (qk = 0).
    assert mus.moment_arm(p, np.pi / 2) == pytest.approx(0.025)
    # (4-6) is piecewise linear between V_min and V_max.
    assert mus.recruitment(p, np.array([0.0, 15.0, 107.5, 200.0, 300.0])) == pytest.approx(
        [0.0, 0.0, 0.5, 1.0, 1.0]
    )


def test_passive_moments_signs_follow_the_physical_reading():
    p = KneeParams()
    # (2-4) dissipative: opposes the velocity.
    assert viscous_moment(p, 1.0) < 0 < viscous_moment(p, -1.0)
    # (2-3) is zero at k3 and pushes towards it.
    assert elastic_moment(p, p.k3) == pytest.approx(0.0)
    assert elastic_moment(p, 0.5) > 0
    # Gravity restores: the unforced leg released above rest swings back down.
    plant = KneePlant()
    x = np.array([[0.8, 0.0]])
    dx = plant.derivative(0.0, x, np.zeros((1, 1)), np.zeros((1, 1)), x)
    assert dx[0, 1] < 0


def test_fused_kernel_equals_the_per_equation_functions():
    plant = KneePlant()
    rng = np.random.default_rng(3)
    q = rng.uniform(-0.4, 1.4, 50)
    dq = rng.uniform(-3, 3, 50)
    V = rng.uniform(0, 90, 50)
    x = np.stack([q, dq], axis=1)
    dx = plant.derivative(0.0, x, V[:, None], np.zeros((50, 1)), x)
    torque = plant.muscle_torque(x, V[:, None]) + plant.passive_moment(0.0, q, dq)
    np.testing.assert_allclose(dx[:, 1], torque / plant.params.inertia(), rtol=1e-12)


def test_energy_conserved_without_viscosity_or_input():
    params = dataclasses.replace(KneeParams(), B1=0.0, B3=0.0, stop_damping=0.0)
    plant = KneePlant(params=params)
    # Released at 0.6 rad the leg swings to about -0.42 rad, inside both stops (the
    # stops' one-sided springs are only C^1, which would cost RK4 its order).
    x = np.array([[0.6, 0.0]])
    u, w = np.zeros((1, 1)), np.zeros((1, 1))
    E0 = plant.mechanical_energy(x)[0]
    h = 1e-3
    energies, angles = [], []
    for k in range(10_000):  # 10 s
        x = rk4_step(lambda t, xs: plant.derivative(t, xs, u, w, xs), k * h, x, h)
        energies.append(plant.mechanical_energy(x)[0])
        angles.append(x[0, 0])
    drift = np.max(np.abs(np.array(energies) - E0)) / abs(E0)
    assert drift < 1e-6, drift
    assert np.ptp(angles) > 0.8  # the leg really swung to the far side of rest


def test_unforced_leg_settles_at_its_rest_angle():
    plant = KneePlant()
    rest = plant.rest_angle()[0]
    # The rest angle balances gravity and the elastic moment (2-2), (2-3).
    p = plant.params
    assert elastic_moment(p, rest) == pytest.approx(p.gravity_coefficient() * np.sin(rest),
                                                    abs=1e-9)
    x = np.array([[60 * DEG, 0.0]])
    u, w = np.zeros((1, 1)), np.zeros((1, 1))
    h = 1e-3
    for k in range(30_000):
        x = rk4_step(lambda t, xs: plant.derivative(t, xs, u, w, xs), k * h, x, h)
    assert abs(x[0, 0] - rest) < 0.1 * DEG
    assert abs(x[0, 1]) < 1e-3


def test_engine_law_equals_the_per_equation_model():
    # KneePlant.derivative evaluates the engine's law (knee_kernel) with numpy; the
    # oracle sums the readable per-equation moments of knee.py and muscle.py.
    import oracle

    rng = np.random.default_rng(0)
    for calcium, fatigue in ((False, False), (True, False), (True, True)):
        plant = KneePlant(calcium=calcium, fatigue=fatigue,
                          params=KneeParams(load_change_kg=4.5, load_change_time_s=0.1))
        nx = len(plant.state_names)
        x = np.column_stack([rng.uniform(-0.6, 1.6, 16), rng.uniform(-3, 3, 16),
                             rng.uniform(0, 1, 16), rng.uniform(0.3, 1, 16)])[:, :nx]
        u = rng.uniform(0, 100, (16, 1))
        w = rng.normal(0, 1, (16, 1))
        got = plant.derivative(0.6, x, u, w, x)
        want = oracle.plant(plant).derivative(0.6, x, u, w, x)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_load_change_adds_inertia_and_gravity_smoothly():
    p = KneeParams(load_change_kg=4.5, load_change_time_s=23.0, load_change_ramp_s=1.0)
    assert p.load(22.9) == 4.5 and p.load(24.5) == 9.0
    assert 4.5 < p.load(23.5) < 9.0
    assert p.inertia(25.0) - p.inertia(0.0) == pytest.approx(4.5 * 0.35**2)


def test_activation_and_fatigue_stay_in_range():
    plant = KneePlant(calcium=True, fatigue=True)
    rng = np.random.default_rng(5)
    x = plant.initial_state(8)
    w = np.zeros((8, 1))
    for k in range(4000):
        u = rng.uniform(0, 300, (8, 1))
        x = rk4_step(lambda t, xs, u=u: plant.derivative(t, xs, u, w, xs), k * 1e-3, x, 1e-3)
        assert np.all((x[:, 2] >= -1e-12) & (x[:, 2] <= 1 + 1e-12))
        assert np.all((x[:, 3] >= plant.muscle.phi_min - 1e-12) & (x[:, 3] <= 1 + 1e-12))
