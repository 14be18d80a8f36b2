"""Built-in scenario components of chapters 2 and 3: the knee, RISE, references, sensors.

Each kind is a pydantic model (units in the field names or descriptions, angles in
degrees at this boundary, radians inside) and a factory ``(cfg, ctx) -> object``.
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, create_model, model_validator

from nmes.controllers.constant import Constant
from nmes.controllers.playback import Playback, breakpoints_to_samples
from nmes.controllers.rise import Rise
from nmes.experiments.registry import Strict, dataclass_fields, register_component
from nmes.plants.base import RestingPlant
from nmes.plants.knee import KneeParams, KneePlant
from nmes.plants.muscle import MuscleParams
from nmes.signals.disturbances import NoDisturbance, spasticity
from nmes.signals.references import (
    CycleSequence,
    SmoothSteps,
    SumOfSines,
    periods_to_omegas,
)
from nmes.signals.sensors import EncoderSensor, IdealSensor
from nmes.units import RAD_PER_DEG

# --------------------------------------------------------------------------- knee plant

# Bounds per parameter; everything not listed must be a finite number > 0. None may
# exceed PARAM_MAX in magnitude (the largest default is F_max, 5,200 N): past it the
# model's products overflow (plant.m = 1e308 ran into inf).
PARAM_MAX = 1e6
_BOUNDS = {
    # A leg-extension machine's weight bar: 4.5 kg, 9 kg after the change (seed); a
    # knee extensor lifts some tens of kg at most.
    "load_mass": {"ge": 0, "le": 50},
    "load_change_kg": {"ge": 0, "le": 50},
    "k1": {"ge": 0},
    "B1": {"ge": 0},
    "B3": {"ge": 0},
    "stop_flexion": {"le": 0, "ge": -1.6},
    "stop_extension": {"gt": 0, "le": 1.75},
    "stop_stiffness": {"ge": 0},
    "stop_damping": {"ge": 0},
    "eta2_min": {"ge": 0, "lt": 1},
    "c3": {"ge": -PARAM_MAX},
    "pennation_0": {"ge": 0, "lt": 1.2},
    "V_min": {"ge": 0},
    "phi_min": {"gt": 0, "le": 1},
}


def _param_fields(cls):
    out = {}
    for f in dataclasses.fields(cls):
        if f.name == "load_change_time_s":
            out[f.name] = (float | None, Field(default=None, ge=0, description="s; none = never"))
            continue
        bounds = {"le": PARAM_MAX, **_BOUNDS.get(f.name, {"gt": 0})}
        out[f.name] = (float, Field(default=f.default, **bounds))
    return out


_KneeBase = create_model(
    "_KneeBase",
    __base__=Strict,
    **_param_fields(KneeParams),
    **{k: v for k, v in _param_fields(MuscleParams).items()},
)


class KneeConfig(_KneeBase):
    """The ch. 2 knee on a leg-extension machine; ch. 4 muscle states as options."""

    kind: Literal["knee"] = "knee"
    calcium: bool = False
    fatigue: bool = False

    @model_validator(mode="after")
    def _check(self):
        if self.V_max <= self.V_min:
            raise ValueError(f"V_max ({self.V_max}) must exceed V_min ({self.V_min})")
        if self.fatigue and not self.calcium:
            raise ValueError("fatigue = true needs calcium = true (phi is driven by x)")
        if self.stop_flexion >= self.stop_extension:
            raise ValueError("stop_flexion must be below stop_extension")
        return self


def knee_from_config(cfg: KneeConfig, overrides: dict | None = None) -> KneePlant:
    """A :class:`KneePlant` from its config; ``overrides`` may hold (B,) arrays (cohorts)."""
    vals = cfg.model_dump()
    vals.update(overrides or {})
    if vals["load_change_time_s"] is None:
        vals["load_change_time_s"] = float("inf")
    kn = {f.name: vals[f.name] for f in dataclasses.fields(KneeParams)}
    mu = {f.name: vals[f.name] for f in dataclasses.fields(MuscleParams)}
    return KneePlant(
        params=KneeParams(**kn),
        muscle=MuscleParams(**mu),
        calcium=vals["calcium"],
        fatigue=vals["fatigue"],
    )


register_component("plant", "knee", KneeConfig, lambda cfg, ctx: knee_from_config(cfg))

# --------------------------------------------------------------------------- controllers


class RiseConfig(Strict):
    """RISE (3-17), (3-18). Gains in SI units of volts: ks V s/rad, beta V/s."""

    kind: Literal["rise"] = "rise"
    ks: float = Field(gt=0)
    beta: float = Field(ge=0)
    alpha1: float = Field(gt=0, description="1/s")
    alpha2: float = Field(gt=0, description="1/s")


class ConstantConfig(Strict):
    kind: Literal["constant"] = "constant"
    value: float = 0.0


def _n_out(ctx) -> int:
    return ctx.plant.n_u


def command_unit(ctx) -> str:
    """Unit of the command: the stimulation variable's ("V" or "us"), else the plant's."""
    stim = getattr(ctx.scenario, "stimulation", None)
    if stim is not None:
        return "V" if stim.variable == "amplitude" else "us"
    return ctx.plant.input_unit


register_component(
    "controller",
    "rise",
    RiseConfig,
    lambda cfg, ctx: Rise(
        ks=cfg.ks, beta=cfg.beta, alpha1=cfg.alpha1, alpha2=cfg.alpha2, dt=ctx.dt,
        n_out=_n_out(ctx), unit=command_unit(ctx),
    ),
)
register_component(
    "controller",
    "constant",
    ConstantConfig,
    lambda cfg, ctx: Constant(value=cfg.value, dt=ctx.dt, n_out=_n_out(ctx),
                              unit=command_unit(ctx)),
)



class PlaybackConfig(Strict):
    """An open-loop stimulation sequence: piecewise linear through (times_s, values),
    in the command unit (V for amplitude modulation); the identification protocols."""

    kind: Literal["playback"] = "playback"
    times_s: list[float] = Field(min_length=1, max_length=10_000)
    values: list[Annotated[float, Field(ge=0, le=1000)]] = Field(min_length=1, max_length=10_000)
    #: end the sequence (command 0 from then on) once a measured joint angle has risen this
    #: much above its start (deg); none: play it all
    stop_rise_deg: Annotated[float, Field(gt=0, le=90)] | None = None
    #: added to every sample at or above the stimulator's floor (``stimulation.lower``;
    #: V): places a protocol written for the population's median threshold above a
    #: person's own (``nmes threshold``). Samples below the floor (off) stay as they are.
    shift_v: float = Field(0.0, ge=0, le=100)

    @model_validator(mode="after")
    def _check(self):
        if len(self.times_s) != len(self.values):
            raise ValueError("times_s and values must have the same length")
        if any(b < a for a, b in zip(self.times_s, self.times_s[1:])) or self.times_s[0] < 0:
            raise ValueError("times_s must be >= 0 and non-decreasing")
        return self


def _playback(cfg: PlaybackConfig, ctx) -> Playback:
    v = breakpoints_to_samples(cfg.times_s, cfg.values, dt=ctx.dt,
                               duration_s=ctx.scenario.sim.duration_s)
    if cfg.shift_v:
        stim = getattr(ctx.scenario, "stimulation", None)
        floor = stim.lower if stim is not None and stim.lower > 0 else 1e-12
        v = np.where(v >= floor, v + cfg.shift_v, v)
    stop = float("inf") if cfg.stop_rise_deg is None else cfg.stop_rise_deg * RAD_PER_DEG
    return Playback(values=v, dt=ctx.dt, n_out=_n_out(ctx), unit=command_unit(ctx),
                    stop_rise=stop)


register_component("controller", "playback", PlaybackConfig, _playback)

# --------------------------------------------------------------------------- references


def _start_angle(start, ctx) -> float:
    if start == "rest":
        if not isinstance(ctx.plant, RestingPlant):
            return 0.0
        return float(ctx.plant.rest_angle(1)[0])
    return float(start) * RAD_PER_DEG


# The start window w(t) = 1 - exp(-(t / ramp_s)^3): 0 (no window) or 1 us ... one day
# (1 / ramp_s^3 overflowed or divided by zero outside that).
RAMP_MIN_S, RAMP_MAX_S = 1e-6, 86400.0
RampS = Annotated[float, Field(ge=0, le=RAMP_MAX_S, description="start window, s (0: none)")]


def _check_ramp(ramp_s: float) -> None:
    if 0 < ramp_s < RAMP_MIN_S:
        raise ValueError(f"ramp_s must be 0 (no window) or at least {RAMP_MIN_S:g} s "
                         f"(got {ramp_s:g})")


PERIOD_MIN_S, PERIOD_MAX_S = 1e-3, 1e6


def _check_periods(periods) -> None:
    """Periods of 1 ms ... 1e6 s (omega^4 of a 1e-300 s period overflowed)."""
    if any(not PERIOD_MIN_S <= p <= PERIOD_MAX_S for p in periods):
        bad = next(p for p in periods if not PERIOD_MIN_S <= p <= PERIOD_MAX_S)
        raise ValueError(f"periods_s must all be > 0 and in [{PERIOD_MIN_S:g}, "
                         f"{PERIOD_MAX_S:g}] s (got {bad:g})")


def _window_c(ramp_s: float) -> float:
    """c of w(t) = 1 - exp(-c t^3) for the window of ``ramp_s`` seconds."""
    return 0.0 if ramp_s == 0 else 1.0 / ramp_s**3


class SinesConfig(Strict):
    """q_d = start + w(t)(offset + sum A_i sin(2 pi t / T_i + phase_i) - start).

    w(t) = 1 - exp(-(t / ramp_s)^3) starts smoothly from rest (ramp_s = 0: no window).
    """

    kind: Literal["sines"] = "sines"
    offset_deg: float = Field(ge=-90, le=180)
    amplitudes_deg: list[float] = Field(min_length=1)
    periods_s: list[float] = Field(min_length=1)
    phases_deg: list[float] | None = None
    ramp_s: RampS = 2.0
    start: float | Literal["rest"] = "rest"
    joints: int = Field(default=1, ge=1, le=16)

    @model_validator(mode="after")
    def _check(self):
        if len(self.amplitudes_deg) != len(self.periods_s):
            raise ValueError("amplitudes_deg and periods_s must have the same length")
        _check_periods(self.periods_s)
        if self.phases_deg is not None and len(self.phases_deg) != len(self.periods_s):
            raise ValueError("phases_deg must have one entry per period")
        _check_ramp(self.ramp_s)
        return self


def _sines(cfg: SinesConfig, ctx):
    return SumOfSines(
        offset=cfg.offset_deg * RAD_PER_DEG,
        amplitudes=tuple(a * RAD_PER_DEG for a in cfg.amplitudes_deg),
        omegas=periods_to_omegas(cfg.periods_s),
        phases=tuple(p * RAD_PER_DEG for p in cfg.phases_deg or ()),
        start=_start_angle(cfg.start, ctx),
        window_c=_window_c(cfg.ramp_s),
        n=cfg.joints,
    )


class CyclesConfig(Strict):
    """Successive full cycles of the given periods, each offset +- amplitude, from the
    bottom: q_d = start + w(t)(offset - amplitude cos phi(t) - start), phi' stepping
    between 2 pi / T_k through C^4 blends of ``blend_s`` (the triple period of Table 3-3)."""

    kind: Literal["cycles"] = "cycles"
    offset_deg: float = Field(ge=-90, le=180)
    amplitude_deg: float = Field(gt=0, le=90)
    periods_s: list[float] = Field(min_length=1)
    blend_s: float = Field(default=0.5, gt=0)
    ramp_s: RampS = 2.0
    start: float | Literal["rest"] = "rest"
    joints: int = Field(default=1, ge=1, le=16)

    @model_validator(mode="after")
    def _check(self):
        _check_periods(self.periods_s)
        if self.blend_s > min(self.periods_s):
            raise ValueError(f"blend_s must be at most the shortest period "
                             f"({min(self.periods_s):g} s)")
        _check_ramp(self.ramp_s)
        return self


def _cycles(cfg: CyclesConfig, ctx):
    return CycleSequence(
        offset=cfg.offset_deg * RAD_PER_DEG,
        amplitude=cfg.amplitude_deg * RAD_PER_DEG,
        periods=tuple(float(p) for p in cfg.periods_s),
        blend_s=cfg.blend_s,
        start=_start_angle(cfg.start, ctx),
        window_c=_window_c(cfg.ramp_s),
        n=cfg.joints,
    )


class StepsConfig(Strict):
    """Smoothed steps (degree-9 smoothstep, C^4) of the given heights at the given times."""

    kind: Literal["steps"] = "steps"
    start: float | Literal["rest"] = "rest"
    steps_deg: list[float] = Field(min_length=1)
    times_s: list[float] = Field(min_length=1)
    rise_s: float = Field(default=1.0, gt=0, le=86400)
    joints: int = Field(default=1, ge=1, le=16)

    @model_validator(mode="after")
    def _check(self):
        if len(self.steps_deg) != len(self.times_s):
            raise ValueError("steps_deg and times_s must have the same length")
        return self


def _steps(cfg: StepsConfig, ctx):
    return SmoothSteps(
        start=_start_angle(cfg.start, ctx),
        steps=tuple(s * RAD_PER_DEG for s in cfg.steps_deg),
        times=tuple(cfg.times_s),
        rise_s=cfg.rise_s,
        n=cfg.joints,
    )


register_component("reference", "sines", SinesConfig, _sines)
register_component("reference", "steps", StepsConfig, _steps)
register_component("reference", "cycles", CyclesConfig, _cycles)

# --------------------------------------------------------------------------- sensors


class IdealSensorConfig(Strict):
    kind: Literal["ideal"] = "ideal"


class EncoderConfig(create_model("_EncoderBase", __base__=Strict, **dataclass_fields(
        EncoderSensor, {
            "counts_per_rev": {"ge": 16, "le": 2**24},
            "velocity_cutoff_hz": {"gt": 0}, "acceleration_cutoff_hz": {"gt": 0},
            "acceleration": {},
        }))):
    """The encoder sensor; defaults are :class:`~nmes.signals.sensors.EncoderSensor`'s
    (its noise is given here in degrees)."""

    kind: Literal["encoder"] = "encoder"
    noise_deg: float = Field(default=0.0, ge=0, le=10)


register_component("sensor", "ideal", IdealSensorConfig, lambda cfg, ctx: IdealSensor())
register_component("sensor", "encoder", EncoderConfig, lambda cfg, ctx: EncoderSensor(
    **cfg.model_dump(exclude={"kind", "noise_deg"}), noise_rad=cfg.noise_deg * RAD_PER_DEG))

# --------------------------------------------------------------------------- disturbances


class NoDisturbanceConfig(Strict):
    kind: Literal["none"] = "none"


class SpasticityConfig(Strict):
    """Sum of random sinusoids per subject (tau_d of (2-1)), drawn from the trial seed."""

    kind: Literal["spasticity"] = "spasticity"
    rms_nm: float = Field(ge=0, le=100)
    band_hz: list[Annotated[float, Field(ge=0, le=1000)]] = Field(
        default=[0.2, 2.0], min_length=2, max_length=2,
        description="[low, high] frequency band of the sinusoids, Hz")
    components: int = Field(default=4, ge=1, le=64)

    @model_validator(mode="after")
    def _check(self):
        if self.band_hz[0] > self.band_hz[1]:
            raise ValueError(f"band_hz must be [low, high] with low <= high (got "
                             f"{self.band_hz})")
        return self


register_component(
    "disturbance", "none", NoDisturbanceConfig, lambda cfg, ctx: NoDisturbance(n_q=ctx.plant.n_q)
)
register_component(
    "disturbance",
    "spasticity",
    SpasticityConfig,
    lambda cfg, ctx: spasticity(
        ctx.rngs, rms_nm=cfg.rms_nm, band_hz=tuple(cfg.band_hz), components=cfg.components,
        n_q=ctx.plant.n_q,
    ),
)
