"""The safety supervisor: the only path from a controller's command to a stimulator.

A small state machine (safety.md, "Requirements" R1-R12)::

    IDLE --arm--> ARMED --start--> RUNNING --stop--> STOPPED --arm--> ARMED
      any of ARMED / RUNNING --fault--> FAULT (latched) --rearm--> ARMED
      any state --stop--> STOPPED (FAULT stays FAULT: a fault is never cleared by stop)

What it enforces:

- R1 every current sent is finite, an int on the 2 mA grid, in [0, min(130 mA, subject
  maximum, configured cap)]; pulse width and rate were checked at load (config.py).
- R3 a non-finite controller output or sensor sample is a fault / a reject; nothing
  non-finite reaches ``Stimulator.set_intensity``.
- R4 slew limit per stimulation update and a ramp from 0 after every (re-)arm.
- R5 heartbeat watchdog: ``heartbeat`` must be called by the control loop; a daemon
  thread latches a fault after ``heartbeat_timeout_s`` without one and sends Stop. If
  the device does not confirm Stop within the driver's bounded wait, the link is closed
  so that no traffic feeds the device watchdog (which then ends stimulation).
- R8 sensor validation (finite, range of motion, jumps, velocity, angle change against
  the sensor's own velocity, stale, stuck), and the sensor scale and sign checks S1-S3
  below.
- R9 aborts: angle limits, tracking error too large for too long, output saturated for
  too long (fatigue/overstimulation), session length, cumulative charge. There is no
  torque sensor on the encoder-only leg-extension set-up of the dissertation (ch. 3.3.2.1);
  a torque limit needs one and is not implemented here.
- R10 faults latch; only an explicit ``rearm`` leaves FAULT, and it starts from 0 mA.
- R11 ``stop`` on every exit path is the caller's ``finally``; in IDLE/ARMED/STOPPED/
  FAULT no command is ever sent; ``emergency_stop`` sends Stop at once (zero current
  from the next period on). ``request_operator_stop`` (the live view's Stop button,
  from another thread) sets a flag that the next heartbeat, the loop's tick or the
  watchdog thread's check, turns into the latched fault ``operator``.
- R12 every state change and fault goes to the trial log (if one is given).

Sensor scale and sign (R8 S1-S3; docs/safety.md, "Sensor scale and sign checks"). A
sensor that reads k times the angle (k = -1: a sign error) misleads the controller
without looking wrong: its samples are finite, smooth and self-consistent, so the rules
below compare them with what does not pass through the sensor's scale: a posture known
independently, and the angle the sensor itself reported a moment before.

- S1 known posture at arming: ``arm`` and ``rearm`` are refused (latched
  ``sensor-posture`` fault, no current ever sent) unless ``check_posture`` passed since
  the last stop or fault: the leg still and the sensor reading
  ``calibration.rest_angle_deg`` within ``limits.posture_tolerance_deg``. Catches a
  scale k present from the first sample when |k - 1| |rest angle| > tolerance (with the
  defaults |k - 1| > 0.126, so every k of the matrix), and offsets above the tolerance.
  It cannot catch a scale error whose effect at the rest angle is within the tolerance,
  nor one that appears after arming (S2 does).
- S2 step agreement: a valid sample's angle change must match the change the sensor's
  own velocity implies (trapezoid) within ``step_tolerance``: ``max_step_mismatch_deg``
  plus ``max_acceleration_deg_s2`` dt^2 / 4 over a spacing dt (0.50 deg at the loop's
  1 ms, 0.60 deg at 20 ms). A change of scale from k1 to k2 at angle q moves the angle
  by (k2 - k1) q with no matching velocity: rejected at the change when |k2 - k1| |q|
  exceeds the tolerance (a 20 % change from 2.5 deg on, 1 ms apart), and
  ``max_rejects`` such samples (5 ms at 1 kHz) latch ``sensor-rejects``. It cannot
  catch a scale that is the same in angle and velocity from the first sample (S1
  does), a change at |q| below tolerance / |k2 - k1|, nor a scale that drifts slowly
  enough to stay within the tolerance from sample to sample.
- S3 spacing: while running, two valid samples more than ``STEP_CHECK_MAX_DT_S``
  (100 ms) apart are a fault (``sensor-gap``): S2 must never lapse. With the default
  timing limits (stale 10 ms, control gap 20 ms) this cannot happen without one of
  those faults first.

This module imports nothing from nmes.experiments, nmes.sim or nmes.report: it must be
reviewable on its own.
"""

from __future__ import annotations

import enum
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from nmes.units import RAD_PER_DEG

from .config import HardwareConfig
from .interfaces import AngleSample, DeviceError, Stimulator

# The angle change is checked against the sensor's velocity (R8 S2) over at most this
# spacing of two valid samples; the tolerance grows as dt^2 (limits.
# max_acceleration_deg_s2), to 3 deg at 100 ms, beyond which the check could no longer
# tell a 20 % scale change at mid-range. A longer spacing while running is a fault (S3),
# so the check never lapses. It is not reached without a timing fault first, with the
# default limits (stale 10 ms, control gap 20 ms) nor with the tests' relaxed ones
# (gap 80 ms).
STEP_CHECK_MAX_DT_S = 0.1


class State(enum.Enum):
    IDLE = "idle"
    ARMED = "armed"
    RUNNING = "running"
    FAULT = "fault"
    STOPPED = "stopped"


@dataclass(frozen=True, slots=True)
class Fault:
    kind: str  # e.g. "heartbeat", "sensor-stale", "controller-nonfinite", "device-electrode"
    t: float  # monotonic time it was detected
    message: str


class SupervisorError(RuntimeError):
    """An operation not allowed in the current state (e.g. arm while in FAULT)."""


class Supervisor:
    """Safety supervisor between one controller and one stimulator (R1-R12).

    Args:
        stimulator: the device (driver or test double).
        cfg: validated configuration (limits, calibration, stimulation settings).
        clock: monotonic clock (seconds); injectable for tests.
        log: optional callable ``log(kind, t, **fields)`` for state changes and faults.
        watchdog_thread: run the heartbeat watchdog in a daemon thread (R5). Tests of the
            state machine pass False and call ``check_heartbeat`` themselves.
    """

    def __init__(
        self,
        stimulator: Stimulator,
        cfg: HardwareConfig,
        *,
        clock: Callable[[], float] = time.monotonic,
        log: Callable[..., None] | None = None,
        watchdog_thread: bool = True,
    ) -> None:
        self._stim = stimulator
        self.cfg = cfg
        self._cal = cfg.calibration_map()
        self._clock = clock
        self._log = log
        self._lock = threading.RLock()
        self.state = State.IDLE
        self.fault: Fault | None = None
        self.faults: list[Fault] = []
        self.limit_ma = cfg.current_limit_ma
        self._slew = float(cfg.limits.slew_ma_per_pulse)
        self._n = len(cfg.stimulation.channels)
        self._pw_s = cfg.stimulation.pulse_width_us * 1e-6
        self._rate = cfg.pulse_rate_hz
        self._reset_run_state()
        self._wd_stop = threading.Event()
        self._wd: threading.Thread | None = None
        self._use_wd = watchdog_thread
        self.stop_confirmed: bool | None = None  # result of the last Stop
        self._posture_ok = False  # S1 passed since the last arm/stop/fault
        self.fault_stop_confirmed: bool | None = None  # result of the Stop sent at the fault
        # Set from any thread by request_operator_stop; read (no lock) at every heartbeat.
        self._operator_stop = threading.Event()
        self.operator_stop_t: float | None = None  # when the last request arrived

    # -- state bookkeeping ---------------------------------------------------------

    def _reset_run_state(self) -> None:
        self.last_ma = 0  # what was last sent (R4: ramp from here)
        self._t_last_hb: float | None = None
        self._t_start: float | None = None
        self._t_last_cmd: float | None = None
        self.charge_mc = 0.0
        self._rejects = 0
        self._last_valid: AngleSample | None = None
        self._t_last_fresh: float | None = None
        self._stuck_since: float | None = None
        self._err_since: float | None = None
        self._sat_since: float | None = None

    def _set_state(self, new: State, t: float, why: str = "") -> None:
        old = self.state
        self.state = new
        if self._log is not None and old is not new:
            self._log("state", t, old=old.value, new=new.value, why=why)

    # -- transitions ---------------------------------------------------------------

    def _transition_time(self, t: float | None, allowed: tuple[State, ...],
                         refusal: str) -> float:
        """The time of a requested transition (``t``, or the clock now), refused with
        ``refusal`` (``{state}``: the current state) unless the state is in ``allowed``.
        Called with the lock held."""
        if self.state not in allowed:
            raise SupervisorError(refusal.format(state=self.state.value))
        return self._clock() if t is None else t

    def arm(self, t: float | None = None) -> None:
        """IDLE/STOPPED -> ARMED: configure the device; current stays 0 (R11)."""
        with self._lock:
            if self.state is State.FAULT:
                raise SupervisorError("a latched fault needs an explicit rearm() (R10)")
            t = self._transition_time(t, (State.IDLE, State.STOPPED), "cannot arm from {state}")
            self._arm(t, "arm")

    def rearm(self, t: float | None = None) -> None:
        """FAULT -> ARMED, explicitly; clears the latch, ramps again from 0 (R10)."""
        with self._lock:
            t = self._transition_time(t, (State.FAULT,),
                                      "rearm only leaves FAULT (state is {state})")
            self.fault = None
            self._arm(t, "rearm")

    def _arm(self, t: float, why: str) -> None:
        if self._take_operator_stop(t):
            return
        if not self._posture_ok:
            self._latch(
                t,
                "sensor-posture",
                f"{why} refused: no passing known-posture check since the last stop or "
                "fault (R8 S1)",
            )
            return
        self._posture_ok = False  # one check per arming
        self._reset_run_state()
        try:
            self._stim.arm()
        except (DeviceError, OSError, ValueError) as e:
            self._latch(t, "device-arm", f"arming failed: {e}")
            return
        self._t_last_hb = t
        self._set_state(State.ARMED, t, why)
        self._start_watchdog()

    def start(self, t: float | None = None) -> None:
        """ARMED -> RUNNING. The first update sends 0 mA; the slew limit ramps up (R4)."""
        with self._lock:
            t = self._transition_time(t, (State.ARMED,), "cannot start from {state}")
            self._t_start = t
            self._t_last_cmd = t
            self._t_last_hb = t
            self._set_state(State.RUNNING, t, "start")
            self._send(t, 0)

    def stop(self, t: float | None = None, why: str = "stop") -> bool:
        """Stop stimulation on any exit path (R11). Returns True if the device confirmed.

        Safe to call in every state and more than once. A latched fault stays latched.
        """
        with self._lock:
            t = self._clock() if t is None else t
            self._stop_watchdog()
            confirmed = self._stop_device()
            self._posture_ok = False
            if self.state is not State.FAULT:
                self._set_state(State.STOPPED, t, why)
            return confirmed

    def emergency_stop(self, t: float | None = None) -> None:
        """Software emergency stop: fault and Stop now; zero from the next period (R11).

        This does not replace the device's hardware emergency switch.
        """
        self.fail("estop", "software emergency stop", t)

    def request_operator_stop(self, source: str = "operator", t: float | None = None) -> None:
        """Ask for a stop from another thread (R11); never blocks on the loop.

        The flag is acted upon at the next ``check_heartbeat``: every control tick, and
        every 5 ms from the watchdog thread while ARMED or RUNNING, so a stalled loop
        does not delay it. It becomes the latched fault ``operator`` (Stop sent, as for
        any fault); before arming it makes ``arm`` latch that fault instead.
        """
        t = self._clock() if t is None else t
        self.operator_stop_t = t
        self._operator_stop.set()
        if self._log is not None:
            self._log("operator-stop", t, source=source)

    def _take_operator_stop(self, t: float) -> bool:
        if not self._operator_stop.is_set():
            return False
        self._operator_stop.clear()
        self._latch(t, "operator", "stop requested by the operator")
        return True

    def fail(self, kind: str, message: str, t: float | None = None) -> None:
        """Latch a fault and stop stimulating (R5, R10). Idempotent."""
        with self._lock:
            t = self._clock() if t is None else t
            self._latch(t, kind, message)

    def _latch(self, t: float, kind: str, message: str) -> None:
        f = Fault(kind, t, message)
        self.faults.append(f)
        self._posture_ok = False
        if self.state is State.FAULT:
            return  # first fault wins; later ones are recorded only
        self.fault = f
        self._set_state(State.FAULT, t, kind)
        if self._log is not None:
            self._log("fault", t, fault=kind, message=message)
        self.fault_stop_confirmed = self._stop_device()

    def _stop_device(self) -> bool:
        self.last_ma = 0
        try:
            confirmed = bool(self._stim.stop())
        except Exception:  # noqa: BLE001 - any failure to stop means: go silent
            confirmed = False
        if not confirmed:
            # R5: if Stop cannot be confirmed, stop all traffic so the device watchdog
            # (1200 ms) ends stimulation.
            try:
                self._stim.close()
            except Exception:  # noqa: BLE001
                pass
        self.stop_confirmed = confirmed
        return confirmed

    # -- heartbeat (R5) ------------------------------------------------------------

    def heartbeat(self, t: float | None = None) -> None:
        """Called once per control tick by the loop; the only feeder of keep-alive."""
        with self._lock:
            t = self._clock() if t is None else t
            if self.state in (State.ARMED, State.RUNNING):
                self.check_heartbeat(t)
                if self.state is State.FAULT:
                    return
                self._t_last_hb = t
                try:
                    self._stim.keep_alive()
                except (DeviceError, OSError) as e:
                    self._latch(t, "device-link", f"keep-alive failed: {e}")

    def check_heartbeat(self, t: float | None = None) -> None:
        with self._lock:
            t = self._clock() if t is None else t
            if self.state not in (State.ARMED, State.RUNNING) or self._t_last_hb is None:
                return
            if self._take_operator_stop(t):
                return
            gap = t - self._t_last_hb
            if gap > self.cfg.limits.heartbeat_timeout_s:
                self._latch(t, "heartbeat", f"control loop silent for {gap * 1e3:.0f} ms")

    def _start_watchdog(self) -> None:
        if not self._use_wd or (self._wd is not None and self._wd.is_alive()):
            return
        self._wd_stop.clear()
        # Daemon thread: it never keeps the process alive (pysciencemode hazard 2), and it
        # never feeds the device's keep-alive (hazard 1); it can only stop.
        self._wd = threading.Thread(target=self._watchdog_loop, name="nmes-heartbeat", daemon=True)
        self._wd.start()

    def _stop_watchdog(self) -> None:
        self._wd_stop.set()
        if self._wd is not None and self._wd is not threading.current_thread():
            self._wd.join(timeout=0.1)
        self._wd = None

    def _watchdog_loop(self) -> None:
        period = min(0.005, self.cfg.limits.heartbeat_timeout_s / 5.0)
        while not self._wd_stop.wait(period):
            self.check_heartbeat()
            if self.state not in (State.ARMED, State.RUNNING):
                return

    # -- device status -------------------------------------------------------------

    def poll_device(self, t: float | None = None) -> None:
        """Read device replies; any device or link error latches a fault (R10)."""
        with self._lock:
            t = self._clock() if t is None else t
            if self.state in (State.IDLE, State.FAULT):
                return
            try:
                self._stim.poll()
            except DeviceError as e:
                self._latch(t, f"device-{e.kind}", str(e))
            except OSError as e:
                self._latch(t, "device-link", f"serial link lost: {e}")

    # -- known posture at arming (R8 S1) --------------------------------------------------

    def check_posture(self, samples: Sequence[AngleSample], t: float | None = None) -> bool:
        """R8 S1: check the sensor against the known rest posture; arming needs a pass.

        ``samples`` are the sensor's readings over ``limits.posture_window_s`` before
        arming, with no current flowing. They pass when all are finite, the last is
        fresh (``stale_s``), their angles span at most ``posture_still_deg`` (the leg is
        still) and their mean is within ``posture_tolerance_deg`` of
        ``calibration.rest_angle_deg``. Otherwise a fault latches: ``sensor-stale`` for
        samples that are not fresh, ``sensor-posture`` for the rest, and nothing can be
        armed. Allowed in IDLE, STOPPED and FAULT (before ``rearm``); a failure in FAULT
        is recorded and the first fault stays the one reported.
        """
        with self._lock:
            t = self._clock() if t is None else t
            if self.state in (State.ARMED, State.RUNNING):
                raise SupervisorError("the known posture is checked before arming (R8 S1)")
            self._posture_ok = False
            kind, why, q_mean = _posture_problem(samples, t, self.cfg)
            if self._log is not None:
                self._log(
                    "posture", t, ok=not why, n=len(samples),
                    q_deg=math.degrees(q_mean) if math.isfinite(q_mean) else None,
                    rest_deg=self.cfg.calibration.rest_angle_deg,
                )
            if why:
                self._latch(t, kind, why)
                return False
            self._posture_ok = True
            return True

    # -- sensor validation (R8, R9 angle limit) -----------------------------------------

    def check_sample(self, s: AngleSample, t: float | None = None) -> AngleSample | None:
        """Return the sample if valid, else None (the loop then holds the last valid one).

        Rejects (R8): non-finite, outside the sensor's range of motion, a jump larger than
        ``max_jump_deg`` from the last valid sample, velocity above the plausible maximum,
        an angle change that disagrees with the sensor's own velocity by more than
        ``step_tolerance`` (S2).
        Faults: ``max_rejects`` consecutive rejects, no fresh sample for ``stale_s``,
        an unchanged angle for ``stuck_s`` while stimulating above threshold, two valid
        samples more than ``STEP_CHECK_MAX_DT_S`` apart while running (S3), and a valid
        angle outside the trial's angle limits (R9, within the same tick).
        """
        with self._lock:
            t = self._clock() if t is None else t
            lim = self.cfg.limits
            active = self.state in (State.ARMED, State.RUNNING)
            why = _reject_reason(s, self._last_valid, lim)
            fresh = why == "" and (t - s.t) <= lim.stale_s
            if fresh:
                self._t_last_fresh = t
            elif why == "" and (t - s.t) > lim.stale_s:
                why = "stale"
            if why:
                self._rejects += 1
                if self._log is not None:
                    self._log("reject", t, why=why)
                if active and self._rejects >= lim.max_rejects and why != "stale":
                    self._latch(t, "sensor-rejects", f"{self._rejects} samples rejected ({why})")
                if active and self._t_last_fresh is not None:
                    if t - self._t_last_fresh > lim.stale_s:
                        age = (t - self._t_last_fresh) * 1e3
                        self._latch(t, "sensor-stale", f"no fresh valid sample for {age:.0f} ms")
                elif active:
                    self._t_last_fresh = t  # first tick: start the stale clock now
                return None
            self._rejects = 0
            prev = self._last_valid
            if (
                prev is not None
                and self.state is State.RUNNING
                and s.t - prev.t > STEP_CHECK_MAX_DT_S
            ):
                # S3: S2 cannot vouch for the scale across a longer spacing
                self._latch(
                    t,
                    "sensor-gap",
                    f"valid samples {(s.t - prev.t) * 1e3:.0f} ms apart (at most "
                    f"{STEP_CHECK_MAX_DT_S * 1e3:.0f} ms for the step check, R8 S3)",
                )
            # stuck: exactly the same reading while current above threshold flows
            if (
                prev is not None
                and s.q == prev.q
                and self.state is State.RUNNING
                and self.last_ma >= self._cal.threshold_ma
            ):
                if self._stuck_since is None:
                    self._stuck_since = t
                elif t - self._stuck_since > lim.stuck_s:
                    self._latch(t, "sensor-stuck", f"angle unchanged for {lim.stuck_s} s")
            elif prev is None or s.q != prev.q:
                self._stuck_since = None
            self._last_valid = s
            lo, hi = lim.angle_min_deg * RAD_PER_DEG, lim.angle_max_deg * RAD_PER_DEG
            if active and not (lo <= s.q <= hi):
                self._latch(
                    t,
                    "angle-limit",
                    f"knee angle {s.q / RAD_PER_DEG:.1f} deg outside "
                    f"[{lim.angle_min_deg}, {lim.angle_max_deg}] deg",
                )
            return s

    # -- commands (R1, R3, R4, R9) --------------------------------------------------------

    def command(
        self,
        t: float,
        volts: float,
        q_des: float = 0.0,
        q: float = 0.0,
        prepare: Callable[[float], float] | None = None,
    ) -> int:
        """Map the controller's volts to the current actually sent (mA); 0 unless RUNNING.

        Called once per stimulation period (the loop decimates to the pulse rate).
        ``prepare`` (e.g. the scenario's stimulation limits) is applied only after the raw
        command passed the finiteness and plausibility checks (R3), so it can never hide a
        NaN or an absurd value.
        """
        with self._lock:
            if self.state is not State.RUNNING:
                return 0
            lim = self.cfg.limits
            try:
                v = float(volts)
            except (TypeError, ValueError):
                v = math.nan
            if not math.isfinite(v):
                self._latch(t, "controller-nonfinite", f"controller returned {volts!r}")
                return 0
            if abs(v) > lim.max_command_v:
                self._latch(
                    t, "controller-implausible", f"controller returned {v:.3g} V "
                    f"(beyond +-{lim.max_command_v} V)"
                )
                return 0
            if prepare is not None:
                v = float(prepare(v))
                if not math.isfinite(v):
                    self._latch(t, "controller-nonfinite", "limits produced a non-finite value")
                    return 0
            # R9: session length and cumulative charge (from what was actually sent)
            dt = max(0.0, t - (self._t_last_cmd if self._t_last_cmd is not None else t))
            self.charge_mc += self.last_ma * self._pw_s * self._rate * dt * self._n
            self._t_last_cmd = t
            if self._t_start is not None and t - self._t_start > lim.session_max_s:
                self._latch(t, "session-length", f"session longer than {lim.session_max_s} s")
                return 0
            if self.charge_mc > lim.charge_max_mc:
                self._latch(
                    t, "charge-limit", f"cumulative charge {self.charge_mc:.1f} mC above limit"
                )
                return 0
            # R9: tracking error too large for too long (also catches a wrong sensor sign
            # or scale)
            err = abs(q_des - q)
            if math.isfinite(err) and err > lim.tracking_error_max_deg * RAD_PER_DEG:
                self._err_since = t if self._err_since is None else self._err_since
                if t - self._err_since > lim.tracking_error_time_s:
                    self._latch(
                        t,
                        "tracking-error",
                        f"tracking error above {lim.tracking_error_max_deg} deg for "
                        f"{lim.tracking_error_time_s} s",
                    )
                    return 0
            else:
                self._err_since = None
            # R1: clamp and quantise; R4: slew from the last value sent
            target = self._cal.to_ma(v, self.limit_ma)
            step = self._slew
            ma = int(min(max(target, self.last_ma - step), self.last_ma + step))
            ma -= ma % 2  # the slew step need not be even; the device grid is
            ma = max(0, min(ma, self.limit_ma))
            # R9: saturated for too long (the signature of fatigue/overstimulation)
            if target >= self.limit_ma:
                self._sat_since = t if self._sat_since is None else self._sat_since
                if t - self._sat_since > lim.saturation_time_s:
                    self._latch(
                        t, "saturation", f"output at the cap for {lim.saturation_time_s} s"
                    )
                    return 0
            else:
                self._sat_since = None
            return self._send(t, ma)

    def _send(self, t: float, ma: int) -> int:
        # Last line of defence (R1, R3): never hand anything else to a driver.
        if not (isinstance(ma, int) and 0 <= ma <= self.limit_ma and ma % 2 == 0):
            self._latch(t, "internal", f"refused to send {ma!r} mA")
            return 0
        try:
            self._stim.set_intensity((ma,) * self._n)
        except DeviceError as e:
            self._latch(t, f"device-{e.kind}", str(e))
            return 0
        except (OSError, ValueError) as e:
            self._latch(t, "device-link", f"sending the update failed: {e}")
            return 0
        self.last_ma = ma
        return ma


def _posture_problem(
    samples: Sequence[AngleSample], t: float, cfg: HardwareConfig
) -> tuple[str, str, float]:
    """(fault kind, message, mean angle in rad) of the S1 check; message "" if it passed."""
    lim = cfg.limits
    rest = math.radians(cfg.calibration.rest_angle_deg)
    tol = math.radians(lim.posture_tolerance_deg)
    if not samples:
        return "sensor-posture", "no sensor sample to check the known posture with", math.nan
    qs = [s.q for s in samples]
    if not all(math.isfinite(s.q) and math.isfinite(s.dq) and math.isfinite(s.t)
               for s in samples):
        return "sensor-posture", "non-finite sample at rest (R8 S1)", math.nan
    if not 0.0 <= t - samples[-1].t <= lim.stale_s:
        age = (t - samples[-1].t) * 1e3
        return "sensor-stale", f"no fresh sample at rest ({age:.0f} ms old, R8 S1)", math.nan
    q_mean = sum(qs) / len(qs)
    span = max(qs) - min(qs)
    if span > math.radians(lim.posture_still_deg):
        return (
            "sensor-posture",
            f"the leg is not still before arming: the angle moved {math.degrees(span):.2f} "
            f"deg within {lim.posture_window_s} s (at most {lim.posture_still_deg} deg, R8 S1)",
            q_mean,
        )
    if abs(q_mean - rest) > tol:
        ratio = f"; {q_mean / rest:.2f} times the known angle" if rest != 0.0 else ""
        return (
            "sensor-posture",
            f"at rest the sensor reads {math.degrees(q_mean):.2f} deg, the known posture is "
            f"{cfg.calibration.rest_angle_deg} +- {lim.posture_tolerance_deg} deg"
            f"{ratio} (sensor scale, sign or offset wrong? R8 S1)",
            q_mean,
        )
    return "", "", q_mean


def step_tolerance(lim, dt: float) -> float:
    """R8 S2 tolerance (rad) over a spacing of dt s: the configured mismatch plus the
    trapezoid's worst error when |q''| <= max_acceleration_deg_s2 (A dt^2 / 4)."""
    return math.radians(lim.max_step_mismatch_deg + lim.max_acceleration_deg_s2 * dt * dt / 4)


def _reject_reason(s: AngleSample, last: AngleSample | None, lim) -> str:
    if not (math.isfinite(s.q) and math.isfinite(s.dq) and math.isfinite(s.t)):
        return "non-finite"
    if not (lim.sensor_min_deg * RAD_PER_DEG <= s.q <= lim.sensor_max_deg * RAD_PER_DEG):
        return "out of range"
    if abs(s.dq) > lim.max_velocity_deg_s * RAD_PER_DEG:
        return "implausible velocity"
    if last is not None:
        if abs(s.q - last.q) > lim.max_jump_deg * RAD_PER_DEG:
            return "jump"
        dt = s.t - last.t
        if dt > 0 and abs(s.q - last.q) / dt > lim.max_velocity_deg_s * RAD_PER_DEG:
            return "implausible velocity"
        # R8 S2: the angle moved as the sensor's own velocity says. The velocity estimate
        # above depends on how far apart the samples are (8 deg in 10 ms is a plausible
        # 800 deg/s); this does not, so a change of the angle's scale or sign by more
        # than the tolerance is rejected at the change (spacings above the limit are S3).
        # A sample with the last one's timestamp (or an earlier one) must not have moved
        # either: a scale applied to a sample read twice before the sensor updated it
        # changes the angle with no time passing (measured: 8 deg at 0 ms, accepted
        # by the jump check and missed when only dt > 0 was checked).
        if dt <= STEP_CHECK_MAX_DT_S:
            dt = max(dt, 0.0)
            moved = 0.5 * (s.dq + last.dq) * dt
            if abs((s.q - last.q) - moved) > step_tolerance(lim, dt):
                return "inconsistent velocity"
    return ""
