"""The real-time control loop: the same controller object as in simulation, on a clock.

Before arming, the sensor is read for ``limits.posture_window_s`` with no current
flowing, and the supervisor checks it against the known rest posture (R8 S1); a failed
check refuses to arm. Then each tick (1 kHz by default):

1. pace on the monotonic clock: sleep until ``spin_s`` before the deadline, then spin
   (sleep alone was measured up to 1.6 ms late, safety.md R7);
2. feed the supervisor's heartbeat (the only path to the device keep-alive, R5) and
   process device replies;
3. read the encoder and let the supervisor validate the sample (R8); a rejected sample
   is replaced by the last valid one;
4. ``controller.step`` with the *measured* interval since the previous tick (R7);
5. at the pulse rate only (decimated: one update per stimulation period, as the device
   applies at most one), hand the command to the supervisor, which sends the current;
6. log the sample and the command (R12); count deadline overruns and abort on the
   policy (R7): ``overrun_max_consecutive`` in a row, more than ``overrun_max_fraction``
   of the ticks of any one-second window, or one gap above ``overrun_max_gap_s``.

Stop is sent from a ``finally`` block whatever ends the loop (R11). The wall clock is
never read, so a wall-clock jump has no effect on timing.
"""

from __future__ import annotations

import collections
import gc
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nmes.controllers.base import Measurement

from .interfaces import AngleSample, AngleSensor
from .supervisor import State, Supervisor
from .triallog import TrialLog


@dataclass(slots=True)
class LoopResult:
    status: str  # "completed", "fault", "interrupted"
    t0: float  # monotonic time of tick 0
    t: np.ndarray  # s since t0, per tick
    q_des: np.ndarray  # rad
    q: np.ndarray  # rad (as validated/held)
    u: np.ndarray  # controller volts
    ma: np.ndarray  # mA last sent (held between updates)
    lateness_s: np.ndarray
    overruns: int
    max_gap_s: float
    updates: int
    interrupted_by: str = ""
    injected: dict[str, float] = field(default_factory=dict)

    def timing(self) -> dict[str, float]:
        lat = self.lateness_s
        return {
            "ticks": int(lat.size),
            "median_lateness_ms": float(np.median(lat) * 1e3) if lat.size else math.nan,
            "p99_lateness_ms": float(np.percentile(lat, 99) * 1e3) if lat.size else math.nan,
            "max_lateness_ms": float(lat.max() * 1e3) if lat.size else math.nan,
            "overruns": int(self.overruns),
            "max_gap_ms": float(self.max_gap_s * 1e3),
            "stimulation_updates": int(self.updates),
        }


class Interrupted(BaseException):
    """Raised by the signal handlers (SIGINT, SIGTERM) inside the loop."""

    def __init__(self, signame: str):
        self.signame = signame
        super().__init__(signame)


class OverrunPolicy:
    """R7: count deadline misses and decide when the trial must abort."""

    def __init__(self, rate_hz: float, max_consecutive: int, max_fraction: float, max_gap_s: float):
        self.max_consecutive = max_consecutive
        self.window = max(1, int(round(rate_hz)))  # ticks in one second
        self.max_in_window = max(1, int(math.floor(max_fraction * self.window)))
        self.max_gap_s = max_gap_s
        self._recent: collections.deque[int] = collections.deque()
        self.consecutive = 0
        self.total = 0

    def check(self, k: int, overrun: bool, gap_s: float) -> str:
        if gap_s > self.max_gap_s:
            return f"one control gap of {gap_s * 1e3:.1f} ms (limit {self.max_gap_s * 1e3:.0f} ms)"
        if not overrun:
            self.consecutive = 0
            return ""
        self.total += 1
        self.consecutive += 1
        self._recent.append(k)
        while self._recent and self._recent[0] <= k - self.window:
            self._recent.popleft()
        if self.consecutive >= self.max_consecutive:
            return f"{self.consecutive} deadline overruns in a row"
        if len(self._recent) > self.max_in_window:
            return f"{len(self._recent)} overruns within one second"
        return ""


class RealTimeLoop:
    """Run ``controller`` against a stimulator through ``supervisor`` for ``duration_s``.

    ``prepare(u_volts) -> volts`` (optional) applies the scenario's stimulation limits
    to finite commands (the supervisor still checks finiteness first-hand: a non-finite
    command is passed through unchanged). ``injectors`` are fault injectors from
    ``faults.py``; each gets ``start(t0, loop)`` and ``tick(now, loop)`` calls.
    """

    def __init__(
        self,
        *,
        controller: Any,
        supervisor: Supervisor,
        sensor: AngleSensor,
        reference: Any,
        duration_s: float,
        log: TrialLog | None = None,
        prepare: Callable[[float], float] | None = None,
        injectors: tuple = (),
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        cfg = supervisor.cfg
        self.controller = controller
        self.sup = supervisor
        self.sensor = sensor
        self.reference = reference
        self.duration_s = float(duration_s)
        self.log = log
        self.prepare = prepare
        self.injectors = tuple(injectors)
        self.clock = clock
        self.sleep = sleep
        self.period = 1.0 / cfg.loop.rate_hz
        self.spin_s = cfg.loop.spin_s
        self.update_period = 1.0 / cfg.pulse_rate_hz
        self.policy = OverrunPolicy(
            cfg.loop.rate_hz,
            cfg.loop.overrun_max_consecutive,
            cfg.loop.overrun_max_fraction,
            cfg.loop.overrun_max_gap_s,
        )
        self.t0 = math.nan
        self.realtime = False

    def _wait_until(self, deadline: float) -> float:
        rem = deadline - self.clock() - self.spin_s
        if rem > 0:
            self.sleep(rem)
        now = self.clock()
        while now < deadline:  # spin the last fraction of a millisecond
            now = self.clock()
        return now

    def run(self) -> LoopResult:
        sup, log = self.sup, self.log
        n_max = int(self.duration_s / self.period) + 16
        T = np.full(n_max, np.nan)
        QD, Q, U, MA, LAT = (np.full(n_max, np.nan) for _ in range(5))
        k = 0
        updates = 0
        max_gap = 0.0
        status = "fault"
        interrupted_by = ""
        ma = 0
        gc_was = gc.isenabled()
        try:
            # Everything slow comes before arming (and at normal priority): once ARMED,
            # the heartbeat watchdog runs (R5) and the device expects traffic; a link
            # quiet for 1200 ms before arming lets the device watchdog fire, after which
            # the driver re-handshakes in ``arm`` (rehastim2.py).
            self._warm_up()
            gc.collect()
            gc.disable()  # a cyclic-GC pass can take milliseconds: none inside the trial
            self.realtime = set_realtime_priority(sup.cfg.loop.realtime_priority)
            if log is not None:
                log.event("meta", self.clock(), realtime_priority=self.realtime)
            t0 = self.clock()
            self.t0 = t0
            for inj in self.injectors:
                inj.start(t0, self)
            # R8 S1: the sensor must read the known rest posture before anything is armed
            # (a scale or sign error present from the first sample is refused here).
            if sup.check_posture(self._read_rest(), self.clock()):
                sup.arm(self.clock())
            if sup.state is not State.ARMED:
                return self._result("fault", T, QD, Q, U, MA, LAT, 0, 0, 0.0, "")
            v0 = None
            fresh = False
            # Bounded wait (R8) for a first fresh valid sample. The deadline is checked
            # after a read, so a stall of this process cannot end the wait unread.
            t_give_up = self.clock() + 0.1
            while True:
                s0 = self.sensor.read()
                if _plausible_first(s0, self.clock(), sup.cfg.limits.stale_s):
                    fresh = True
                    v0 = sup.check_sample(s0, self.clock())
                sup.heartbeat(self.clock())
                if v0 is not None or sup.state is State.FAULT or self.clock() > t_give_up:
                    break
                self.sleep(0.001)
            if v0 is None or sup.state is State.FAULT:
                if fresh:
                    sup.fail("sensor-rejects", "no valid first sample within 100 ms", self.clock())
                else:
                    sup.fail("sensor-stale", "no fresh first sample within 100 ms", self.clock())
                return self._result("fault", T, QD, Q, U, MA, LAT, 0, 0, 0.0, "")
            last = v0
            ref = self.reference.sample(0.0)
            y = _measurement(last)
            state = self.controller.init(1, 0.0, y, ref)
            t0 = self.clock()  # time zero of the trial: after arming
            self.t0 = t0
            for inj in self.injectors:
                inj.start(t0, self)
            sup.start(t0)
            deadline = t0
            t_prev = t0
            # The device pulses on its own grid, which starts when it receives the first
            # update (sent by start() at t0) and has exactly the configured interval. An
            # update arriving just after a pulse would wait a whole period, so updates
            # are sent ``lead`` before each pulse: the latest command computed before a
            # pulse is the one the pulse carries, as in simulation.
            lead = min(0.005, self.update_period / 4)
            next_update = t0 + self.update_period - lead
            while True:
                deadline += self.period
                now = self._wait_until(deadline)
                for inj in self.injectors:
                    inj.tick(now, self)
                now = self.clock() if self.injectors else now
                late = now - deadline
                gap = now - t_prev
                dt = gap
                t_prev = now
                overrun = late > self.period
                if overrun:
                    deadline = now  # do not try to catch up missed ticks: re-anchor
                max_gap = max(max_gap, gap)
                reason = self.policy.check(k, overrun, gap)
                if reason:
                    sup.fail("loop-overrun", reason, now)
                sup.heartbeat(now)
                sup.poll_device(now)
                s = self.sensor.read()
                v = sup.check_sample(s, now)
                if log is not None:
                    log.sample(now, s.t, s.q, s.dq, v is not None)
                if v is not None:
                    last = v
                if sup.state is not State.RUNNING:
                    break
                t_rel = now - t0
                ref = self.reference.sample(t_rel)
                y = _measurement(last)
                try:
                    u, state = self.controller.step(state, t_rel, dt, y, ref)
                    volts = float(np.asarray(u, dtype=float).reshape(-1)[0])
                except Exception as e:  # noqa: BLE001 - any controller failure is a fault
                    sup.fail("controller-raise", f"controller raised {type(e).__name__}: {e}", now)
                    break
                if now >= next_update:
                    ma = sup.command(now, volts, float(ref[0, 0]), last.q, self.prepare)
                    updates += 1
                    if log is not None:
                        log.command(now, volts, ma, float(ref[0, 0]))
                    next_update += self.update_period
                    while next_update <= now:  # stay on the device's grid if late
                        next_update += self.update_period
                if k < n_max:
                    T[k], QD[k], Q[k], U[k], MA[k], LAT[k] = (
                        t_rel, ref[0, 0], last.q, volts, ma, late
                    )
                k += 1
                if sup.state is not State.RUNNING:
                    break
                if t_rel >= self.duration_s:
                    status = "completed"
                    break
        except Interrupted as e:
            status, interrupted_by = "interrupted", e.signame
            if log is not None:
                log.event("interrupt", self.clock(), signal=e.signame)
        finally:
            # R11: Stop on every exit path (normal end, fault, exception, signal).
            sup.stop(self.clock(), why=status if status != "fault" else "after fault")
            if log is not None:
                log.flush()
            if gc_was:
                gc.enable()
            if self.realtime:
                _normal_priority()
        if sup.state is State.FAULT and status == "completed":
            status = "fault"
        return self._result(
            status, T, QD, Q, U, MA, LAT, k, updates, max_gap, interrupted_by
        )

    def _read_rest(self) -> list[AngleSample]:
        """The sensor over ``limits.posture_window_s``, one read per period, no current
        flowing (nothing is armed yet): the samples of the known-posture check (S1)."""
        n = max(1, int(round(self.sup.cfg.limits.posture_window_s / self.period)))
        out = []
        for k in range(n):
            if k:
                self.sleep(self.period)
            out.append(self.sensor.read())
        return out

    def _warm_up(self) -> None:
        """First calls of the controller and the reference, before arming and outside
        the timed loop (they may compile or allocate); results are discarded, the
        controller being pure. Injectors have not started: nothing is faulted here.
        Done before arming so that the ARMED phase is short: the heartbeat watchdog (R5)
        runs from arming on, and no slow first call delays the first tick (R7)."""
        s = self.sensor.read()
        q = s.q if math.isfinite(s.q) else 0.0
        dq = s.dq if math.isfinite(s.dq) else 0.0
        y = _measurement(AngleSample(s.t, q, dq))
        ref = self.reference.sample(0.0)
        state = self.controller.init(1, 0.0, y, ref)
        self.controller.step(state, 0.0, self.period, y, ref)
        self.reference.sample(self.period)

    def _result(self, status, T, QD, Q, U, MA, LAT, k, updates, max_gap, by) -> LoopResult:
        n = min(k, T.size)
        return LoopResult(
            status=status,
            t0=self.t0,
            t=T[:n],
            q_des=QD[:n],
            q=Q[:n],
            u=U[:n],
            ma=MA[:n],
            lateness_s=LAT[:n],
            overruns=self.policy.total,
            max_gap_s=max_gap,
            updates=updates,
            interrupted_by=by,
            injected={i.name: i.fired_at for i in self.injectors if i.fired_at is not None},
        )


def _plausible_first(s: AngleSample, now: float, stale_s: float) -> bool:
    return math.isfinite(s.q) and math.isfinite(s.dq) and 0.0 <= now - s.t <= stale_s


def set_realtime_priority(priority: int) -> bool:
    """Ask for SCHED_FIFO (Linux). Returns False where not permitted or not available."""
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except (OSError, PermissionError):
        return False


def _normal_priority() -> None:
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


def _measurement(s: AngleSample) -> Measurement:
    return Measurement(np.array([[s.q]]), np.array([[s.dq]]), np.array([[np.nan]]))
