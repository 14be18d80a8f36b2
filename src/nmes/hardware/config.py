"""Hardware trial configuration: schema, units, and the dose checks done at load (R2, R13).

A configuration is a TOML (or JSON) document; every number carries its unit in its name.
``load_config`` either returns a frozen ``HardwareConfig`` or raises ``ConfigError`` with
one line naming the field and what is allowed. It never raises anything else (fuzzed in
``tests/hardware/test_fuzz.py``).
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from nmes.errors import ConfigError
from nmes.io.inputs import read_small

from . import sciencemode as sm
from .calibration import Calibration

# Limits from safety.md ("Limits" table; sources there).
IRMS_MAX_MA = 50.0  # IEC 60601-2-10 as quoted
CURRENT_DENSITY_MAX_MA_CM2 = 2.0  # r.m.s.; Hasomed: must not exceed
POWER_DENSITY_MAX_W_CM2 = 0.1  # RehaStim2 manual
ENERGY_PER_PULSE_MAX_J = 0.300  # into 500 ohm, IEC 60601-2-10 as quoted
PEAK_VOLTAGE_MAX_V = 154.0  # RehaStim2 compliance (the IEC bound is 500 V)
# R8 S1 must refuse a sensor whose scale is off by this fraction or more (issue 17: the
# matrix's 0.8 and 1.25): a known posture closer to the sensor's zero than
# posture_tolerance_deg / SCALE_ERROR_CAUGHT cannot tell such a scale from the truth.
SCALE_ERROR_CAUGHT = 0.2


SESSION_MAX_S = 4 * 3600.0  # s, the longest session a configuration may allow (R9)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class StimulationSection(_Strict):
    channels: tuple[int, ...] = Field((1,), min_length=1, max_length=sm.N_CHANNELS)
    pulse_width_us: int = Field(100, ge=sm.PULSE_WIDTH_MIN_US, le=sm.PULSE_WIDTH_MAX_US)
    frequency_hz: float = Field(30.0, gt=0.97, le=125.0, allow_inf_nan=False)
    waveform: Literal["biphasic-symmetric"] = "biphasic-symmetric"  # charge balanced

    @model_validator(mode="after")
    def _check(self) -> StimulationSection:
        if len(set(self.channels)) != len(self.channels) or any(
            not 1 <= c <= sm.N_CHANNELS for c in self.channels
        ):
            raise ValueError(f"channels must be distinct integers in [1, {sm.N_CHANNELS}]")
        sm.main_time_code(1000.0 / self.frequency_hz)  # raises ProtocolError if out of range
        return self


class ElectrodeSection(_Strict):
    area_cm2: float = Field(50.0, gt=0.0, le=1000.0, allow_inf_nan=False)
    # >= 100 ohm: a skin-electrode load is hundreds of ohms; a smaller one would pass the
    # peak-voltage and energy checks of R2 by understating them
    load_ohm: float = Field(500.0, ge=100.0, le=10000.0, allow_inf_nan=False)


class CalibrationSection(_Strict):
    threshold_ma: float = Field(36.0, allow_inf_nan=False)  # emulated subject: about 17 V
    max_tolerated_ma: float = Field(120.0, allow_inf_nan=False)
    knots_v: tuple[float, ...] = (0.0, 60.0)
    knots_ma: tuple[float, ...] = (0.0, 120.0)
    # The known posture of the arming check (R8 S1, supervisor.py): the angle the sensor
    # must read with the leg at rest before any current flows, measured independently
    # of the sensor (an inclinometer on the lever, or a pin/stop of the machine) when the
    # sensor is fitted. Default: the emulated default subject, whose unforced leg rests
    # where (2-2) and (2-3) balance, at 3.98 deg (nmes.plants.knee.KneePlant.rest_angle).
    rest_angle_deg: float = Field(3.98, allow_inf_nan=False)


class LimitsSection(_Strict):
    cap_ma: float = Field(100.0, gt=0.0, le=sm.CURRENT_MAX_MA, allow_inf_nan=False)
    # R4 suggests about one 2 mA step per pulse; the default RISE scenario changes its
    # command by up to 3 V (6 mA) per pulse at the 99th percentile in simulation, and a
    # 2 mA limit made the closed loop oscillate (RMS error 14 deg instead of 2). 8 mA per
    # pulse still ramps from 0 over at least 3 pulses to any current above 16 mA.
    slew_ma_per_pulse: float = Field(8.0, ge=2.0, le=20.0, allow_inf_nan=False)
    heartbeat_timeout_s: float = Field(0.05, gt=0.0, le=0.5, allow_inf_nan=False)
    # R8 sensor validation. Every bound below has a largest value at which it still acts
    # on a knee (a shank angle within +-180 deg, a few thousand deg/s) or in a session; a
    # larger one would switch the check off, which R8 and R9 do not allow.
    sensor_min_deg: float = Field(-30.0, ge=-180.0, allow_inf_nan=False)
    sensor_max_deg: float = Field(120.0, le=180.0, allow_inf_nan=False)
    max_velocity_deg_s: float = Field(1500.0, gt=0.0, le=5000.0, allow_inf_nan=False)
    max_jump_deg: float = Field(10.0, gt=0.0, le=90.0, allow_inf_nan=False)
    # R8 S2: the angle change between two valid samples must agree with the sensor's own
    # velocity (trapezoid over the samples' timestamps) to within this. The emulated
    # encoder agrees to 0.04 deg (1 ms apart; largest seen in 30 s trials in
    # docs/safety.md). A scale change from 1 to k at angle q moves the angle by
    # (k - 1) q with no matching velocity: caught when |k - 1| |q| exceeds this, e.g. a
    # 20 % change at 2.5 deg and above (the default subject rests at 4 deg).
    max_step_mismatch_deg: float = Field(0.5, gt=0.0, le=10.0, allow_inf_nan=False)
    # ... plus max_acceleration_deg_s2 dt^2 / 4, the trapezoid's worst error over a
    # spacing dt when |q''| stays below this. The emulated leg (a static muscle: its
    # torque steps with every pulse) needs 750 deg/s^2 over 50 ms spacings; measured
    # healthy mismatch 0.05 / 0.21 / 0.47 / 1.04 deg at 1 / 20 / 50 / 100 ms against a
    # tolerance of 0.50 / 0.60 / 1.13 / 3.0 deg (docs/safety.md).
    max_acceleration_deg_s2: float = Field(1000.0, gt=0.0, le=1.0e5, allow_inf_nan=False)
    # R8 S1: the arming check. The leg must be still (angle span within posture_still_deg
    # over posture_window_s) and read calibration.rest_angle_deg within
    # posture_tolerance_deg; the emulated encoder reads it to 0.02 deg (its resolution
    # is 0.044 deg). A scale k from the first sample is refused when
    # |k - 1| |rest_angle_deg| > posture_tolerance_deg.
    posture_tolerance_deg: float = Field(0.5, gt=0.0, le=10.0, allow_inf_nan=False)
    posture_still_deg: float = Field(0.2, gt=0.0, le=5.0, allow_inf_nan=False)
    posture_window_s: float = Field(0.1, ge=0.01, le=2.0, allow_inf_nan=False)
    max_rejects: int = Field(5, ge=1, le=1000)
    stale_s: float = Field(0.010, gt=0.0, le=1.0, allow_inf_nan=False)
    stuck_s: float = Field(1.0, gt=0.0, le=10.0, allow_inf_nan=False)
    # R9 trial aborts
    angle_min_deg: float = Field(-20.0, allow_inf_nan=False)
    angle_max_deg: float = Field(85.0, allow_inf_nan=False)
    tracking_error_max_deg: float = Field(30.0, gt=0.0, le=180.0, allow_inf_nan=False)
    tracking_error_time_s: float = Field(1.0, gt=0.0, le=60.0, allow_inf_nan=False)
    saturation_time_s: float = Field(3.0, gt=0.0, le=60.0, allow_inf_nan=False)
    session_max_s: float = Field(1800.0, gt=0.0, le=SESSION_MAX_S, allow_inf_nan=False)
    # at most what the device can give over the longest session (130 mA x 500 us x
    # 125 Hz x 4 h = 117,000 mC), so that the limit can still be reached
    charge_max_mc: float = Field(100.0, gt=0.0, le=1.0e5, allow_inf_nan=False)
    # R3: a controller output beyond this magnitude is a fault, not something to clamp
    max_command_v: float = Field(150.0, gt=0.0, le=500.0, allow_inf_nan=False)  # IEC peak

    @model_validator(mode="after")
    def _check(self) -> LimitsSection:
        if not self.sensor_min_deg < self.angle_min_deg < self.angle_max_deg:
            raise ValueError("need sensor_min_deg < angle_min_deg < angle_max_deg")
        if not self.angle_max_deg < self.sensor_max_deg:
            raise ValueError("need angle_max_deg < sensor_max_deg")
        return self


class LoopSection(_Strict):
    rate_hz: float = Field(1000.0, ge=100.0, le=5000.0, allow_inf_nan=False)
    spin_s: float = Field(0.0003, ge=0.0, le=0.01, allow_inf_nan=False)
    # R7 policy. The example values of safety.md (5 in a row, 1 % in a second) aborted
    # every trial on a shared 2-core machine under load (6.6 % of ticks more than 1 ms
    # late, p99 4 ms, longest gap 7.4 ms), although control uses the measured interval;
    # the defaults abort on sustained lateness (20 ms in a row, 20 % of a second) and on
    # any gap above 20 ms. Tighten them on a dedicated machine (docs/hardware.md).
    overrun_max_consecutive: int = Field(20, ge=1, le=1000)
    overrun_max_fraction: float = Field(0.2, gt=0.0, le=1.0, allow_inf_nan=False)
    overrun_max_gap_s: float = Field(0.020, gt=0.0, le=1.0, allow_inf_nan=False)
    # SCHED_FIFO priority for the loop thread (Linux; needs CAP_SYS_NICE, else ignored and
    # logged), 0 = normal scheduling. On a loaded shared machine normal scheduling showed
    # 44 ms stalls of the loop, which the gap rule (rightly) aborts.
    realtime_priority: int = Field(10, ge=0, le=99)


class HardwareConfig(_Strict):
    stimulation: StimulationSection = StimulationSection()
    electrode: ElectrodeSection = ElectrodeSection()
    calibration: CalibrationSection = CalibrationSection()
    limits: LimitsSection = LimitsSection()
    loop: LoopSection = LoopSection()

    def calibration_map(self) -> Calibration:
        c = self.calibration
        return Calibration(
            threshold_ma=c.threshold_ma,
            max_tolerated_ma=c.max_tolerated_ma,
            knots_v=tuple(float(v) for v in c.knots_v),
            knots_ma=tuple(float(v) for v in c.knots_ma),
        )

    @property
    def current_limit_ma(self) -> int:
        """min(device max, subject max, configured cap) on the 2 mA grid (R1)."""
        lim = min(self.limits.cap_ma, self.calibration.max_tolerated_ma, sm.CURRENT_MAX_MA)
        return int(sm.CURRENT_STEP_MA * math.floor(lim / sm.CURRENT_STEP_MA))

    @property
    def interval_ms(self) -> float:
        return sm.main_time_ms(sm.main_time_code(1000.0 / self.stimulation.frequency_hz))

    @property
    def pulse_rate_hz(self) -> float:
        """The rate the device really pulses at (0.5 ms interval resolution)."""
        return 1000.0 / self.interval_ms


def dose(cfg: HardwareConfig, current_ma: float | None = None) -> dict[str, float]:
    """Dose figures at a peak current for a symmetric biphasic pulse (safety.md formulas)."""
    i = (cfg.current_limit_ma if current_ma is None else current_ma) * 1e-3  # A
    pw = cfg.stimulation.pulse_width_us * 1e-6  # s per phase
    f = cfg.pulse_rate_hz
    r = cfg.electrode.load_ohm
    area = cfg.electrode.area_cm2
    i_rms = i * math.sqrt(2.0 * pw * f)
    return {
        "i_rms_ma": i_rms * 1e3,
        "current_density_ma_cm2": i_rms * 1e3 / area,
        "power_density_w_cm2": i_rms**2 * r / area,
        "energy_per_pulse_j": i**2 * r * 2.0 * pw,
        "peak_voltage_v": i * r,
        "charge_per_phase_uc": i * pw * 1e6,
    }


def check_dose(cfg: HardwareConfig) -> None:
    """Refuse a configuration whose worst case breaches the safety.md limits (R2)."""
    d = dose(cfg)
    checks = (
        ("i_rms_ma", IRMS_MAX_MA, "mA r.m.s."),
        ("current_density_ma_cm2", CURRENT_DENSITY_MAX_MA_CM2, "mA/cm^2 r.m.s."),
        ("power_density_w_cm2", POWER_DENSITY_MAX_W_CM2, "W/cm^2"),
        ("energy_per_pulse_j", ENERGY_PER_PULSE_MAX_J, "J per pulse"),
        ("peak_voltage_v", PEAK_VOLTAGE_MAX_V, "V peak"),
    )
    for key, lim, unit in checks:
        if d[key] > lim:
            raise ConfigError(
                "limits.cap_ma",
                f"at {cfg.current_limit_ma} mA, {cfg.stimulation.pulse_width_us} us, "
                f"{cfg.pulse_rate_hz:.1f} Hz the {key} is {d[key]:.3g} {unit}, above the "
                f"limit {lim} {unit}; lower the cap or pulse width, or enlarge the electrode",
            )


def config_from_mapping(data: Any) -> HardwareConfig:
    if not isinstance(data, dict):
        raise ConfigError("", "a hardware configuration must be a table of sections")
    try:
        cfg = HardwareConfig.model_validate(_lists_to_tuples(data))
    except ValidationError as e:
        err = e.errors()[0]
        loc = ".".join(str(x) for x in err.get("loc", ())) or "config"
        raise ConfigError(loc, _one_line(err.get("msg", "invalid value"))) from None
    except (ValueError, TypeError, ArithmeticError, RecursionError) as e:
        raise ConfigError("config", _one_line(str(e))) from None
    cfg.calibration_map()  # raises ConfigError naming the bad calibration field
    check_dose(cfg)
    check_posture(cfg)
    return cfg


def check_posture(cfg: HardwareConfig) -> None:
    """Refuse a known posture that the arming check (R8 S1) could not use."""
    rest = cfg.calibration.rest_angle_deg
    lim = cfg.limits
    if not lim.angle_min_deg < rest < lim.angle_max_deg:
        raise ConfigError(
            "calibration.rest_angle_deg",
            f"must be inside the angle limits ({lim.angle_min_deg}, {lim.angle_max_deg}) deg "
            f"(got {rest})",
        )
    need = lim.posture_tolerance_deg / SCALE_ERROR_CAUGHT
    if abs(rest) < need:
        raise ConfigError(
            "calibration.rest_angle_deg",
            f"a known posture {rest} deg from the sensor's zero with a tolerance of "
            f"{lim.posture_tolerance_deg} deg cannot catch a {SCALE_ERROR_CAUGHT:.0%} scale "
            f"error; need |rest_angle_deg| >= {need:g} deg (a pin or stop of the machine) "
            "or a smaller limits.posture_tolerance_deg",
        )
    if lim.posture_still_deg > lim.posture_tolerance_deg:
        raise ConfigError(
            "limits.posture_still_deg",
            f"must not exceed limits.posture_tolerance_deg = {lim.posture_tolerance_deg} "
            f"(got {lim.posture_still_deg})",
        )


def load_config(source: str | bytes | Path | dict | None) -> HardwareConfig:
    """Parse and validate a configuration (dict, TOML/JSON text or a file path)."""
    if source is None:
        return config_from_mapping({})
    if isinstance(source, dict):
        return config_from_mapping(source)
    if isinstance(source, Path):
        return _parse_text(read_small(source, "--config"), str(source))
    return _parse_text(source, "config")


def _parse_text(raw: str | bytes, where: str) -> HardwareConfig:
    if isinstance(raw, bytes):
        try:
            raw = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise ConfigError(where, "is not UTF-8 text") from None
    try:
        if raw.lstrip().startswith("{"):
            data = json.loads(raw)
        else:
            data = tomllib.loads(raw)
    except (ValueError, RecursionError) as e:
        raise ConfigError(where, f"is not valid TOML or JSON: {_one_line(str(e))}") from None
    return config_from_mapping(data)


def _lists_to_tuples(x: Any, depth: int = 0) -> Any:
    if depth > 20:
        raise ValueError("configuration nested too deeply")
    if isinstance(x, dict):
        return {k: _lists_to_tuples(v, depth + 1) for k, v in x.items()}
    if isinstance(x, list):
        return tuple(_lists_to_tuples(v, depth + 1) for v in x)
    return x


def _one_line(s: str) -> str:
    return " ".join(s.split())[:300]
