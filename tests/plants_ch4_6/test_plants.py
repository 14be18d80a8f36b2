"""Two-link robot (5-1), the state-delayed family (6-1)/(6-43), and the EMD model."""

import numpy as np
import pytest

from nmes.plants.base import check_plant
from nmes.plants.delayed import Example643, StateDelayedPlant
from nmes.plants.emd import EmdParams, mean_delay_s, subject_delays_s
from nmes.plants.two_link import TwoLinkPlant


def test_conformance():
    assert check_plant(TwoLinkPlant())
    assert check_plant(StateDelayedPlant(tau_s=3.0))


def test_two_link_inertia_by_hand_and_inverse_dynamics():
    p = TwoLinkPlant()
    q = np.array([[0.3, 0.7]])
    c2 = np.cos(0.7)
    M = p.inertia(q)[0]
    assert np.allclose(
        M, [[3.473 + 2 * 0.242 * c2, 0.196 + 0.242 * c2], [0.196 + 0.242 * c2, 0.196]]
    )
    dq, ddq = np.array([[0.5, -0.4]]), np.array([[1.0, 2.0]])
    u = p.inverse_dynamics(q, dq, ddq)
    x = np.concatenate([q, dq], axis=1)
    dx = p.derivative(0.0, x, u, np.zeros((1, 2)), x)
    assert np.allclose(dx[0, 2:], ddq[0])
    # friction by hand: fd q' + fs tanh(q')
    assert np.allclose(
        p.friction(dq)[0], [5.3 * 0.5 + 8.45 * np.tanh(0.5), 1.1 * -0.4 + 2.35 * np.tanh(-0.4)]
    )


def test_two_link_coriolis_energy_property():
    # q'^T (M'/2 - V_m) q' = 0 (skew-symmetry of M' - 2 V_m), with M' by differences
    p = TwoLinkPlant()
    rng = np.random.default_rng(0)
    q, dq = rng.normal(size=(20, 2)), rng.normal(size=(20, 2))
    h = 1e-6
    Md = (p.inertia(q + h * dq) - p.inertia(q - h * dq)) / (2 * h)
    lhs = 0.5 * np.einsum("bi,bij,bj->b", dq, Md, dq)
    assert np.allclose(np.einsum("bi,bi->b", dq, p.coriolis(q, dq)), lhs, atol=1e-8)


def test_delayed_example_by_hand():
    plant = StateDelayedPlant(dynamics=Example643(), tau_s=3.0)
    x = np.array([[0.4, -0.3]])
    xd = np.array([[0.2, 0.9]])
    u = np.array([[0.7]])
    t = 1.3
    top = (
        0.5 * np.sin(0.4)
        + np.sin(5 * -0.3)
        + 0.2 * 0.2**2
        + 2 * np.cos(-0.3)
        + 0.5 * 0.2**2 * np.sin(0.4)
        + 0.1 * np.sin(t)
        + 0.7
    )
    dx = plant.derivative(t, x, u, np.zeros((1, 1)), xd)
    assert np.allclose(dx, [[-0.3, top]])


def test_emd_fit_and_subjects():
    p = EmdParams()
    assert mean_delay_s(p, 30.0) == pytest.approx(0.076)
    assert mean_delay_s(p, 100.0) == pytest.approx(0.051)
    assert mean_delay_s(p, 30.0, pulse_width_us=1000.0, voltage_v=40.0) == pytest.approx(0.076)
    d = subject_delays_s(p, 30.0, batch=200, seed=5)
    assert d.shape == (200,) and np.all((d >= p.tau_floor) & (d <= p.tau_ceiling))
    assert abs(d.mean() - 0.076) < 3 * p.subject_sd / np.sqrt(200)
    assert d[7] == subject_delays_s(p, 30.0, batch=200, seed=5)[7]
