"""Three-layer neural network with a sigmoid hidden layer and projection, (3-40)...(3-47).

The network approximates f(x) = W^T sigma(U^T x) + eps(x) (3-40) by
f^(x) = W^T sigma(U^T x) (3-41). The input x carries a leading 1 and the hidden layer
output sigma(.) a leading 1, so the first row of U holds the hidden thresholds and the
first row of W the output thresholds: tuning the weights tunes the thresholds (the text
after (3-40) says "first columns"; with U in R^{(N1+1) x N2} and W in R^{(N2+1) x n}, as
dimensioned there, the bias terms multiply the first *rows*).

Shapes, batch axis first:

    x      (B, N1+1)          x[:, 0] == 1
    U      (B, N1+1, N2)
    W      (B, N2+1, n)
    sigma  (B, N2+1)          sigma[:, 0] == 1
    sigma' (B, N2+1, N2)      first row zero, then diag(s (1 - s))

The projection keeps ||W^||_F^2 <= W_B and ||U^||_F^2 <= U_B, the known bounds of the
ideal weights (3-46), (3-47).
"""

from __future__ import annotations

import numpy as np


def sigmoid(z):
    """Logistic function 1 / (1 + exp(-z)), evaluated without overflow."""
    z = np.asarray(z, dtype=float)
    out = np.empty_like(z)
    pos = z >= 0
    out[pos] = 1.0 / (1.0 + np.exp(-z[pos]))
    ez = np.exp(z[~pos])
    out[~pos] = ez / (1.0 + ez)
    return out


def hidden(U: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Hidden-layer output sigma(U^T x) with its leading 1, shape (B, N2+1), (3-40)."""
    s = sigmoid(np.einsum("bij,bi->bj", U, x))
    return np.concatenate([np.ones(s.shape[:-1] + (1,)), s], axis=-1)


def hidden_jacobian(U: np.ndarray, x: np.ndarray) -> np.ndarray:
    """sigma'(U^T x) = d sigma / d(U^T x), shape (B, N2+1, N2), as used in (3-44), (3-45).

    The constant first output (the bias) has a zero row; the sigmoid units give the
    diagonal s (1 - s).
    """
    s = sigmoid(np.einsum("bij,bi->bj", U, x))
    B, N2 = s.shape
    J = np.zeros((B, N2 + 1, N2))
    idx = np.arange(N2)
    J[:, idx + 1, idx] = s * (1.0 - s)
    return J


def output(W: np.ndarray, U: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Network output f^(x) = W^T sigma(U^T x), shape (B, n), (3-41)."""
    return np.einsum("bij,bi->bj", W, hidden(U, x))


def frobenius_sq(A: np.ndarray) -> np.ndarray:
    """||A||_F^2 = tr(A^T A) per batch member, shape (B,), as in (3-46), (3-47)."""
    return np.einsum("bij,bij->b", A, A)


def projection(theta: np.ndarray, rate: np.ndarray, bound: float) -> np.ndarray:
    """Continuous projection of an update ``rate`` onto the ball ||theta||_F^2 <= bound.

    proj(mu) = mu                                    if ||theta||^2 < bound or tr(theta^T mu) <= 0
             = mu - theta tr(theta^T mu) / ||theta||^2   otherwise,

    the standard operator of the update laws (3-57) and (4-30): it removes the outward
    component of the update on the boundary, so ||theta||_F^2 cannot grow beyond the
    bound of (3-46)/(3-47) in continuous time.
    """
    n2 = frobenius_sq(theta)
    inner = np.einsum("bij,bij->b", theta, rate)
    active = (n2 >= bound) & (inner > 0.0)
    safe = np.where(n2 > 0.0, n2, 1.0)
    corr = np.where(active, inner / safe, 0.0)
    return rate - corr[:, None, None] * theta


def projected_step(theta: np.ndarray, rate: np.ndarray, dt: float, bound: float) -> np.ndarray:
    """One sample of theta' = proj(rate) in discrete time, staying inside the ball.

    Explicit Euler on the projected rate, followed by a radial pull-back onto the ball
    ||theta||_F^2 = bound if the finite step crossed it (the continuous operator alone
    guarantees the bound only as dt -> 0). The result always satisfies the bound.
    """
    new = theta + dt * projection(theta, rate, bound)
    n2 = frobenius_sq(new)
    scale = np.where(n2 > bound, np.sqrt(bound / np.where(n2 > 0.0, n2, 1.0)), 1.0)
    return new * scale[:, None, None]


def initial_weights(
    n_in: int, n_hidden: int, n_out: int, *, seed: int, scale: float, U_B: float, W_B: float
) -> tuple[np.ndarray, np.ndarray]:
    """Initial estimates (U^(0), W^(0)) shared by every batch member.

    U^(0) is drawn uniformly in [-scale, scale] from ``numpy.random.SeedSequence(seed)``
    (so the hidden units differ), W^(0) = 0 (no feedforward before learning). Both lie
    inside the projection balls. Shapes (n_in+1, n_hidden) and (n_hidden+1, n_out).
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    U0 = rng.uniform(-scale, scale, (n_in + 1, n_hidden))
    n2 = float(np.sum(U0 * U0))
    if n2 > U_B:
        U0 *= np.sqrt(U_B / n2)
    W0 = np.zeros((n_hidden + 1, n_out))
    assert float(np.sum(W0 * W0)) <= W_B
    return U0, W0
