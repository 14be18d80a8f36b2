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

    def inertia(self, q: np.ndarray) -> np.ndarray:
        """M(q) of (5-1), (B, 2, 2)."""
        B = q.shape[0]
        p = self.params
        c2 = np.cos(q[:, 1])
        m12 = _col(p.p2, B) + _col(p.p3, B) * c2
        M = np.empty((B, 2, 2))
        M[:, 0, 0] = _col(p.p1, B) + 2 * _col(p.p3, B) * c2
        M[:, 0, 1] = m12
        M[:, 1, 0] = m12
        M[:, 1, 1] = _col(p.p2, B)
        return M

    def inverse_inertia(self, q: np.ndarray) -> np.ndarray:
        """M^-1(q), (B, 2, 2): the known inertia used by the PID + compensator (5-8)."""
        return np.linalg.inv(self.inertia(q))

    def coriolis(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """V_m(q, q') q', (B, 2)."""
        B = q.shape[0]
        s2 = _col(self.params.p3, B) * np.sin(q[:, 1])
        return np.stack(
            [-s2 * dq[:, 1] * dq[:, 0] - s2 * (dq[:, 0] + dq[:, 1]) * dq[:, 1], s2 * dq[:, 0] ** 2],
            axis=1,
        )

    def friction(self, dq: np.ndarray) -> np.ndarray:
        """F(q') = diag(fd) q' + diag(fs) tanh(q'), (B, 2)."""
        B = dq.shape[0]
        p = self.params
        fd = np.stack([_col(p.fd1, B), _col(p.fd2, B)], axis=1)
        fs = np.stack([_col(p.fs1, B), _col(p.fs2, B)], axis=1)
        return fd * dq + fs * np.tanh(dq)

    def inverse_dynamics(self, q, dq, ddq) -> np.ndarray:
        """Torque u = M q'' + V_m q' + F for given motion (B, 2) (no delay, no d)."""
        return (
            np.einsum("bij,bj->bi", self.inertia(q), ddq) + self.coriolis(q, dq) + self.friction(dq)
        )

    def derivative(self, t, x, u, w, x_delayed):
        """(5-1) solved for q'': q'' = M^-1 (u + w - V_m q' - F)."""
        q, dq = x[:, :2], x[:, 2:4]
        rhs = u + w - self.coriolis(q, dq) - self.friction(dq)
        # M is symmetric positive definite 2 x 2: Cramer's rule, no LAPACK call per stage.
        M = self.inertia(q)
        m11, m12, m22 = M[:, 0, 0], M[:, 0, 1], M[:, 1, 1]
        det = m11 * m22 - m12 * m12
        out = np.empty_like(x)
        out[:, :2] = dq
        out[:, 2] = (m22 * rhs[:, 0] - m12 * rhs[:, 1]) / det
        out[:, 3] = (m11 * rhs[:, 1] - m12 * rhs[:, 0]) / det
        return out
