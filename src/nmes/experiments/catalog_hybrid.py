"""Scenario components beyond the dissertation's experiments: the phase-switched
(hybrid) controller its ch. 7.2 proposes."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, field_validator

from nmes.controllers.phase_switched import PhaseSwitched
from nmes.errors import ConfigError
from nmes.experiments.registry import (
    Strict,
    build_component,
    register_component,
    validate_component,
)
from nmes.units import RAD_PER_DEG


class PhaseSwitchedConfig(Strict):
    """Two controllers, one per phase of the desired motion (extension while q_d' > 0,
    flexion while q_d' < 0), blended over |q_d'| < blend_deg_s. ``extension`` and
    ``flexion`` are controller tables with their own ``kind``."""

    kind: Literal["phase_switched"] = "phase_switched"
    blend_deg_s: float = Field(default=3.0, gt=0, le=180, description="deg/s")
    extension: Any
    flexion: Any

    @field_validator("extension", "flexion", mode="before")
    @classmethod
    def _controller(cls, v):
        try:
            # named relative to this table: "controller.extension: ks: ..."
            return validate_component("controller", v, "", exclude=("phase_switched",))
        except ConfigError as exc:
            raise ValueError(str(exc)) from None


def _phase_switched(cfg: PhaseSwitchedConfig, ctx):
    return PhaseSwitched(extension=build_component("controller", cfg.extension, ctx),
                         flexion=build_component("controller", cfg.flexion, ctx),
                         blend_rad_s=cfg.blend_deg_s * RAD_PER_DEG)


register_component("controller", "phase_switched", PhaseSwitchedConfig, _phase_switched)
