"""Angle sensor models: what the controller sees of the joint.

A sensor is pure like a controller: ``init(batch, q0) -> state`` and
``read(state, q, dq, ddq, noise, dt) -> (Measurement, state)``. ``noise`` is a
``(B, n)`` draw of standard normals supplied by the simulator (so results depend only
on the seed), or None. Each model is one law (``ideal_law``, ``encoder_law``) over packed
rows, compiled into the engine's tick and called by ``read``: the simulator, cohorts and
the real-time loop measure with the same source.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nmes.engine import jit
from nmes.engine.layout import flatten, unflatten
from nmes.measurement import Measurement

TWO_PI = 2.0 * np.pi


def ideal_law(b0, n, dt, X, DDQ, noise, has_noise, SP, SS, Y, nq):
    """Exact q, q' and the q'' the engine supplies (NaN unless a controller needs it)."""
    for j in range(nq):
        # rows as 1-D views, the subject index unsigned: a batch's loop vectorises (as in
        # nmes.controllers.rise.rise_law)
        q, dq, ddq = X[j], X[nq + j], DDQ[j]
        yq, ydq, yddq = Y[j], Y[nq + j], Y[2 * nq + j]
        for i in range(n):
            b = np.uint64(b0 + i)
            yq[b] = q[b]
            ydq[b] = dq[b]
            yddq[b] = ddq[b]


# Encoder parameters (SP) and state rows (SS: q_prev, dq_f, ddq_f, nq rows each).
E_RES, E_VEL_HZ, E_ACC_HZ, E_NOISE, E_ACC_ON = range(5)


def encoder_law(b0, n, dt, X, DDQ, noise, has_noise, SP, SS, Y, nq):
    """Quantised angle (plus optional Gaussian noise), backward-difference velocity
    through a first-order low-pass, optionally its filtered difference as q''."""
    res = SP[E_RES]
    a = 1.0 - np.exp(-TWO_PI * SP[E_VEL_HZ] * dt)
    c = 1.0 - np.exp(-TWO_PI * SP[E_ACC_HZ] * dt)
    noise_rad = SP[E_NOISE]
    acc_on = SP[E_ACC_ON] != 0.0
    for j in range(nq):
        # rows as 1-D views, the subject index unsigned: a batch's loop vectorises (as in
        # nmes.controllers.rise.rise_law)
        q, nz = X[j], noise[j]
        q_prev, dq_f, ddq_f = SS[j], SS[nq + j], SS[2 * nq + j]
        yq, ydq, yddq = Y[j], Y[nq + j], Y[2 * nq + j]
        for i in range(n):
            b = np.uint64(b0 + i)
            qn = q[b] + noise_rad * nz[b] if has_noise else q[b]
            qm = np.rint(qn / res) * res
            dq_old = dq_f[b]
            dqf = dq_old + a * ((qm - q_prev[b]) / dt - dq_old)
            if acc_on:
                ddqf = ddq_f[b] + c * ((dqf - dq_old) / dt - ddq_f[b])
                ddq_f[b] = ddqf
            else:
                ddqf = np.nan
            q_prev[b] = qm
            dq_f[b] = dqf
            yq[b] = qm
            ydq[b] = dqf
            yddq[b] = ddqf


def _read(sensor, state, q, dq, ddq, noise, dt):
    """``read`` of any sensor: its law on the batch, from Python."""
    B, nq = q.shape
    X = np.empty((2 * nq, B))
    X[:nq] = np.asarray(q, dtype=float).T
    X[nq:] = np.nan if dq is None else np.asarray(dq, dtype=float).T
    DDQ = np.empty((nq, B))
    DDQ[:] = np.nan if ddq is None else np.asarray(ddq, dtype=float).T
    has_noise = noise is not None and sensor.needs_noise
    nz = np.ascontiguousarray(np.asarray(noise, float).T) if has_noise else np.zeros((nq, B))
    SS = flatten(state, B)
    Y = np.empty((3 * nq, B))
    jit.compiled(sensor.law)(0, B, float(dt), X, DDQ, nz, has_noise, sensor.params_row(), SS,
                             Y, nq)
    return Measurement.from_rows(Y, nq), unflatten(SS, state)


@dataclass(frozen=True, slots=True, kw_only=True)
class IdealSensor:
    """Exact q, q' and q'' (for tests and for the analysis of the theory)."""

    noise_rad: float = 0.0
    needs_noise: bool = False
    law = staticmethod(ideal_law)

    def params_row(self) -> np.ndarray:
        return np.zeros(1)

    def init(self, batch: int, q0: np.ndarray):
        return ()

    def read(self, state, q, dq, ddq, noise, dt):
        return _read(self, state, q, dq, ddq, noise, dt)


class EncoderState(NamedTuple):
    q_prev: np.ndarray  # last quantised angle, rad
    dq_f: np.ndarray  # filtered velocity, rad/s
    ddq_f: np.ndarray  # filtered acceleration, rad/s^2


@dataclass(frozen=True, slots=True, kw_only=True)
class EncoderSensor:
    """Optical encoder on the leg-extension machine's axis (ch. 3.3.2.1).

    The angle is quantised to 2 pi / counts_per_rev (plus optional Gaussian noise, a
    stand-in for play in the coupling), the velocity is the backward difference passed
    through a first-order low-pass at ``velocity_cutoff_hz``, and, only when asked for,
    the acceleration is the difference of that velocity filtered the same way (the ch. 4
    backstepping controller needs q'').
    """

    counts_per_rev: int = 8192  # counts/rev [guess: the encoder is not specified]
    velocity_cutoff_hz: float = 50.0  # Hz [guess]
    acceleration_cutoff_hz: float = 20.0  # Hz [guess]
    noise_rad: float = 0.0  # rad, standard deviation of additive angle noise
    acceleration: bool = False
    law = staticmethod(encoder_law)

    @property
    def needs_noise(self) -> bool:
        return self.noise_rad > 0.0

    @property
    def resolution_rad(self) -> float:
        return 2.0 * np.pi / self.counts_per_rev

    def params_row(self) -> np.ndarray:
        return np.array([self.resolution_rad, self.velocity_cutoff_hz,
                         self.acceleration_cutoff_hz, self.noise_rad,
                         1.0 if self.acceleration else 0.0])

    def quantise(self, q):
        r = self.resolution_rad
        return np.round(q / r) * r

    def init(self, batch: int, q0: np.ndarray):
        z = np.zeros_like(q0)
        return EncoderState(self.quantise(q0), z, z.copy())

    def read(self, state: EncoderState, q, dq, ddq, noise, dt):
        return _read(self, state, q, dq, ddq, noise, dt)
