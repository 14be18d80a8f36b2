"""Property-based state-machine test of the supervisor (hypothesis).

Random sequences of arm / rearm / start / stop / heartbeats / sensor samples (valid,
NaN, spikes, stale) / controller commands (finite, NaN, inf, huge, negative) / device
errors / emergency stops, on a fake clock. After every step:

- every current the fake stimulator ever received is a finite int, even, in [0, cap];
- after a fault latched, no non-zero current is sent until an explicit rearm;
- nothing is sent outside RUNNING; the first current sent after every (re-)arm + start
  is 0 and later ones rise by at most the slew limit (ramp from zero).
"""

from __future__ import annotations

import math

import pytest
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from nmes.hardware.config import load_config
from nmes.hardware.interfaces import AngleSample, DeviceError, DeviceStatus
from nmes.hardware.supervisor import STEP_CHECK_MAX_DT_S, State, Supervisor, SupervisorError

CFG = load_config(None)
DEG = math.pi / 180


class FakeStimulator:
    n_channels = 1

    def __init__(self) -> None:
        self.sent: list[tuple[float, tuple]] = []  # (clock, currents)
        self.events: list[tuple[str, float]] = []
        self.error: DeviceError | None = None
        self.now = 0.0
        self.stop_ok = True

    def arm(self):
        self.events.append(("arm", self.now))

    def set_intensity(self, currents):
        self.sent.append((self.now, tuple(currents)))

    def keep_alive(self):
        pass

    def poll(self):
        if self.error is not None:
            e, self.error = self.error, None
            raise e
        return DeviceStatus(True, True)

    def stop(self):
        self.events.append(("stop", self.now))
        return self.stop_ok

    def close(self):
        self.events.append(("close", self.now))


commands = st.one_of(
    st.floats(-50, 200, allow_nan=False),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e9, -1e9, 0.0]),
)


class SupervisorMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.now = 0.0
        self.stim = FakeStimulator()
        self.sup = Supervisor(self.stim, CFG, clock=lambda: self.now, watchdog_thread=False)
        self.q = 10 * DEG
        self.fault_mark = None  # index into stim.sent when the current fault latched
        self.run_start = None  # index of the first command of the current run
        self.cap = CFG.current_limit_ma
        self.posture_ok = False
        self.n_faults = 0

    def _advance(self, dt):
        self.now += dt
        self.stim.now = self.now

    def _track_fault(self):
        if self.sup.state is State.FAULT and self.fault_mark is None:
            self.fault_mark = len(self.stim.sent)

    def _posture(self, kind):
        # R8 S1 before (re)arming: the known rest posture, read correctly or 0.8 times
        if kind == "none" or self.sup.state in (State.ARMED, State.RUNNING):
            return
        q = math.radians(CFG.calibration.rest_angle_deg) * (0.8 if kind == "scaled" else 1.0)
        rest = [AngleSample(self.now - 0.001 * (9 - i), q, 0.0) for i in range(10)]
        assert self.sup.check_posture(rest, self.now) is (kind == "good")
        self.posture_ok = kind == "good"
        self.n_faults = len(self.sup.faults)

    def _posture_valid(self) -> bool:
        # a pass counts until the next stop, fault or arming (R8 S1)
        return self.posture_ok and len(self.sup.faults) == self.n_faults

    @rule(posture=st.sampled_from(["good", "good", "good", "scaled", "none"]))
    def arm(self, posture):
        self._posture(posture)
        self._track_fault()
        valid = self._posture_valid()
        try:
            self.sup.arm(self.now)
            if self.sup.state is State.ARMED:
                assert valid  # never armed without a passing check since stop/fault
                self.posture_ok = False
        except SupervisorError:
            assert self.sup.state not in (State.IDLE, State.STOPPED)
        self._track_fault()

    @rule(posture=st.sampled_from(["good", "good", "scaled", "none"]))
    def rearm(self, posture):
        self._posture(posture)
        valid = self._posture_valid()
        try:
            self.sup.rearm(self.now)
            if self.sup.state is State.ARMED:
                assert valid
                self.posture_ok = False
                self.fault_mark = None
        except SupervisorError:
            assert self.sup.state is not State.FAULT
        self._track_fault()

    @rule()
    def start(self):
        try:
            self.sup.start(self.now)
            self.run_start = len(self.stim.sent) - 1
        except SupervisorError:
            assert self.sup.state is not State.ARMED
        self._track_fault()

    @rule()
    def stop(self):
        self.sup.stop(self.now)
        self.posture_ok = False
        self._track_fault()

    @rule(dt=st.floats(0.0005, 0.2))
    def heartbeat(self, dt):
        self._advance(dt)
        self.sup.heartbeat(self.now)
        self._track_fault()

    @rule(dt=st.floats(0.0, 0.2))
    def watchdog_check(self, dt):
        self._advance(dt)
        self.sup.check_heartbeat(self.now)
        self._track_fault()

    @rule(
        kind=st.sampled_from(["ok", "ok", "ok", "nan", "inf", "spike", "stale", "far"]),
        dq=st.floats(-3, 3),
    )
    def sample(self, kind, dq):
        self._advance(0.001)
        q = self.q + 0.001 * dq
        t = self.now
        if kind == "nan":
            q = math.nan
        elif kind == "inf":
            q = math.inf
        elif kind == "spike":
            q = self.q + 40 * DEG
        elif kind == "stale":
            t = self.now - 1.0
        elif kind == "far":
            q = 100 * DEG  # outside the angle limit, inside the sensor range
        # "ok" samples move at most 0.17 deg and report no velocity: consistent with it
        # whatever time passed (R8 compares the angle change with the reported velocity)
        s = self.sup.check_sample(AngleSample(t, q, 0.0 if kind == "ok" else dq), self.now)
        if s is not None and kind == "ok":
            self.q = q
        self._track_fault()

    @rule(volts=commands, err=st.floats(-60, 60))
    def command(self, volts, err):
        self._advance(CFG.interval_ms / 1000)
        self.sup.heartbeat(self.now)
        before = len(self.stim.sent)
        was_running = self.sup.state is State.RUNNING
        ma = self.sup.command(self.now, volts, self.q + err * DEG, self.q)
        assert isinstance(ma, int) and 0 <= ma <= self.cap
        if was_running and not math.isfinite(volts):
            assert ma == 0 and self.sup.state is State.FAULT  # R3: a fault, not a clamp
        if self.sup.state is not State.RUNNING:
            assert ma == 0
        assert len(self.stim.sent) - before <= 1
        self._track_fault()

    @rule(kind=st.sampled_from(["electrode", "emergency-switch", "no-ack", "busy"]))
    def device_error(self, kind):
        self.stim.error = DeviceError(kind, f"injected {kind}")
        self.sup.poll_device(self.now)
        self._track_fault()

    @precondition(lambda self: self.sup.state is State.RUNNING)
    @rule()
    def estop(self):
        self.sup.emergency_stop(self.now)
        assert self.sup.state is State.FAULT
        self._track_fault()

    @rule(ok=st.booleans())
    def stop_confirmation(self, ok):
        self.stim.stop_ok = ok

    # -- invariants checked after every step --

    @invariant()
    def currents_finite_in_range(self):
        for _, cur in self.stim.sent:
            for c in cur:
                assert isinstance(c, int) and not isinstance(c, bool)
                assert 0 <= c <= self.cap and c % 2 == 0

    @invariant()
    def nothing_nonzero_after_fault(self):
        if self.fault_mark is not None:
            assert self.sup.state is State.FAULT  # latched until an explicit rearm
            for _, cur in self.stim.sent[self.fault_mark :]:
                assert cur == (0,), "non-zero command after a fault"
            assert self.sup.last_ma == 0

    @invariant()
    def ramp_from_zero(self):
        if self.run_start is None or self.run_start < 0:
            return
        run = [c[0] for _, c in self.stim.sent[self.run_start :]]
        if run:
            assert run[0] == 0
            for a, b in zip(run, run[1:]):
                assert b - a <= CFG.limits.slew_ma_per_pulse

    @invariant()
    def unconfirmed_stop_silences_the_link(self):
        stops = [i for i, (e, _) in enumerate(self.stim.events) if e == "stop"]
        if stops and self.sup.stop_confirmed is False:
            assert ("close", self.stim.events[stops[-1]][1]) in self.stim.events


SupervisorMachine.TestCase.settings = settings(
    max_examples=200, stateful_step_count=60, deadline=None
)
TestSupervisor = SupervisorMachine.TestCase


# --- R8: the angle change must agree with the sensor's own velocity -----------------------


def _running_supervisor():
    now = [0.0]
    stim = FakeStimulator()
    sup = Supervisor(stim, CFG, clock=lambda: now[0], watchdog_thread=False)
    rest = math.radians(CFG.calibration.rest_angle_deg)
    assert sup.check_posture([AngleSample(0.0, rest, 0.0)], 0.0)
    sup.arm(0.0)
    sup.start(0.0)
    return sup, now


@pytest.mark.parametrize("spacing_s", [0.001, 0.005, 0.010, 0.030])
@pytest.mark.parametrize("fault", ["scale", "sign"])
def test_sign_or_scale_switch_rejected_whatever_the_sample_spacing(spacing_s, fault):
    # a leg moving at 60 deg/s around 16 deg: accepted at every spacing; then the
    # angle is halved (or negated) with its velocity: rejected at every spacing, and
    # max_rejects such samples latch a fault (safety.md: sensor sign or scale wrong)
    sup, now = _running_supervisor()
    v = 60 * DEG
    q = 16 * DEG
    for _ in range(5):
        now[0] += spacing_s
        q += v * spacing_s
        assert sup.check_sample(AngleSample(now[0], q, v), now[0]) is not None
    g = 0.5 if fault == "scale" else -1.0
    for _ in range(CFG.limits.max_rejects):
        now[0] += spacing_s
        q += v * spacing_s
        assert sup.check_sample(AngleSample(now[0], g * q, g * v), now[0]) is None
        if sup.state is State.FAULT:
            break
    assert sup.state is State.FAULT
    # max_rejects samples 5 ms or more apart take longer than stale_s (10 ms): then the
    # rejected samples latch sensor-stale first
    assert sup.fault.kind in ({"sensor-rejects"} if spacing_s < 0.002 else
                              {"sensor-rejects", "sensor-stale"})


def test_fast_consistent_motion_is_not_rejected():
    # q = 40 + 35 sin(w t) deg: up to 400 deg/s and 4600 deg/s^2, samples 1-20 ms apart
    sup, now = _running_supervisor()
    w = 400 / 35
    t = 0.0
    for k in range(300):
        t += 0.001 * (1 + k % 20)
        now[0] = t
        q = (40 + 35 * math.sin(w * t)) * DEG
        v = 35 * w * math.cos(w * t) * DEG
        assert sup.check_sample(AngleSample(t, q, v), t) is not None, k
        sup.heartbeat(t)
    assert sup.state is State.RUNNING


# --- R8 S2 bound, both ways, and S3 ---------------------------------------------------------


@pytest.mark.parametrize(
    "q_deg,k,rejected",
    [
        (4.0, 0.8, True),  # 0.8 deg step > 0.5 deg: caught at the change
        (4.0, 1.25, True),  # 1.0 deg
        (2.6, 0.8, True),  # 0.52 deg: just above the bound |k - 1| |q| > 0.50025 deg
        (2.4, 0.8, False),  # 0.48 deg: the stated blind spot (S1 covers the start)
        (0.5, -1.0, True),  # 1.0 deg
        (0.2, -1.0, False),  # 0.4 deg
    ],
)
def test_scale_change_is_caught_exactly_when_the_step_exceeds_the_tolerance(q_deg, k, rejected):
    # a still leg at q; the sensor's scale changes from 1 to k (angle and velocity)
    sup, now = _running_supervisor()
    q = math.radians(q_deg)
    for _ in range(3):
        now[0] += 0.001
        assert sup.check_sample(AngleSample(now[0], q, 0.0), now[0]) is not None
    now[0] += 0.001
    out = sup.check_sample(AngleSample(now[0], k * q, 0.0), now[0])
    assert (out is None) is rejected
    tol_deg = CFG.limits.max_step_mismatch_deg + CFG.limits.max_acceleration_deg_s2 * 1e-6 / 4
    assert (abs(k - 1) * q_deg > tol_deg) is rejected  # the stated bound, both ways


def test_valid_samples_too_far_apart_for_the_step_check_are_a_fault():
    # R8 S3: over more than STEP_CHECK_MAX_DT_S the step check cannot vouch for the
    # scale, so the gap itself stops the trial (reached only with relaxed timing limits)
    sup, now = _running_supervisor()
    q = math.radians(20.0)
    now[0] += 0.001
    assert sup.check_sample(AngleSample(now[0], q, 0.0), now[0]) is not None
    now[0] += STEP_CHECK_MAX_DT_S + 0.005
    sup.check_sample(AngleSample(now[0], q, 0.0), now[0])
    assert sup.state is State.FAULT and sup.fault.kind == "sensor-gap"


@pytest.mark.parametrize("k", [0.5, 0.8, 1.25, 2.0, -1.0])
def test_a_sample_read_twice_must_not_change_its_angle(k):
    # The sensor had not updated (same timestamp) and its scale changed between the two
    # reads: no time passed, so any change beyond the tolerance is rejected (R8 S2)
    sup, now = _running_supervisor()
    q, v = math.radians(16.0), math.radians(20.0)
    now[0] += 0.001
    s0 = AngleSample(now[0] - 0.007, q, v)  # the encoder's sample is 7 ms old
    assert sup.check_sample(s0, now[0]) is not None
    for _ in range(CFG.limits.max_rejects):
        now[0] += 0.001
        assert sup.check_sample(AngleSample(s0.t, k * q, k * v), now[0]) is None
    assert sup.state is State.FAULT and sup.fault.kind == "sensor-rejects"
