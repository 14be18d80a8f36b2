"""Playback: a recorded (or protocol-defined) stimulation sequence, sent open loop.

Identification replays the stimulation a person received so that the model can be
compared with the recorded angle, and the identification protocols (pendulum drop,
ramp and step series, sustained stimulation) are stimulation sequences of this kind.
No feedback: the command at tick k (t_k = k dt) is the k-th sample of the sequence,
held at its last sample after the end. The sequence is part of the gain rows, so a
batch may replay one sequence per subject (candidates of a fit, several recordings).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nmes.controllers.base import law_step, no_features

# Gain rows: row 0 the number of samples N (>= 1), rows 1..N the samples (command unit).
G_N = 0
G_FIRST = 1


def playback_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """U_k = sequence[min(k, N - 1)], k = rint(t / dt), on every channel (open loop)."""
    for j in range(U.shape[0]):
        for i in range(n):
            b = b0 + i
            last = G[G_N, b] - 1.0
            k = np.rint(t / dt)
            k = last if k > last else (0.0 if k < 0.0 else k)
            U[j, b] = G[G_FIRST + int(k), b]


def breakpoints_to_samples(times_s, values, *, dt: float, duration_s: float) -> np.ndarray:
    """A piecewise-linear sequence through (times_s, values), held before the first and
    after the last breakpoint, sampled at t_k = k dt over the trial: ``(T,)``."""
    T = int(round(duration_s / dt))
    t = np.arange(T) * dt
    return np.interp(t, np.asarray(times_s, float), np.asarray(values, float))


@dataclass(frozen=True, slots=True, kw_only=True)
class Playback:
    """Sends ``values`` (one sample per control tick, ``(N,)`` shared by every subject or
    ``(B, N)`` per subject), then holds the last sample."""

    values: np.ndarray
    dt: float
    n_out: int = 1
    unit: str = "V"
    needs_acceleration: bool = False
    scratch_rows = 0
    law = staticmethod(playback_law)
    features = staticmethod(no_features)

    def __post_init__(self):
        v = np.asarray(self.values, dtype=float)
        if v.ndim not in (1, 2) or v.shape[-1] < 1:
            raise ValueError("controller.values: need a (N,) or (B, N) sequence, N >= 1")
        if not np.all(np.isfinite(v)):
            raise ValueError("controller.values: every sample must be a finite number")

    def gains(self, batch: int) -> np.ndarray:
        v = np.asarray(self.values, dtype=float)
        if v.ndim == 1:
            v = np.broadcast_to(v, (batch, v.size))
        elif v.shape[0] != batch:
            raise ValueError(f"controller.values: one sequence per subject ({batch}) or one "
                             f"for all, got {v.shape[0]}")
        out = np.empty((G_FIRST + v.shape[1], batch))
        out[G_N] = v.shape[1]
        out[G_FIRST:] = v.T
        return out

    def init(self, batch, t0, y0, ref0):
        return np.zeros((batch, 0))

    def step(self, state, t, dt, y, ref):
        return law_step(self, state, t, dt, y, ref)
