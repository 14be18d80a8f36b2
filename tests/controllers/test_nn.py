"""Three-layer NN (3-40)...(3-47): hand-worked values and the projection bound."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from nmes.controllers import nn


def _sig(z):
    return 1.0 / (1.0 + math.exp(-z))


def test_forward_pass_matches_hand_calculation():
    # N1 = 1 input (+ bias), N2 = 2 hidden, n = 1 output.
    U = np.array([[[0.5, -1.0], [2.0, 0.25]]])  # rows: bias, x1
    W = np.array([[[0.1], [1.0], [-2.0]]])  # rows: bias, h1, h2
    x = np.array([[1.0, 0.4]])
    z1 = 0.5 * 1 + 2.0 * 0.4  # 1.3
    z2 = -1.0 * 1 + 0.25 * 0.4  # -0.9
    h1, h2 = _sig(z1), _sig(z2)
    expected = 0.1 + 1.0 * h1 - 2.0 * h2
    assert np.allclose(nn.hidden(U, x), [[1.0, h1, h2]])
    assert math.isclose(nn.output(W, U, x)[0, 0], expected, rel_tol=1e-12)
    J = nn.hidden_jacobian(U, x)[0]
    assert np.allclose(J, [[0, 0], [h1 * (1 - h1), 0], [0, h2 * (1 - h2)]])


def test_jacobian_is_the_derivative_of_the_hidden_layer():
    rng = np.random.default_rng(3)
    U = rng.normal(size=(1, 4, 5))
    x = np.array([[1.0, 0.3, -0.2, 0.7]])
    v = rng.normal(size=5)  # a direction in U^T x space: perturb U's bias row
    h = 1e-6
    Up, Um = U.copy(), U.copy()
    Up[0, 0] += h * v
    Um[0, 0] -= h * v
    fd = (nn.hidden(Up, x) - nn.hidden(Um, x))[0] / (2 * h)
    assert np.allclose(fd, nn.hidden_jacobian(U, x)[0] @ v, atol=1e-8)


def test_projection_inside_and_on_the_boundary():
    theta = np.array([[[3.0, 4.0]]])  # ||theta||^2 = 25
    out = np.array([[[1.0, 0.0]]])  # outward (tr(theta^T mu) = 3 > 0)
    # inside the ball: unchanged
    assert np.array_equal(nn.projection(theta, out, 30.0), out)
    # on the boundary: remove the component along theta: mu - theta * 3/25
    assert np.allclose(nn.projection(theta, out, 25.0), [[[1 - 9 / 25, -12 / 25]]])
    # inward updates pass unchanged
    assert np.array_equal(nn.projection(theta, -out, 25.0), -out)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    bound=st.floats(0.1, 100.0),
    dt=st.floats(1e-4, 0.5),
    scale=st.floats(0.1, 1e3),
)
def test_projected_step_never_leaves_the_ball(seed, bound, dt, scale):
    rng = np.random.default_rng(seed)
    theta = rng.normal(size=(3, 4, 2))
    theta *= np.sqrt(bound / nn.frobenius_sq(theta))[:, None, None] * rng.uniform(0, 1, (3, 1, 1))
    for _ in range(20):
        theta = nn.projected_step(theta, scale * rng.normal(size=theta.shape), dt, bound)
        assert np.all(nn.frobenius_sq(theta) <= bound * (1 + 1e-12))
