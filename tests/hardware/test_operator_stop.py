"""Operator stop through the supervisor (issue 16: the live view's Stop button).

Fault-injection style: the request comes from another thread at the worst moments (the
loop ticking, the loop stalled, before arming, twice), on a fake stimulator that records
when Stop reached it. Whatever the moment, the request ends as the latched fault
``operator``: Stop is sent, nothing non-zero is sent after it, and only ``rearm`` leaves
the fault.
"""

from __future__ import annotations

import math
import threading
import time

from nmes.hardware.config import load_config
from nmes.hardware.interfaces import AngleSample, DeviceStatus
from nmes.hardware.supervisor import State, Supervisor

CFG = load_config(None)
REST = math.radians(CFG.calibration.rest_angle_deg)
STOP_BOUND_S = 0.150  # safety.md: stimulation off within 150 ms of a detected fault


class RecordingStimulator:
    n_channels = 1

    def __init__(self, clock) -> None:
        self.clock = clock
        self.sent: list[tuple[float, tuple]] = []
        self.stops: list[float] = []
        self.arms = 0

    def arm(self):
        self.arms += 1

    def set_intensity(self, currents):
        self.sent.append((self.clock(), tuple(currents)))

    def keep_alive(self):
        pass

    def poll(self):
        return DeviceStatus(True, True)

    def stop(self):
        self.stops.append(self.clock())
        return True

    def close(self):
        pass


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _posture(sup: Supervisor, t: float) -> None:
    n = 5
    samples = [AngleSample(t - (n - 1 - i) * 0.001, REST, 0.0) for i in range(n)]
    assert sup.check_posture(samples, t)


def _running(clock, *, watchdog: bool = False):
    log: list[tuple] = []
    stim = RecordingStimulator(clock)
    sup = Supervisor(stim, CFG, clock=clock, watchdog_thread=watchdog,
                     log=lambda k, t, **f: log.append((k, t, f)))
    _posture(sup, clock())
    sup.arm(clock())
    sup.start(clock())
    assert sup.state is State.RUNNING
    return sup, stim, log


def test_request_is_turned_into_the_operator_fault_at_the_next_tick():
    clock = FakeClock()
    sup, stim, log = _running(clock)
    for _ in range(50):  # stimulate for a while (the slew ramps the current up)
        clock.now += 0.001
        sup.heartbeat(clock.now)
        sup.command(clock.now, 40.0, REST, REST)
    assert max(c[0] for _, c in stim.sent) > 0
    stim.stops.clear()
    # the request alone changes nothing on the caller's thread: no device call there
    sup.request_operator_stop(t=clock.now)
    assert sup.state is State.RUNNING and stim.stops == []
    clock.now += 0.001
    sup.heartbeat(clock.now)
    assert sup.state is State.FAULT
    assert sup.fault.kind == "operator" and sup.fault.t == clock.now
    assert stim.stops == [clock.now]  # Stop sent at the tick that saw the request
    t_fault = clock.now
    n = len(stim.sent)
    for _ in range(10):
        clock.now += 0.001
        sup.heartbeat(clock.now)
        assert sup.command(clock.now, 40.0, REST, REST) == 0
    assert len(stim.sent) == n  # nothing sent after the stop
    kinds = [k for k, _, _ in log]
    assert kinds.index("operator-stop") < kinds.index("fault")
    assert ("fault", t_fault, {"fault": "operator",
                               "message": "stop requested by the operator"}) in log


def test_request_while_the_loop_is_stalled_is_acted_on_by_the_watchdog_thread():
    # The loop stops ticking (no heartbeat) right before the request: the watchdog
    # thread, which checks every 5 ms, must send Stop well within the 150 ms bound and
    # before the heartbeat timeout would have.
    sup, stim, _ = _running(time.monotonic, watchdog=True)
    try:
        time.sleep(0.005)
        sup.heartbeat()
        t_req = time.monotonic()
        threading.Thread(target=sup.request_operator_stop).start()
        t_give_up = t_req + 2.0
        while sup.state is State.RUNNING and time.monotonic() < t_give_up:
            time.sleep(0.001)
        assert sup.state is State.FAULT
        assert sup.fault.kind == "operator"  # not "heartbeat": it came first
        assert stim.stops and stim.stops[0] - t_req <= STOP_BOUND_S
    finally:
        sup.stop()


def test_request_before_arming_refuses_the_arm():
    clock = FakeClock()
    stim = RecordingStimulator(clock)
    sup = Supervisor(stim, CFG, clock=clock, watchdog_thread=False)
    _posture(sup, 0.0)
    sup.request_operator_stop(t=0.0)
    sup.arm(0.001)
    assert sup.state is State.FAULT and sup.fault.kind == "operator"
    assert stim.arms == 0 and stim.sent == []


def test_rearm_after_an_operator_stop_runs_again_and_a_second_request_stops_again():
    clock = FakeClock()
    sup, stim, _ = _running(clock)
    sup.request_operator_stop(t=0.0)
    sup.request_operator_stop(t=0.0)  # a double click is one request
    clock.now = 0.001
    sup.heartbeat(clock.now)
    assert sup.fault.kind == "operator"
    _posture(sup, clock.now)
    sup.rearm(clock.now)
    sup.start(clock.now)
    assert sup.state is State.RUNNING  # the request was consumed by the first stop
    clock.now = 0.002
    sup.heartbeat(clock.now)
    assert sup.state is State.RUNNING
    sup.request_operator_stop(t=clock.now)
    clock.now = 0.003
    sup.heartbeat(clock.now)
    assert sup.state is State.FAULT and sup.fault.kind == "operator"
    assert [f.kind for f in sup.faults] == ["operator", "operator"]


def test_request_racing_a_fault_keeps_the_first_fault():
    clock = FakeClock()
    sup, _, _ = _running(clock)
    clock.now = 0.001
    sup.command(clock.now, math.nan, REST, REST)  # a real fault first
    sup.request_operator_stop(t=clock.now)
    sup.heartbeat(clock.now)
    assert sup.fault.kind == "controller-nonfinite"  # the first fault stays the reported one
