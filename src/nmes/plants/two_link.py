"""Two-link direct-drive robot of ch. 5.4, an Euler-Lagrange plant (5-1).

    M(q) q'' + V_m(q, q') q' + G(q) + F(q') + d(t) = u(t - tau)               (5-1)

    M   = [[p1 + 2 p3 cos q2, p2 + p3 cos q2], [p2 + p3 cos q2, p2]]
    V_m = [[-p3 sin q2 q2', -p3 sin q2 (q1' + q2')], [p3 sin q2 q1', 0]]
    F   = diag(fd) q' + diag(fs) tanh(q')     G = 0 (horizontal links)

The printed model also adds a bare "+ [q1'; q2']"; that is a typesetting slip
(parameters.md) and is not simulated. The input delay tau is the simulator's delay line
(``input_delay_s``); the plant sees u(t - tau) as its input. The disturbance ``w`` of the
plant interface is an external torque, i.e. w = -d of (5-1).

Torque limits: 240 N m is the link-1 motor's rating and 20 N m "the set torque limit for
the link-2 motor" (ch. 5.4; the link-1 set limit is not stated). The simulator enforces
them (``input_limit`` with ``limit_policy="abort"`` as in the experiments, or
``"saturate"``): see :attr:`TwoLinkParams.torque_limit`. The friction values are not in
the dissertation (docs/parameters.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True, kw_only=True)
class TwoLinkParams:
    """Robot parameters; each may be a float or a (B,) array."""

    p1: float | np.ndarray = 3.473  # kg m^2 [seed, ch. 5.4]
    p2: float | np.ndarray = 0.196  # kg m^2 [seed]
    p3: float | np.ndarray = 0.242  # kg m^2 [seed]
    fd1: float | np.ndarray = 5.3  # N m s, viscous friction link 1 [code]
    fd2: float | np.ndarray = 1.1  # N m s, link 2 [code]
    fs1: float | np.ndarray = 8.45  # N m, static friction (tanh) link 1 [code]
    fs2: float | np.ndarray = 2.35  # N m, link 2 [code]
    torque_limit: tuple[float, float] = (240.0, 20.0)  # N m, rating / set limit [seed]


# Packed parameter rows (the engine's plant law reads them by these indices).
FIELDS = ("p1", "p2", "p3", "fd1", "fd2", "fs1", "fs2")
P1, P2, P3, FD1, FD2, FS1, FS2 = range(len(FIELDS))


def inertia_terms(q2, p):
    """(M11, M12, M22) of M(q) in (5-1)."""
    c2 = np.cos(q2)
    return p[P1] + 2.0 * p[P3] * c2, p[P2] + p[P3] * c2, p[P2] + 0.0 * c2


def coriolis_terms(q2, v1, v2, p):
    """V_m(q, q') q' of (5-1), both components."""
    s2 = p[P3] * np.sin(q2)
    return -s2 * v2 * v1 - s2 * (v1 + v2) * v2, s2 * v1 * v1


def friction_terms(v1, v2, p):
    """F(q') = diag(fd) q' + diag(fs) tanh(q') of (5-1)."""
    return p[FD1] * v1 + p[FS1] * np.tanh(v1), p[FD2] * v2 + p[FS2] * np.tanh(v2)


def rhs(t, q1, q2, v1, v2, u1, u2, w, d0, d1, d2, d3, p):
    """(5-1) solved for q'' = M^-1 (u + w - V_m q' - F) by Cramer's rule (M is symmetric
    positive definite 2 x 2); w is an external torque on both links (w = -d of (5-1))."""
    m11, m12, m22 = inertia_terms(q2, p)
    c1, c2 = coriolis_terms(q2, v1, v2, p)
    f1, f2 = friction_terms(v1, v2, p)
    r1 = u1 + w - c1 - f1
    r2 = u2 + w - c2 - f2
    det = m11 * m22 - m12 * m12
    return v1, v2, (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


__inline__ = ("inertia_terms", "coriolis_terms", "friction_terms")


def _col(a, batch):
    return np.broadcast_to(np.asarray(a, dtype=float), (batch,))


@dataclass(frozen=True, slots=True, kw_only=True)
class TwoLinkPlant:
    """The robot as a plant: state [q1, q2, q1', q2'] (rad, rad/s), input torques (N m)."""

    params: TwoLinkParams = TwoLinkParams()
    q0: tuple[float, float] = (0.0, 0.0)  # rad, initial angles
    n_q: int = 2
    n_u: int = 2
    state_names: tuple[str, ...] = ("q1 [rad]", "q2 [rad]", "dq1 [rad/s]", "dq2 [rad/s]")
    input_unit: str = "N m"
    state_delay_s: float = 0.0

    def initial_state(self, batch: int) -> np.ndarray:
        x = np.zeros((batch, 4))
        x[:, :2] = self.q0
        return x

    @property
    def engine_rhs(self):
        return rhs

    def packed(self, batch: int) -> np.ndarray:
        """Parameters packed for :func:`rhs`, ``(len(FIELDS), B)``."""
        return np.stack([_col(getattr(self.params, k), batch) for k in FIELDS])

    def inertia(self, q: np.ndarray) -> np.ndarray:
        """M(q) of (5-1), (B, 2, 2)."""
        B = q.shape[0]
        m11, m12, m22 = inertia_terms(q[:, 1], self.packed(B))
        M = np.empty((B, 2, 2))
        M[:, 0, 0] = m11
        M[:, 0, 1] = m12
        M[:, 1, 0] = m12
        M[:, 1, 1] = m22
        return M

    def inverse_inertia(self, q: np.ndarray) -> np.ndarray:
        """M^-1(q), (B, 2, 2): the known inertia used by the PID + compensator (5-8)."""
        return np.linalg.inv(self.inertia(q))

    def coriolis(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """V_m(q, q') q', (B, 2)."""
        return np.stack(coriolis_terms(q[:, 1], dq[:, 0], dq[:, 1], self.packed(q.shape[0])),
                        axis=1)

    def friction(self, dq: np.ndarray) -> np.ndarray:
        """F(q') = diag(fd) q' + diag(fs) tanh(q'), (B, 2)."""
        return np.stack(friction_terms(dq[:, 0], dq[:, 1], self.packed(dq.shape[0])), axis=1)

    def inverse_dynamics(self, q, dq, ddq) -> np.ndarray:
        """Torque u = M q'' + V_m q' + F for given motion (B, 2) (no delay, no d)."""
        return (
            np.einsum("bij,bj->bi", self.inertia(q), ddq) + self.coriolis(q, dq) + self.friction(dq)
        )

    def derivative(self, t, x, u, w, x_delayed):
        """(5-1) solved for q'': :func:`rhs` over the batch with numpy (the same source)."""
        B = x.shape[0]
        cols = [x[:, c] for c in range(4)]
        f = rhs(t, *cols, u[:, 0], u[:, 1], w[:, 0], *cols, self.packed(B))
        return np.stack([np.broadcast_to(c, (B,)) for c in f], axis=1)
