"""Integration grid of the sampled-data simulator (the RK4 itself is in the engine's tick)."""

from __future__ import annotations

import numpy as np

from nmes.units import whole_samples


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


def input_delay_samples(delay_s, dt: float):
    """The physical input delay in whole control samples (the plant's, ``sim.input_delay_s``;
    the delay a compensator assumes is the controller's own, ``assumed_delay_samples``)."""
    return whole_samples(delay_s, dt, "sim.input_delay_s")
