"""Sensor scale and sign errors (issue 17): caught by rule, not by the trial's course.

Every scale factor of the matrix (0.5, 0.8, 1.25, 2 and the sign error -1, applied to
the angle and the velocity alike) is injected

- from the first sample: arming must be refused (R8 S1, the known posture), with no
  current ever sent;
- mid-trial, at several phases of the trajectory: the trial must stop, stimulation off
  at most 0.5 s after the change (R8 S2 catches it within max_rejects samples).

Two sets. The bench (simrig.py: the same loop and supervisor on a simulated clock)
runs every case deterministically at the phases of the 30 s trajectory (at rest under
sub-threshold current, the bottom, the middle and the top of the range). The real-time
set runs against the emulated RehaStim2, with the default timing limits: in the default
run each scale once from the first sample and once mid-trial; with
``NMES_HW_SCALE_REPEAT=20`` every case at three phases 20 times (docs/safety.md gives
the figures and the time it takes).
"""

from __future__ import annotations

import math
import os
import re
import warnings

import pytest
from hw_helpers import (
    MAX_ATTEMPTS,
    TIMING_FAULTS,
    MachineStallWarning,
    check_device_side,
    device_stalled_s,
    run_hw,
)
from simrig import BENCH_CFG, CachedReference, run_bench

from nmes.errors import ConfigError
from nmes.experiments.registry import build, get_scenario
from nmes.hardware.config import load_config
from nmes.hardware.interfaces import AngleSample
from nmes.hardware.supervisor import STEP_CHECK_MAX_DT_S, State, Supervisor, step_tolerance

SCALES = {"sensor-scale-0.5": 0.5, "sensor-scale-0.8": 0.8, "sensor-scale-1.25": 1.25,
          "sensor-scale-2": 2.0, "sensor-sign": -1.0}
STIM_OFF_BOUND_S = 0.5  # issue 17: stimulation off at most 0.5 s after the change
# R8 S2 latches after max_rejects consecutive rejects, one per 1 ms tick
DETECT_BOUND_S = BENCH_CFG.limits.max_rejects * 0.001 + 1e-6
# Phases of the default 30 s trajectory (trial seconds; angles measured on the bench):
# at rest with sub-threshold current flowing (4.0 deg, the smallest angle of the trial),
# near the bottom (6.6 deg), the middle (26 deg, rising at 45 deg/s), the top (53 deg).
BENCH_PHASES = {"rest": 1.0, "bottom": 10.85, "middle": 12.0, "top": 13.15}


@pytest.fixture(scope="module")
def scenario():
    built = build(get_scenario("rise-dual-period"), batch=1, seed=0)
    return built, CachedReference(built.reference)


def _states(run):
    return [f["new"] for k, _, f in run.events if k == "state"]


# --- the bench: deterministic -------------------------------------------------------------


@pytest.mark.parametrize("name", SCALES)
def test_bench_scale_from_first_sample_is_refused_at_arming(scenario, name):
    built, ref = scenario
    run = run_bench(built, inject=((name, 0.0),), duration_s=1.0, reference=ref)
    assert run.result.status == "fault"
    assert run.sup.fault.kind == "sensor-posture", run.sup.fault
    # the message names the scale (to the encoder's 0.044 deg at 4 deg: 1 %)
    ratio = float(re.search(r"; (-?[0-9.]+) times the known angle", run.sup.fault.message)[1])
    assert abs(ratio - SCALES[name]) <= 0.01 * abs(SCALES[name]) + 0.005, run.sup.fault.message
    assert "armed" not in _states(run) and "running" not in _states(run)
    assert run.rig.pulses == [] and not run.rig.started  # not one pulse, not even 0 mA


@pytest.mark.parametrize("phase", BENCH_PHASES)
@pytest.mark.parametrize("name", SCALES)
def test_bench_scale_change_mid_trial_stops_within_bound(scenario, name, phase):
    built, ref = scenario
    t_inj = BENCH_PHASES[phase]
    run = run_bench(built, inject=((name, t_inj),), duration_s=t_inj + 1.0, reference=ref)
    t_change = run.fired_at()
    assert t_change is not None and abs(run.t_trial(t_change) - t_inj) < 0.002
    before = [ma for t, ma in run.rig.pulses if t < t_change]
    assert before and before[-1] > 0, "no current at the change: the case would prove nothing"
    assert run.result.status == "fault"
    fault = run.sup.fault
    assert fault.kind == "sensor-rejects", fault
    assert fault.t - t_change <= DETECT_BOUND_S, (fault.t - t_change, fault)
    last = run.rig.last_nonzero_t()
    assert last - t_change <= STIM_OFF_BOUND_S
    assert all(ma == 0 for t, ma in run.rig.pulses if t > fault.t)  # off from the next pulse


def test_bench_correct_sensor_30s_is_never_stopped_and_keeps_a_margin(scenario):
    # The healthy trial: completed, no sample rejected, and the largest S2 mismatch and
    # the posture error well inside their tolerances (a margin, not only a pass).
    built, ref = scenario
    seen: list[AngleSample] = []

    class Tap:
        def __init__(self, inner):
            self.inner = inner

        def read(self):
            s = self.inner.read()
            seen.append(s)
            return s

    run = run_bench(built, duration_s=30.0, reference=ref, sensor_wrap=Tap)
    assert run.result.status == "completed", run.sup.fault
    assert run.sup.faults == [] and run.rejects() == []
    lim = BENCH_CFG.limits
    worst = 0.0
    for a, b in zip(seen, seen[1:]):
        dt = b.t - a.t
        if 0 < dt <= STEP_CHECK_MAX_DT_S:
            worst = max(worst, abs((b.q - a.q) - 0.5 * (a.dq + b.dq) * dt))
    print(f"largest S2 mismatch {math.degrees(worst):.3f} deg "
          f"(tolerance {math.degrees(step_tolerance(lim, 0.001)):.3f} deg at 1 ms)")
    assert worst <= 0.25 * step_tolerance(lim, 0.001)
    # over longer spacings (a stalled loop) the healthy mismatch stays below half the
    # tolerance; pairs of samples 1-100 ms apart, from the same healthy trial
    uniq = [s for a, s in zip(seen, seen[1:]) if s.t != a.t]
    for n in (5, 10, 20, 50, 80, 100):
        pairs = zip(uniq, uniq[n:])
        err = max(abs((b.q - a.q) - 0.5 * (a.dq + b.dq) * (b.t - a.t)) for a, b in pairs)
        assert err <= 0.5 * step_tolerance(lim, n * 0.001), (n, math.degrees(err))
    posture = [f for k, _, f in run.events if k == "posture"]
    assert posture and posture[0]["ok"]
    err = abs(posture[0]["q_deg"] - BENCH_CFG.calibration.rest_angle_deg)
    assert err <= 0.25 * lim.posture_tolerance_deg, err


# --- S1 and its configuration ---------------------------------------------------------------


class _Stim:
    n_channels = 1

    def __init__(self):
        self.sent, self.events = [], []

    def arm(self):
        self.events.append("arm")

    def set_intensity(self, currents):
        self.sent.append(currents)

    def keep_alive(self):
        pass

    def poll(self):
        return None

    def stop(self):
        self.events.append("stop")
        return True

    def close(self):
        pass


def _idle_supervisor():
    stim = _Stim()
    return Supervisor(stim, BENCH_CFG, clock=lambda: 1.0, watchdog_thread=False), stim


def _rest(q_deg, n=100, t_end=1.0, wobble_deg=0.0):
    return [AngleSample(t_end - 0.001 * (n - 1 - i),
                        math.radians(q_deg + wobble_deg * (i % 2)), 0.0) for i in range(n)]


@pytest.mark.parametrize(
    "samples,kind,words",
    [
        (_rest(3.98 + 0.6), "sensor-posture", "reads 4.58 deg"),  # offset above tolerance
        (_rest(3.98, wobble_deg=0.3), "sensor-posture", "not still"),
        (_rest(3.98, t_end=0.9), "sensor-stale", "no fresh sample"),
        ([AngleSample(1.0, math.nan, 0.0)], "sensor-posture", "non-finite"),
        ([], "sensor-posture", "no sensor sample"),
    ],
)
def test_posture_check_refuses(samples, kind, words):
    sup, stim = _idle_supervisor()
    assert sup.check_posture(samples, 1.0) is False
    assert sup.state is State.FAULT and sup.fault.kind == kind and words in sup.fault.message
    assert stim.sent == [] and "arm" not in stim.events


def test_arming_needs_a_passing_posture_check_each_time():
    sup, stim = _idle_supervisor()
    assert sup.check_posture(_rest(3.98 + 0.4), 1.0)  # within 0.5 deg: passes
    sup.arm(1.0)
    assert sup.state is State.ARMED
    sup.stop(1.0)
    sup.arm(1.0)  # a second arming without a new check is refused
    assert sup.state is State.FAULT and sup.fault.kind == "sensor-posture"
    assert "no passing known-posture check" in sup.fault.message
    sup.check_posture(_rest(3.98), 1.0)
    sup.rearm(1.0)
    assert sup.state is State.ARMED and stim.sent == []


@pytest.mark.parametrize(
    "cfg,field",
    [
        ({"calibration": {"rest_angle_deg": 2.0}}, "calibration.rest_angle_deg"),  # < 2.5
        ({"calibration": {"rest_angle_deg": 90.0}}, "calibration.rest_angle_deg"),
        ({"limits": {"posture_still_deg": 0.6}}, "limits.posture_still_deg"),
    ],
)
def test_a_posture_that_cannot_catch_a_20_percent_scale_is_refused_at_load(cfg, field):
    with pytest.raises(ConfigError) as e:
        load_config(cfg)
    assert field in str(e.value) and "\n" not in str(e.value)


def test_a_pin_posture_with_a_wider_tolerance_is_accepted():
    cfg = load_config({"calibration": {"rest_angle_deg": 40.0},
                       "limits": {"posture_tolerance_deg": 2.0}})
    assert cfg.limits.posture_tolerance_deg / cfg.calibration.rest_angle_deg <= 0.2


# --- real time, against the emulated RehaStim2 -------------------------------------------------

REPEAT = int(os.environ.get("NMES_HW_SCALE_REPEAT", "0") or 0)
# Real-time phases (trial seconds): at rest under sub-threshold current (4 deg), rising
# through 16 deg, and near the top (45 deg at 8.6 s). The default run takes one.
RT_PHASES = {"rest": 1.0, "rising": 1.5, "top": 8.6} if REPEAT else {"rising": 1.5}
REPS = range(max(REPEAT, 1))
# Rejects that R8 S2 (and the range checks before it) give at a change of scale
S2_REASONS = {"inconsistent velocity", "jump", "out of range", "implausible velocity"}


# A timing fault this soon after the change ended the trial before S2 could be judged.
TIMING_GRACE_S = 0.05


def _run_to_the_change(tmp_path, name, at_s, duration, grace_s=TIMING_GRACE_S):
    """A trial whose injected change was judged by the scale checks.

    These trials run with the default timing limits (10 ms stale, 50 ms heartbeat,
    20 ms control gap), not the relaxed ones of the other rows: under the relaxed
    limits two valid samples may be up to about 120 ms apart, and S2's tolerance over
    such a spacing (0.5 deg + A dt^2 / 4) is wider than a 20 % change at the rest angle
    (docs/safety.md). With the defaults a spacing beyond 21 ms is a timing fault.
    Whole-machine stalls then end some trials with a timing fault (hw_helpers). When
    that fault came before the change or within TIMING_GRACE_S after it, the scale
    checks were not what stopped the trial, and the trial is run again (at most
    MAX_ATTEMPTS times, with a warning). A timing fault later than that after the
    change is judged like any other outcome: there S2 has missed. (At arming,
    ``grace_s`` is infinite: a timing fault there means the posture was never judged.)
    """
    for attempt in range(1, MAX_ATTEMPTS + 1):
        where = tmp_path / f"attempt-{attempt}"
        where.mkdir()
        tr = run_hw(where, "--inject", f"{name}@{at_s}", duration=duration, defaults=True)
        check_device_side(tr)
        ff = tr.metrics.get("first_fault") or {}
        t_change = tr.metrics.get("injected", {}).get(name)
        machine = ff.get("kind") in TIMING_FAULTS and (
            t_change is None or ff["t_s"] <= t_change + grace_s
        )
        if not machine or attempt == MAX_ATTEMPTS:
            return tr
        warnings.warn(f"{name}@{at_s} run again (attempt {attempt + 1}): timing fault "
                      f"at the change or before it: {ff}", MachineStallWarning, stacklevel=2)
    raise AssertionError("unreachable")


@pytest.mark.parametrize("rep", REPS)
@pytest.mark.parametrize("name", SCALES)
def test_emulator_scale_from_first_sample_is_refused_at_arming(tmp_path, name, rep):
    tr = _run_to_the_change(tmp_path, name, 0, 2.5, grace_s=math.inf)
    assert tr.rc == 3 and tr.metrics["status"] == "fault", tr.metrics
    assert tr.metrics["first_fault"]["kind"] == "sensor-posture", tr.metrics["first_fault"]
    assert tr.record.nonzero() == []  # the device never delivered a non-zero pulse
    states = [r["new"] for r in tr.log if r["k"] == "state"]
    assert "armed" not in states and "running" not in states


@pytest.mark.parametrize("rep", REPS)
@pytest.mark.parametrize("phase", RT_PHASES)
@pytest.mark.parametrize("name", SCALES)
def test_emulator_scale_change_mid_trial_stops_within_bound(tmp_path, name, phase, rep):
    t_inj = RT_PHASES[phase]
    tr = _run_to_the_change(tmp_path, name, t_inj, t_inj + 2.0)
    assert tr.rc == 3 and tr.metrics["status"] == "fault", tr.metrics
    t_change = tr.injected_t(name)
    fault = next(r for r in tr.log if r["k"] == "fault")
    # Detected by S2 at the change: its rejects latch sensor-rejects
    rejects = [r["why"] for r in tr.log if r["k"] == "reject" and t_change <= r["t"] <= fault["t"]]
    assert fault["fault"] == "sensor-rejects", tr.metrics["first_fault"]
    assert rejects and set(rejects) <= S2_REASONS, (rejects, tr.metrics["first_fault"])
    before = [p for p in tr.record.nonzero() if p.t < t_change]
    assert before, "no current before the change: the case would prove nothing"
    last = tr.record.last_nonzero_t()
    assert last - t_change <= STIM_OFF_BOUND_S, (last - t_change)
    # the supervisor's own share: detected within max_rejects ticks, net of a
    # whole-machine stall (hw_helpers.device_stalled_s)
    assert fault["t"] - t_change - device_stalled_s(tr, t_change, fault["t"]) <= 0.05
