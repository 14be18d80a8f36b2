"""Playback: a recorded (or protocol-defined) stimulation sequence, sent open loop.

Identification replays the stimulation a person received so that the model can be
compared with the recorded angle, and the identification protocols (pendulum drop,
ramp and step series, sustained stimulation) are stimulation sequences of this kind.
No feedback: the command at time t is sample rint(t / dt) of the sequence (dt its own
sample period), held at its last sample after the end. The sequence is part of the gain rows, so a
batch may replay one sequence per subject (candidates of a fit, several recordings).

``stop_rise`` ends the sequence at the first sample at which a measured joint angle has
risen by that much above its value at the start (the command is 0 from then on): a ramp
played with it stops at the first movement, which is how a motor threshold is found
(the ``id-threshold`` protocol) without driving a low-threshold person up the whole ramp.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nmes.controllers.base import LawController

# Gain rows: row 0 the number of samples N (>= 1), row 1 the sequence's sample period
# (s), row 2 the stop rise (rad; inf: never), rows 3..N+2 the samples (command unit).
# State rows: the start angle of each joint, then the stop flag (0 playing, 1 stopped).
G_N = 0
G_DT = 1
G_STOP = 2
G_FIRST = 3


def playback_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """U_k = sequence[min(k, N - 1)], k = rint(t / T_s) with T_s the sequence's own
    sample period (not the step's ``dt``: the real-time loop passes the measured interval
    since its previous sample), on every channel (open loop); 0 from the first sample
    with q_j - q_j(0) >= stop_rise on any joint j."""
    nj = Y.shape[0] // 3
    for i in range(n):
        b = b0 + i
        for j in range(nj):
            if Y[j, b] - S[j, b] >= G[G_STOP, b]:
                S[nj, b] = 1.0
        last = G[G_N, b] - 1.0
        k = np.rint(t / G[G_DT, b])
        k = last if k > last else (0.0 if k < 0.0 else k)
        for j in range(U.shape[0]):
            U[j, b] = 0.0 if S[nj, b] != 0.0 else G[G_FIRST + int(k), b]


class PlaybackState(NamedTuple):
    q0: np.ndarray  # (B, joints) measured angles at the start (rad)
    stopped: np.ndarray  # (B,) 1 once the stop rise was reached


def breakpoints_to_samples(times_s, values, *, dt: float, duration_s: float) -> np.ndarray:
    """A piecewise-linear sequence through (times_s, values), held before the first and
    after the last breakpoint, sampled at t_k = k dt over the trial: ``(T,)``."""
    T = int(round(duration_s / dt))
    t = np.arange(T) * dt
    return np.interp(t, np.asarray(times_s, float), np.asarray(values, float))


@dataclass(frozen=True, slots=True, kw_only=True)
class Playback(LawController):
    """Sends ``values`` (one sample per control tick, ``(N,)`` shared by every subject or
    ``(B, N)`` per subject), then holds the last sample."""

    values: np.ndarray
    stop_rise: float = np.inf  # rad above the start angle that ends the sequence
    law = staticmethod(playback_law)

    def __post_init__(self):
        v = np.asarray(self.values, dtype=float)
        if v.ndim not in (1, 2) or v.shape[-1] < 1:
            raise ValueError("controller.values: need a (N,) or (B, N) sequence, N >= 1")
        if not np.all(np.isfinite(v)):
            raise ValueError("controller.values: every sample must be a finite number")
        if not (self.stop_rise > 0.0):
            raise ValueError(f"controller.stop_rise: must be > 0 (rad) or inf, got "
                             f"{self.stop_rise!r}")

    def gains(self, batch: int) -> np.ndarray:
        v = np.asarray(self.values, dtype=float)
        if v.ndim == 1:
            v = np.broadcast_to(v, (batch, v.size))
        elif v.shape[0] != batch:
            raise ValueError(f"controller.values: one sequence per subject ({batch}) or one "
                             f"for all, got {v.shape[0]}")
        out = np.empty((G_FIRST + v.shape[1], batch))
        out[G_N] = v.shape[1]
        out[G_DT] = self.dt
        out[G_STOP] = self.stop_rise
        out[G_FIRST:] = v.T
        return out

    def init(self, batch, t0, y0, ref0):
        q0 = np.broadcast_to(np.asarray(y0.q, dtype=float), (batch, np.shape(y0.q)[-1]))
        return PlaybackState(q0=q0.copy(), stopped=np.zeros(batch))
