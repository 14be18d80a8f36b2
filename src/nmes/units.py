"""Unit conversions used across the package (radians inside, degrees at the edges)."""

from __future__ import annotations

import math

RAD_PER_DEG = math.pi / 180.0  # multiply degrees by this to get radians
DEG_PER_RAD = 180.0 / math.pi  # multiply radians by this to get degrees
