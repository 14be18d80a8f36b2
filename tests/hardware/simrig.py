"""A deterministic bench: the real-time loop and the supervisor on a simulated clock.

The fault-matrix tests (test_fault_matrix.py) run against the emulated RehaStim2 on the
wall clock, so the phase of the trajectory at which a fault lands, the sample spacing
and the machine's stalls differ from run to run. Here the same ``RealTimeLoop`` and
``Supervisor`` run on a clock that only the loop's own sleeps advance, against an
in-process stimulator with the scenario's knee behind it: every run is a function of its
arguments alone, so a case that passes once passes every time, at any phase of the
trajectory, in a fraction of real time.

What the bench models, as the emulator does (emulator.py): pulses on the device's own
grid from the first update, the latest update before a pulse is the one applied, the
current mapped back to volts with the subject's calibration, the electromechanical
delay, the plant integrated with RK4 at the scenario's step, and the scenario's encoder
(quantised angle, filtered velocity) sampled every step. What it leaves out: the byte
protocol, acknowledgements and the device watchdog (test_fault_matrix.py covers them).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from nmes.hardware.config import HardwareConfig, load_config
from nmes.hardware.faults import Injector
from nmes.hardware.interfaces import AngleSample, DeviceStatus
from nmes.hardware.rtloop import LoopResult, RealTimeLoop
from nmes.hardware.supervisor import Supervisor

# The default limits; the loop does not spin (spinning on a clock that does not move
# would never end) and asks for no real-time priority (nothing here is timed).
BENCH_CFG = load_config({"loop": {"spin_s": 0.0, "realtime_priority": 0}})


class FakeClock:
    """Monotonic seconds that move only by ``sleep`` (and 1 ns per read, so that a spin
    on the clock always ends)."""

    def __init__(self, t0: float = 1000.0) -> None:
        self.t = t0

    def __call__(self) -> float:
        self.t += 1e-9
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += max(float(dt), 0.0)


class SimRig:
    """Stimulator and AngleSensor over the scenario's plant, on ``clock``."""

    n_channels = 1

    def __init__(self, clock: FakeClock, cfg: HardwareConfig, built) -> None:
        self.clock = clock
        self.cal = cfg.calibration_map()
        self.interval_s = cfg.interval_ms / 1000.0
        self.plant = built.plant
        x0 = built.x0 if built.x0 is not None else self.plant.initial_state(1)
        self.x = np.array(x0, dtype=float).reshape(1, -1)
        self.delay_s = float(built.input_delay_s)
        self.h = float(built.integration_step_s)
        self.encoder = built.sensor
        nq = self.plant.n_q
        self.w = np.zeros((1, nq))
        self.enc_state = self.encoder.init(1, self.x[:, :nq]) if self.encoder else None
        self.t_sim = clock.t
        self.t0 = clock.t
        self.sample = AngleSample(self.t_sim, float(self.x[0, 0]), float(self.x[0, 1]))
        self._publish(self.h)
        self.drive: collections.deque[tuple[float, float]] = collections.deque([(-math.inf, 0.0)])
        self.started = False
        self.pending: int | None = None
        self.active = 0
        self.next_pulse = math.inf
        self.pulses: list[tuple[float, int]] = []

    # -- Stimulator --
    def arm(self) -> None:
        pass

    def set_intensity(self, currents_ma: tuple[int, ...]) -> None:
        self._advance()
        (ma,) = currents_ma
        assert isinstance(ma, int) and 0 <= ma <= 130 and ma % 2 == 0, ma
        self.pending = ma
        if not self.started:
            self.started = True
            self.next_pulse = self.clock.t

    def keep_alive(self) -> None:
        pass

    def poll(self) -> DeviceStatus:
        self._advance()
        return DeviceStatus(True, self.started)

    def stop(self) -> bool:
        self._advance()
        self.started = False
        self.pending = None
        self.active = 0
        self.next_pulse = math.inf
        self._set_drive(self.t_sim, 0.0)
        return True

    def close(self) -> None:
        pass

    # -- AngleSensor --
    def read(self) -> AngleSample:
        self._advance()
        return self.sample

    # -- physics --
    def _advance(self) -> None:
        now = self.clock.t
        h = self.h
        while self.t_sim + h <= now:
            while self.next_pulse <= self.t_sim:
                if self.pending is not None:
                    self.active, self.pending = self.pending, None
                self.pulses.append((self.next_pulse, self.active))
                self._set_drive(self.next_pulse, self.cal.to_volts(self.active))
                self.next_pulse += self.interval_s
            u = np.full((1, self.plant.n_u), self._u_at(self.t_sim - self.delay_s))
            self.x = _rk4(self.plant, self.t_sim - self.t0, self.x, u, self.w, h)
            self.t_sim += h
            self._publish(h)

    def _set_drive(self, t: float, volts: float) -> None:
        if self.drive[-1][1] != volts:
            self.drive.append((t, volts))

    def _u_at(self, t: float) -> float:
        while len(self.drive) > 1 and self.drive[1][0] <= t:
            self.drive.popleft()
        return self.drive[0][1]

    def _publish(self, dt: float) -> None:
        nq = self.plant.n_q
        q, dq = self.x[:, :nq], self.x[:, nq : 2 * nq]
        if self.encoder is not None:
            m, self.enc_state = self.encoder.read(
                self.enc_state, q, dq, np.full_like(q, np.nan), None, dt
            )
            q, dq = m.q, m.dq
        self.sample = AngleSample(self.t_sim, float(q[0, 0]), float(dq[0, 0]))

    def last_nonzero_t(self) -> float | None:
        nz = [t for t, ma in self.pulses if ma > 0]
        return nz[-1] if nz else None


def _rk4(plant, t, x, u, w, h):
    adv = getattr(plant, "advance", None)  # the knee's compiled RK4 (same results)
    xn = adv(t, x, u, w, h, 1) if adv is not None else None
    if xn is not None:
        return xn

    def f(tt, xx):
        return plant.derivative(tt, xx, u, w, xx)

    k1 = f(t, x)
    k2 = f(t + h / 2, x + h / 2 * k1)
    k3 = f(t + h / 2, x + h / 2 * k2)
    k4 = f(t + h, x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


class CachedReference:
    """A reference whose samples are remembered: on the bench every run asks for the
    same instants (the clock is deterministic), so runs after the first reuse them."""

    def __init__(self, reference) -> None:
        self.inner = reference
        self._cache: dict[float, np.ndarray] = {}

    def sample(self, t: float) -> np.ndarray:
        r = self._cache.get(t)
        if r is None:
            r = self._cache[t] = np.array(self.inner.sample(t))
        return r.copy()


@dataclass
class BenchRun:
    result: LoopResult
    sup: Supervisor
    rig: SimRig
    injectors: list[Injector]
    events: list[tuple[str, float, dict]]

    def t_trial(self, t: float) -> float:
        """Monotonic time -> seconds from the trial's time zero."""
        return t - self.result.t0

    def fired_at(self) -> float:
        return self.injectors[0].fired_at

    def rejects(self) -> list[dict]:
        return [f for k, _, f in self.events if k == "reject"]


def run_bench(built, *, inject: tuple[tuple[str, float], ...] = (), duration_s: float,
              cfg: HardwareConfig = BENCH_CFG, reference=None, sensor_wrap=None) -> BenchRun:
    """One trial of ``built`` (a built scenario) on the bench; ``inject``: (fault, s).

    ``reference`` replaces ``built.reference`` (e.g. a CachedReference of it);
    ``sensor_wrap(sensor) -> sensor`` sees what the supervisor sees (after injectors).
    """
    clock = FakeClock()
    rig = SimRig(clock, cfg, built)
    injectors = [Injector(n, t) for n, t in inject]
    sensor = rig
    ctrl = built.controller
    for inj in injectors:
        sensor = inj.wrap_sensor(sensor)
        ctrl = inj.wrap_controller(ctrl)
    if sensor_wrap is not None:
        sensor = sensor_wrap(sensor)
    events: list[tuple[str, float, dict]] = []
    sup = Supervisor(rig, cfg, clock=clock, watchdog_thread=False,
                     log=lambda kind, t, **f: events.append((kind, t, f)))
    stim = built.stimulation

    def prepare(v: float) -> float:  # the scenario's stimulation limits, as in cli.py
        return float(stim.clamp(np.array([v]))[0]) if stim is not None else v

    loop = RealTimeLoop(
        controller=ctrl, supervisor=sup, sensor=sensor,
        reference=built.reference if reference is None else reference,
        duration_s=duration_s, prepare=prepare, injectors=injectors,
        clock=clock, sleep=clock.sleep,
    )
    res = loop.run()
    return BenchRun(res, sup, rig, injectors, events)
