"""One controller per phase of the leg's motion: the hybrid approach of ch. 7.2.

Ch. 3.4.5 (Table 3-7) finds the RMS error larger while the leg extends than while it
flexes, "a possible need for separate control strategies during extension and flexion
phase", and ch. 7.2 proposes "two different controllers ... where each controller is
dedicated for a particular phase of the leg movement". This wrapper runs two controllers
and applies, by phase, the command of one or the other.

The phase is that of the desired motion, as in Table 3-7: extension while q_d' > 0,
flexion while q_d' < 0. Using the reference (known in advance, smooth) and not the
measured velocity keeps encoder noise from chattering the switch. Near q_d' = 0 the two
commands are blended through a degree-9 smoothstep over |q_d'| < ``blend_rad_s``,
so the applied command is continuous whenever both sub-commands are:

    u = w u_ext + (1 - w) u_flex,   w = S9((q_d' + b) / (2 b)) clipped to [0, 1]

Both controllers step on every sample with the same measurement and reference, so each
keeps its own state (a RISE integral keeps integrating while the other controller acts).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from nmes.controllers.base import N_DERIV, Measurement, forwarded, law_step
from nmes.engine import jit
from nmes.engine.layout import flatten, stack_rows
from nmes.signals.references import SMOOTHSTEP9 as _S9  # C^4: S(0)=0, S(1)=1


class PhaseSwitchedState(NamedTuple):
    extension: Any  # state of the extension-phase controller
    flexion: Any  # state of the flexion-phase controller


def extension_weight(dq_des: np.ndarray, blend_rad_s: float) -> np.ndarray:
    """w in [0, 1]: 1 while q_d' >= b (extension), 0 while q_d' <= -b (flexion)."""
    x = np.clip((np.asarray(dq_des, dtype=float) + blend_rad_s) / (2.0 * blend_rad_s),
                0.0, 1.0)
    return _S9(x)


def ext_law(b0, n, t, dt, Y, ref, G, S, U, scr):  # bound per composition
    raise NotImplementedError


def flx_law(b0, n, t, dt, Y, ref, G, S, U, scr):  # bound per composition
    raise NotImplementedError


def _phase_law(b0, n, t, dt, Y, ref, G, S, U, scr):
    """u = w u_ext + (1 - w) u_flex with w the extension weight of this sample (a reference
    feature). G rows 0..3: the rows of the extension controller's gains, of its state and
    scratch, of the flexion controller's gains; then both gain blocks. S: both states."""
    m = U.shape[0]
    nge = int(G[0, b0])
    nse = int(G[1, b0])
    ngf = int(G[3, b0])
    ns = scr.shape[0] - m
    ext_law(b0, n, t, dt, Y, ref, G[4: 4 + nge], S[:nse], U, scr[:ns])
    for c in range(m):
        for i in range(n):
            scr[ns + c, i] = U[c, b0 + i]
    flx_law(b0, n, t, dt, Y, ref, G[4 + nge: 4 + nge + ngf], S[nse:], U, scr[:ns])
    for c in range(m):
        w = ref[N_DERIV * m + c]
        for i in range(n):
            b = b0 + i
            U[c, b] = w * scr[ns + c, i] + (1.0 - w) * U[c, b]


def composed_law(ext, flx):
    """:func:`_phase_law` with the two controllers' laws bound (one function per pair)."""
    return jit.compose(_phase_law, ext_law=ext, flx_law=flx)


def _state_rows(ctrl) -> int:
    n = ctrl.n_out
    z = np.zeros((1, n))
    y = Measurement(z, z, z)
    return flatten(ctrl.init(1, 0.0, y, np.zeros((N_DERIV, n))), 1).shape[0]


@dataclass(frozen=True, slots=True, kw_only=True)
class PhaseSwitched:
    """Apply ``extension``'s command while the leg extends and ``flexion``'s while it
    flexes (ch. 7.2, after Table 3-7), blended over |q_d'| < ``blend_rad_s``."""

    extension: Any  # a controller (init/step), used while q_d' > 0
    flexion: Any  # a controller with the same dt, n_out and unit, used while q_d' < 0
    blend_rad_s: float = 0.05  # rad/s, half-width of the blend around q_d' = 0

    def __post_init__(self):
        a, b = self.extension, self.flexion
        for name in ("dt", "n_out", "unit"):
            if getattr(a, name) != getattr(b, name):
                raise ValueError(f"controller: extension and flexion must have the same "
                                 f"{name} (got {getattr(a, name)!r} and {getattr(b, name)!r})")
        if not (np.isfinite(self.blend_rad_s) and self.blend_rad_s > 0):
            raise ValueError(f"controller.blend_rad_s: must be > 0 (got {self.blend_rad_s})")

    dt = forwarded("extension", "dt")
    n_out = forwarded("extension", "n_out")
    unit = forwarded("extension", "unit")

    @property
    def needs_acceleration(self) -> bool:
        return bool(self.extension.needs_acceleration or self.flexion.needs_acceleration)

    @property
    def law(self):
        return composed_law(self.extension.law, self.flexion.law)

    @property
    def scratch_rows(self) -> int:
        return max(self.extension.scratch_rows, self.flexion.scratch_rows, 1) + self.n_out

    def gains(self, batch: int) -> np.ndarray:
        ge, gf = self.extension.gains(batch), self.flexion.gains(batch)
        head = np.array([ge.shape[0], _state_rows(self.extension), 0, gf.shape[0]], float)
        return stack_rows(np.repeat(head[:, None], batch, axis=1), ge, gf)

    def features(self, refs: np.ndarray) -> np.ndarray:
        """The extension weight w of each sample and joint: the phase of the desired motion."""
        for c in (self.extension, self.flexion):
            if c.features(refs[:1]).shape[1]:
                raise ValueError("controller: the phase-switched controllers take no "
                                 "reference features")
        return extension_weight(refs[:, 1, :], self.blend_rad_s)

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray):
        return PhaseSwitchedState(self.extension.init(batch, t0, y0, ref0),
                                  self.flexion.init(batch, t0, y0, ref0))

    def step(self, state: PhaseSwitchedState, t: float, dt: float, y: Measurement,
             ref: np.ndarray):
        return law_step(self, state, t, dt, y, ref)
