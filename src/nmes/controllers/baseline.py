"""Traditional PD and PID controllers, the baselines of ch. 5 (Tables 5-1, 5-5).

Gains broadcast against the ``(B, n)`` error arrays: a float, a per-channel ``(n,)``
array, or ``(B, 1)`` / ``(B, n)`` to run a batch of gain settings in one simulation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nmes.controllers.base import LawController, Measurement


def _g(x):
    return np.asarray(x, dtype=float)


def pd_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """u = Kp e1 + Kd e1' + bias per channel (5-4), e1 = q_d - q; G rows: kp, kd, bias
    (m each); S: the sample counter (one row)."""
    m = U.shape[0]
    for j in range(m):
        # rows as 1-D views, the subject index unsigned: the loop over the subjects
        # vectorises (as in rise_law)
        q, dq, u = Y[j], Y[m + j], U[j]
        kp, kd, bias = G[j], G[m + j], G[2 * m + j]
        qd, dqd = ref[j], ref[m + j]
        for i in range(n):
            b = np.uint64(b0 + i)
            u[b] = (kp[b] * (qd - q[b]) + kd[b] * (dqd - dq[b])) + bias[b]
    k = S[0]
    for i in range(n):
        b = np.uint64(b0 + i)
        k[b] += 1.0


def pid_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """u = Kp e1 + Ki int e1 + Kd e1' + bias; the rectangle rule, updated before the
    command is formed. G rows: kp, ki, kd, bias (m each); S rows: the integral (m)."""
    m = U.shape[0]
    for j in range(m):
        q, dq, u, s = Y[j], Y[m + j], U[j], S[j]
        kp, ki, kd, bias = G[j], G[m + j], G[2 * m + j], G[3 * m + j]
        qd, dqd = ref[j], ref[m + j]
        for i in range(n):
            b = np.uint64(b0 + i)
            e1 = qd - q[b]
            integral = s[b] + dt * e1
            s[b] = integral
            u[b] = ((kp[b] * e1 + ki[b] * integral) + kd[b] * (dqd - dq[b])) + bias[b]


class PDState(NamedTuple):
    """The traditional PD controller is static; the state is an empty placeholder."""

    k: np.ndarray  # (B,) sample counter


@dataclass(frozen=True, slots=True, kw_only=True)
class PD(LawController):
    """Traditional PD: u = Kp e1 + Kd e1' + bias, with e1 = q_d - q (5-4).

    ``bias`` is a constant offset (for the knee, a resting voltage); 0 for the robot.
    """

    kp: float | np.ndarray  # command unit per rad
    kd: float | np.ndarray  # command unit per rad/s
    bias: float | np.ndarray = 0.0  # command unit
    unit: str = "N m"
    law = staticmethod(pd_law)
    gain_fields = ("kp", "kd", "bias")

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray) -> PDState:
        return PDState(k=np.zeros(batch))


class PIDState(NamedTuple):
    integral: np.ndarray  # (B, n) integral of e1 (rad s)


@dataclass(frozen=True, slots=True, kw_only=True)
class PID(LawController):
    """Traditional PID: u = Kp e1 + Ki int_0^t e1 + Kd e1' + bias.

    The integral is the rectangle rule over the samples, updated before the command is
    formed (so the first command already includes dt * e1).
    """

    kp: float | np.ndarray
    ki: float | np.ndarray  # command unit per rad s
    kd: float | np.ndarray
    bias: float | np.ndarray = 0.0
    unit: str = "N m"
    law = staticmethod(pid_law)
    gain_fields = ("kp", "ki", "kd", "bias")

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray) -> PIDState:
        return PIDState(integral=np.zeros((batch, self.n_out)))


def pd_like_compensated(k_b, alpha, **kw) -> PD:
    """The traditional PD with the proportional/derivative action of (5-37), (5-42).

    u = k_b (e1' + alpha e1), i.e. Kp = k_b alpha, Kd = k_b: the PD + compensator without
    its predictor term (B = 0).
    """
    return PD(kp=_g(k_b) * _g(alpha), kd=_g(k_b), **kw)


def pid_like_compensated(k_a, alpha1, alpha2, **kw) -> PID:
    """The traditional PID with the PID action of (5-8) (its predictor term removed).

    u = k_a (e2 + alpha2 int e2) with e2 = e1' + alpha1 e1 expands to
    Kd = k_a, Kp = k_a (alpha1 + alpha2), Ki = k_a alpha1 alpha2, up to the constant
    -k_a (e2(0) + alpha2 e1(0)), which is zero when the trial starts on the trajectory.
    """
    return PID(
        kp=_g(k_a) * (_g(alpha1) + _g(alpha2)),
        ki=_g(k_a) * _g(alpha1) * _g(alpha2),
        kd=_g(k_a),
        **kw,
    )
