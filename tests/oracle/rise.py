"""RISE feedback: Robust Integral of the Sign of the Error, (3-17), (3-18)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nmes.controllers.base import Measurement, tracking_errors


class RiseState(NamedTuple):
    nu: np.ndarray  # (B, n) the integral nu of (3-18), nu(0) = 0
    e2_0: np.ndarray  # (B, n) e2(0), subtracted in (3-17) so that V(0) = 0


@dataclass(frozen=True, slots=True, kw_only=True)
class Rise:
    """RISE voltage controller of ch. 3.3.

        V(t)  = (ks + 1) e2(t) - (ks + 1) e2(0) + nu(t)                 (3-17)
        nu'   = (ks + 1) alpha2 e2(t) + beta sgn(e2(t)),  nu(0) = 0      (3-18)

    with e1 = q_d - q (3-1) and e2 = e1' + alpha1 e1 (3-2). It uses only the measured
    q, q' and the reference, never the model. In discrete time nu is integrated by the
    forward-Euler rule nu_{k+1} = nu_k + dt_k [(ks + 1) alpha2 e2_k + beta sgn(e2_k)],
    so V_k depends on e2 up to t_k and on nu up to t_{k-1}: exactly what a real-time
    loop can compute at t_k. Theorem 1's conditions: beta by (3-20), ks "sufficiently
    large" (see :mod:`nmes.analysis.gains`).
    """

    ks: float | np.ndarray  # V rad^-1 s, gain k_s of (3-17)
    beta: float | np.ndarray  # V/s, gain beta of (3-18)
    alpha1: float | np.ndarray  # 1/s, of (3-2)
    alpha2: float | np.ndarray  # 1/s, of (3-3)
    dt: float  # s, sample period
    n_out: int = 1
    unit: str = "V"
    needs_acceleration: bool = False

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray) -> RiseState:
        _, _, e2 = tracking_errors(y0, ref0, self.alpha1)
        return RiseState(nu=np.zeros((batch, self.n_out)), e2_0=np.array(e2, dtype=float))

    def step(self, state: RiseState, t, dt, y: Measurement, ref):
        _, _, e2 = tracking_errors(y, ref, self.alpha1)
        k1 = self.ks + 1.0
        v = k1 * (e2 - state.e2_0) + state.nu
        nu = state.nu + dt * (k1 * self.alpha2 * e2 + self.beta * np.sign(e2))
        return v, RiseState(nu=nu, e2_0=state.e2_0)
