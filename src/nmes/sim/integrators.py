"""Fixed-step integrators for the sampled-data simulator."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Deriv = Callable[[float, np.ndarray], np.ndarray]


def rk4_step(f: Deriv, t: float, x: np.ndarray, h: float) -> np.ndarray:
    """One classical fourth-order Runge-Kutta step of x' = f(t, x)."""
    k1 = f(t, x)
    k2 = f(t + 0.5 * h, x + (0.5 * h) * k1)
    k3 = f(t + 0.5 * h, x + (0.5 * h) * k2)
    k4 = f(t + h, x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def substeps_per_sample(dt: float, h: float) -> int:
    """Number of integration steps per control sample; dt must be an integer multiple of h."""
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"sim.dt_s: must be a finite number > 0 (got {dt})")
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"sim.integration_step_s: must be a finite number > 0 (got {h})")
    k = dt / h
    n = int(round(k))
    if n < 1 or abs(k - n) > 1e-9 * max(1.0, k):
        raise ValueError(
            f"sim.dt_s: must be an integer multiple of sim.integration_step_s "
            f"(got dt_s={dt}, integration_step_s={h})"
        )
    return n
