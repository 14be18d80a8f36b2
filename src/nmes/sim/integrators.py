"""Integration grid of the sampled-data simulator (the RK4 itself is in the engine's tick)."""

from __future__ import annotations

import numpy as np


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


def delay_samples(delay_s, dt: float):
    """Delay in whole control samples, rounded to the nearest (76.4 ms at 1 kHz -> 76).

    A scalar gives an int; a ``(B,)`` array of per-subject delays gives an int array.
    """
    arr = np.asarray(delay_s, dtype=float)
    if not (np.all(np.isfinite(arr)) and np.all(arr >= 0)):
        raise ValueError(f"sim.input_delay_s: must be finite numbers >= 0 (got {delay_s})")
    d = np.rint(arr / dt).astype(int)
    return int(d) if d.ndim == 0 else d
