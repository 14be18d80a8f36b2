"""Unit conversions used across the package (radians inside, degrees at the edges)."""

from __future__ import annotations

import math

RAD_PER_DEG = math.pi / 180.0  # multiply degrees by this to get radians
DEG_PER_RAD = 180.0 / math.pi  # multiply radians by this to get degrees


def _refused(field: str, seconds) -> ValueError:
    return ValueError(f"{field}: must be finite numbers >= 0, one or one per subject "
                      f"(got {seconds!r})")


def _too_many(field: str, seconds, dt: float) -> ValueError:
    return ValueError(f"{field}: {seconds!r} s is more samples of {dt!r} s than can be counted")


def whole_samples(seconds, dt: float, field: str):
    """A duration in whole samples of ``dt``, rounded to the nearest (76.4 ms at 1 kHz ->
    76): an int for a number, an int array for a ``(B,)`` array. ``field`` names the
    setting in the error for a negative or non-finite value."""
    if type(seconds) in (float, int):  # the common case, without numpy's scalar calls
        x = float(seconds)
        if not (math.isfinite(x) and x >= 0):
            raise _refused(field, seconds)
        if not x / dt < 2.0**62:
            raise _too_many(field, seconds, dt)
        return int(round(x / dt))  # half to even, as np.rint below
    import numpy as np

    arr = np.asarray(seconds, dtype=float)
    if arr.ndim > 1 or not (np.all(np.isfinite(arr)) and np.all(arr >= 0)):
        raise _refused(field, seconds)
    if not np.all(arr / dt < 2.0**62):
        raise _too_many(field, seconds, dt)
    d = np.rint(arr / dt).astype(np.int64)
    return int(d) if d.ndim == 0 else d
