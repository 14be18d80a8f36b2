"""Configuration loader (fuzzed, R2, R13), calibration map (R1), trial log (R12), and the
driver/device checks that keep stimulation from happening before arming (R11)."""

from __future__ import annotations

import json
import math
import os
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nmes.errors import ConfigError
from nmes.hardware import sciencemode as sm
from nmes.hardware.calibration import Calibration
from nmes.hardware.config import dose, load_config
from nmes.hardware.emulator import EmulatedRehastim2, SubjectModel
from nmes.hardware.interfaces import DeviceError
from nmes.hardware.rehastim2 import Rehastim2, _validate_currents
from nmes.hardware.triallog import TrialLog, read_log

# --- configuration loader -----------------------------------------------------------

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
    st.text(max_size=8),
)
values = st.recursive(
    scalars, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c,
                                                                  max_size=4), max_leaves=12
)
SECTIONS = ["stimulation", "electrode", "calibration", "limits", "loop", "bogus"]
FIELDS = ["channels", "pulse_width_us", "frequency_hz", "area_cm2", "load_ohm", "cap_ma",
          "threshold_ma", "max_tolerated_ma", "knots_v", "knots_ma", "stale_s", "rate_hz",
          "slew_ma_per_pulse", "angle_max_deg", "x"]
configs = st.dictionaries(
    st.sampled_from(SECTIONS), st.dictionaries(st.sampled_from(FIELDS), values, max_size=5),
    max_size=4,
)


@settings(max_examples=1500, deadline=None)
@given(configs)
def test_fuzz_loader_structured(data):
    try:
        cfg = load_config(data)
    except ConfigError as e:
        assert "\n" not in str(e)
        return
    # accepted: it must satisfy the dose limits and the current-limit rule (R1, R2)
    d = dose(cfg)
    assert d["i_rms_ma"] <= 50.0 and d["current_density_ma_cm2"] <= 2.0
    assert d["power_density_w_cm2"] <= 0.1 and d["energy_per_pulse_j"] <= 0.3
    assert cfg.current_limit_ma <= min(cfg.limits.cap_ma, cfg.calibration.max_tolerated_ma, 130)


@settings(max_examples=1500, deadline=None)
@given(st.one_of(st.binary(max_size=200), st.text(max_size=200)))
def test_fuzz_loader_raw_text(raw):
    try:
        load_config(raw)
    except ConfigError as e:
        assert "\n" not in str(e)


@pytest.mark.parametrize("section, field, value", [
    ("limits", "sensor_max_deg", 1e308), ("limits", "sensor_min_deg", -1e308),
    ("limits", "max_velocity_deg_s", 1e308), ("limits", "max_jump_deg", 1e308),
    ("limits", "max_step_mismatch_deg", 1e308), ("limits", "max_acceleration_deg_s2", 1e308),
    ("limits", "posture_tolerance_deg", 1e308), ("limits", "posture_still_deg", 1e308),
    ("limits", "tracking_error_max_deg", 1e308), ("limits", "tracking_error_time_s", 1e308),
    ("limits", "saturation_time_s", 1e308), ("limits", "session_max_s", 1e308),
    ("limits", "charge_max_mc", 1e308), ("limits", "max_command_v", 1e308),
    ("electrode", "load_ohm", 1e-300),
])
def test_a_value_that_would_switch_a_check_off_is_refused(section, field, value):
    """Each sensor check (R8) and trial abort (R9) stays able to act: a configured bound
    past a knee's range, or past what the device gives in a session, is refused at load."""
    with pytest.raises(ConfigError) as e:
        load_config({section: {field: value}})
    assert f"{section}.{field}" in str(e.value) and "\n" not in str(e.value)


def test_dose_breach_refused_at_load():
    # 130 mA at 500 us and 100 Hz into a 5 cm^2 electrode: far above the density limits
    with pytest.raises(ConfigError, match="limits.cap_ma"):
        load_config({"stimulation": {"pulse_width_us": 500, "frequency_hz": 100.0},
                     "electrode": {"area_cm2": 5.0},
                     "calibration": {"max_tolerated_ma": 130.0, "knots_ma": (0.0, 130.0)},
                     "limits": {"cap_ma": 130.0}})


# --- calibration map ------------------------------------------------------------------


@settings(max_examples=1000, deadline=None)
@given(
    st.floats(-1e3, 1e3),
    st.floats(-1e3, 1e3),
    st.floats(1.0, 130.0),
)
def test_calibration_clamped_monotonic_on_grid(v1, v2, cap):
    cal = Calibration(threshold_ma=20.0, max_tolerated_ma=120.0, knots_v=(0.0, 20.0, 60.0),
                      knots_ma=(0.0, 40.0, 120.0))
    a, b = sorted((v1, v2))
    ma, mb = cal.to_ma(a, cap), cal.to_ma(b, cap)
    assert 0 <= ma <= mb <= min(cap, 120.0) and ma % 2 == 0 and mb % 2 == 0


def test_calibration_refuses_nonfinite_and_bad_tables():
    cal = Calibration.linear(threshold_ma=20, max_tolerated_ma=100, volts_at_max=50)
    with pytest.raises(ValueError):
        cal.to_ma(math.nan, 100)
    with pytest.raises(ConfigError):
        Calibration(threshold_ma=20, max_tolerated_ma=100, knots_v=(0, 10, 5),
                    knots_ma=(0, 10, 20))
    with pytest.raises(ConfigError):
        Calibration(threshold_ma=20, max_tolerated_ma=100, knots_v=(0, 10), knots_ma=(0, 200))


# --- driver validation (hazards 4-6) -------------------------------------------------


@pytest.mark.parametrize("bad", [(math.nan,), (3.7,), (3,), (-2,), (102,), (True,), (2, 2), ()])
def test_driver_refuses_bad_currents(bad):
    with pytest.raises(ValueError):
        _validate_currents(bad, 1, 100)


def test_no_stimulation_before_arming():
    cfg = load_config(None)
    with EmulatedRehastim2(SubjectModel(calibration=cfg.calibration_map())) as emu:
        # (a long acknowledgement bound: the refusal is tested here, not the 150 ms of R6)
        d = Rehastim2(emu.port, cfg, ack_timeout_s=5.0)
        with pytest.raises(DeviceError):
            d.set_intensity((20,))  # the driver refuses before InitChannelListMode
        # and the device itself refuses an update sent before InitChannelListMode
        frame = sm.start_channel_list_mode(7, [sm.ChannelSetting(20, 100)])
        d._send_command(sm.Command.START_CHANNEL_LIST_MODE, sm.decode_frame(frame).data)
        with pytest.raises(DeviceError, match="wrong-mode"):
            while True:  # poll() raises the refusal, or no-ack after 5 s
                d.poll()
                time.sleep(0.001)
        d.close()
        rec = emu.record()
    assert rec.pulses == []
    assert any("before InitChannelListMode" in v for _, v in rec.violations)


# --- trial log -------------------------------------------------------------------------


def _last_line_on_disk(p) -> dict:
    data = p.read_bytes()
    return json.loads(data[data.rstrip(b"\n").rfind(b"\n") + 1 :])


def test_trial_log_flushes_within_100ms_and_survives_truncation(tmp_path):
    # R12 on the log's own clock (a fake one: the property is about the log, not about
    # how the machine schedules this test): while samples are logged at 1 kHz, what is
    # on disk is never more than 100 ms behind the newest sample, without close().
    p = tmp_path / "log.jsonl"
    now = [0.0]
    log = TrialLog(p, clock=lambda: now[0])
    log.event("meta", 0.0, note="start")
    worst = 0.0
    for k in range(1, 1001):
        now[0] = k * 0.001
        log.sample(now[0], 0.0, math.nan if k == 5 else 0.1, 0.0, k != 5)
        last = _last_line_on_disk(p)
        worst = max(worst, now[0] - (last["t"] if last["k"] == "sample" else 0.0))
    assert worst <= 0.100, worst
    assert worst >= 0.040  # the log buffers (about 50 ms): this test can see a lag
    # a state change or a fault is written through at once
    now[0] += 0.001
    log.event("fault", now[0], fault="x")
    assert _last_line_on_disk(p)["k"] == "fault"
    on_disk = read_log(p)
    assert any(r["k"] == "sample" and math.isnan(r["q"]) for r in on_disk)
    with open(p, "ab") as f:
        f.write(b'{"k":"sample","t":1.0,"q":')  # a line cut short by a kill
    assert len(read_log(p)) == len(on_disk)
    log.close()
    assert all(json.loads(line) for line in open(p).read().splitlines()[:3])
    os.remove(p)


def test_supervisor_imports_nothing_from_experiments_sim_or_report():
    import ast
    import importlib.util

    seen, todo = set(), ["nmes.hardware.supervisor"]
    while todo:
        mod = todo.pop()
        if mod in seen:
            continue
        seen.add(mod)
        spec = importlib.util.find_spec(mod)
        if spec is None or not spec.origin or not spec.origin.endswith(".py"):
            continue
        tree = ast.parse(open(spec.origin).read())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = mod.rsplit(".", node.level)[0]
                todo.append(f"{base}.{node.module}" if node.module else base)
            elif isinstance(node, ast.ImportFrom) and node.module.startswith("nmes"):
                todo.append(node.module)
            elif isinstance(node, ast.Import):
                todo += [a.name for a in node.names if a.name.startswith("nmes")]
    bad = {m for m in seen if m.startswith(("nmes.experiments", "nmes.sim", "nmes.report"))}
    assert not bad, bad
