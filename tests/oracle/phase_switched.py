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

from nmes.controllers.base import Measurement
from nmes.signals.references import SMOOTHSTEP9 as _S9  # C^4: S(0)=0, S(1)=1


class PhaseSwitchedState(NamedTuple):
    extension: Any  # state of the extension-phase controller
    flexion: Any  # state of the flexion-phase controller


def extension_weight(dq_des: np.ndarray, blend_rad_s: float) -> np.ndarray:
    """w in [0, 1]: 1 while q_d' >= b (extension), 0 while q_d' <= -b (flexion)."""
    x = np.clip((np.asarray(dq_des, dtype=float) + blend_rad_s) / (2.0 * blend_rad_s),
                0.0, 1.0)
    return _S9(x)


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

    @property
    def dt(self) -> float:
        return self.extension.dt

    @property
    def n_out(self) -> int:
        return self.extension.n_out

    @property
    def unit(self) -> str:
        return self.extension.unit

    @property
    def needs_acceleration(self) -> bool:
        return bool(self.extension.needs_acceleration or self.flexion.needs_acceleration)

    def init(self, batch: int, t0: float, y0: Measurement, ref0: np.ndarray):
        return PhaseSwitchedState(self.extension.init(batch, t0, y0, ref0),
                                  self.flexion.init(batch, t0, y0, ref0))

    def step(self, state: PhaseSwitchedState, t: float, dt: float, y: Measurement,
             ref: np.ndarray):
        u_e, s_e = self.extension.step(state.extension, t, dt, y, ref)
        u_f, s_f = self.flexion.step(state.flexion, t, dt, y, ref)
        w = extension_weight(ref[1], self.blend_rad_s)  # (n,), one phase per joint
        u = w * np.asarray(u_e, dtype=float) + (1.0 - w) * np.asarray(u_f, dtype=float)
        return u, PhaseSwitchedState(s_e, s_f)
