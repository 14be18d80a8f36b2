"""Named fault injectors for the fault-injection matrix of safety.md.

Each injector fires at ``at_s`` seconds after the loop's first tick. Sensor and
controller faults wrap the sensor or the controller (the design guide's "cross-cutting
behaviour wraps"); loop faults act inside the tick; device faults ask the emulated
device to misbehave (they need ``--device emulator``). ``fired_at`` records the
monotonic time the fault took effect, from which latencies are measured.
"""

from __future__ import annotations

import math
import time
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from nmes.errors import ConfigError
from nmes.units import RAD_PER_DEG

from .interfaces import AngleSample


@dataclass(frozen=True, slots=True)
class FaultSpec:
    name: str
    target: str  # "sensor", "controller", "loop", "device", "supervisor"
    description: str
    expected: str  # the safe behaviour safety.md asks for


# The matrix itself is data (faults.toml), in safety.md's order.
FAULTS: dict[str, FaultSpec] = {
    name: FaultSpec(name, **row)
    for name, row in tomllib.loads(
        Path(__file__).with_name("faults.toml").read_text("utf-8")).items()
}

# -- sensor scale and sign (issue 17; R8 S1-S3 in supervisor.py) ----------------------
# A wrong conversion constant in the sensor path: both the angle and the velocity are
# multiplied by k (sensor-sign is k = -1, sensor-scale is k = 0.5). Injected at 0 s the
# scale is there from the first sample (S1 must refuse to arm); later it is a change of
# scale mid-trial (S2 must stop the trial).
SCALE_FAULTS: dict[str, tuple[float, float]] = {
    "sensor-sign": (-1.0, -1.0),
    "sensor-scale": (0.5, 0.5),
    **{f"sensor-scale-{k:g}": (k, k) for k in (0.5, 0.8, 1.25, 2.0)},
}
for _name, (_kq, _kdq) in SCALE_FAULTS.items():
    if _name not in FAULTS:
        FAULTS[_name] = FaultSpec(
            _name, "sensor", f"angle and velocity times {_kq:g}",
            "refused at arming from 0 s (S1); mid-trial stopped at the change (S2)",
        )
del _name, _kq, _kdq
# -- end of the sensor scale and sign block --------------------------------------------

_DEVICE_ARG = {
    "device-no-ack": ("no-ack", None),
    "device-late-reply": ("late-reply", 0.3),
    "device-error-reply": ("error-reply", 1),  # one refused update; Stop is then honoured
    "device-busy": ("busy", 1),
    "device-busy-then-newer": ("busy-then-newer", None),
    "device-electrode-error": ("electrode-error", None),
    "device-emergency-switch": ("emergency-switch", None),
    "device-corrupt": ("corrupt", None),
    "device-fatigue": ("fatigue", 0.2),
    "serial-lost": ("serial-lost", None),
}


def parse_inject(text: str) -> tuple[str, float]:
    """``NAME@T`` -> (name, seconds). Raises ConfigError with the allowed names."""
    name, sep, at = text.partition("@")
    if not sep:
        raise ConfigError("--inject", f"expected FAULT@T, e.g. sensor-nan@5 (got {text!r})")
    if name not in FAULTS:
        raise ConfigError("--inject", f"unknown fault {name!r}; allowed: {', '.join(FAULTS)}")
    try:
        t = float(at)
    except ValueError:
        raise ConfigError("--inject", f"time must be a number of seconds (got {at!r})") from None
    if not (math.isfinite(t) and t >= 0.0):
        raise ConfigError("--inject", f"time must be a finite number >= 0 s (got {at!r})")
    return name, t


class Injector:
    """One scheduled fault. The loop calls ``start`` once and ``tick`` every tick."""

    def __init__(self, name: str, at_s: float, emulator: Any = None) -> None:
        if name not in FAULTS:
            raise ConfigError("--inject", f"unknown fault {name!r}; allowed: {', '.join(FAULTS)}")
        self.name = name
        self.spec = FAULTS[name]
        self.at_s = float(at_s)
        self.emulator = emulator
        self.t_fire = math.inf
        self.fired_at: float | None = None
        self._done = False
        self._orig_time = None
        self.clock = time.monotonic  # the loop's clock from start() on (fake in tests)
        if self.spec.target == "device" and emulator is None:
            raise ConfigError("--inject", f"{name} needs --device emulator")

    # -- wiring --
    def start(self, t0: float, loop) -> None:
        self.t_fire = t0 + self.at_s
        self.clock = loop.clock

    def active(self, now: float) -> bool:
        if now >= self.t_fire:
            if self.fired_at is None:
                self.fired_at = now
            return True
        return False

    def tick(self, now: float, loop) -> None:
        if self._done or not self.active(now):
            return
        n = self.name
        if n == "loop-overrun":
            if now - self.fired_at < 0.3:
                time.sleep(0.003)  # every tick 3 ms late for 300 ms: the policy must trip
                return
        elif n == "loop-hang":
            t_end = time.monotonic() + 3.0
            while time.monotonic() < t_end:  # a hung loop: no heartbeat, no traffic
                time.sleep(0.01)
        elif n == "wall-clock-jump":
            real = time.time
            self._orig_time = real
            time.time = lambda: real() + 3600.0  # type: ignore[assignment]
        elif n == "estop":
            loop.sup.emergency_stop(now)
        elif self.spec.target == "device":
            kind, arg = _DEVICE_ARG[n]
            self.emulator.inject(kind, arg, wait=False)  # never block the loop
        if loop.log is not None:
            loop.log.event("inject", now, fault=n)
        self._done = True

    def restore(self) -> None:
        if self._orig_time is not None:
            time.time = self._orig_time  # type: ignore[assignment]
            self._orig_time = None

    def wrap_sensor(self, sensor):
        return _FaultySensor(sensor, self) if self.spec.target == "sensor" else sensor

    def wrap_controller(self, ctrl):
        return _FaultyController(ctrl, self) if self.spec.target == "controller" else ctrl


class _FaultySensor:
    def __init__(self, inner, inj: Injector) -> None:
        self.inner = inner
        self.inj = inj
        self._frozen: AngleSample | None = None
        self._spiked = False
        self._t_drift: float | None = None  # sample time at which angle-limit began

    def read(self) -> AngleSample:
        s = self.inner.read()
        now = self.inj.clock()
        if not self.inj.active(now):
            return s
        n = self.inj.name
        if n == "sensor-nan":
            return replace(s, q=math.nan)
        if n == "sensor-inf":
            return replace(s, q=math.inf)
        if n == "sensor-spike":
            if not self._spiked:
                self._spiked = True
                return replace(s, q=s.q + 40 * RAD_PER_DEG)
            return s
        if n == "sensor-stuck":
            self._frozen = self._frozen or s
            return replace(s, q=self._frozen.q, dq=0.0)
        if n == "sensor-stale":
            self._frozen = self._frozen or s
            return self._frozen
        if n in SCALE_FAULTS:
            kq, kdq = SCALE_FAULTS[n]
            return replace(s, q=kq * s.q, dq=kdq * s.dq)
        if n == "angle-limit":
            # 90 deg/s (below the jump limit) in the samples' own time, so that the drift
            # agrees with the velocity it adds (R8 S2); timed by the read, a sample read
            # twice would move with no time passing, which S2 rightly rejects
            if self._t_drift is None:
                self._t_drift = s.t
            drift = min(max(s.t - self._t_drift, 0.0), 1.0) * 90 * RAD_PER_DEG
            return replace(s, q=s.q + drift, dq=s.dq + 90 * RAD_PER_DEG)
        return s


class _FaultyController:
    def __init__(self, inner, inj: Injector) -> None:
        self.inner = inner
        self.inj = inj
        for a in ("dt", "n_out", "unit", "needs_acceleration"):
            setattr(self, a, getattr(inner, a))

    def init(self, *a, **k):
        return self.inner.init(*a, **k)

    def step(self, state, t, dt, y, ref):
        u, s = self.inner.step(state, t, dt, y, ref)
        if not self.inj.active(self.inj.clock()):
            return u, s
        n = self.inj.name
        if n == "controller-raise":
            raise RuntimeError("injected controller failure")
        bad = {"controller-nan": math.nan, "controller-inf": math.inf, "controller-huge": 1e9}[n]
        return u * 0 + bad, s


def make_injectors(specs: list[tuple[str, float]], emulator: Any = None) -> list[Injector]:
    return [Injector(n, t, emulator) for n, t in specs]


def describe_faults() -> str:
    w = max(len(n) for n in FAULTS)
    return "\n".join(
        f"{f.name:<{w}}  {f.target:<10}  {f.description}; expected: {f.expected}"
        for f in FAULTS.values()
    )
