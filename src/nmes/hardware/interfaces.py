"""Device interfaces: a current-controlled stimulator and a timestamped angle sensor.

The safety supervisor (``supervisor.py``) is written against these protocols only, so
the same supervisor sits in front of the RehaStim2 driver, the emulator-backed driver and
the test doubles. All times are ``time.monotonic()`` seconds (safety.md R7: never the
wall clock).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable


class DeviceError(Exception):
    """The stimulator reported an error or stopped answering (latched fault, R10)."""

    def __init__(self, kind: str, message: str):
        self.kind = kind  # short machine-readable name, e.g. "no-ack", "electrode"
        super().__init__(message)


@dataclass(frozen=True, slots=True)
class AngleSample:
    """One encoder sample: when it was taken (monotonic s), angle (rad), velocity (rad/s)."""

    t: float
    q: float
    dq: float


@dataclass(frozen=True, slots=True)
class DeviceStatus:
    """What the host knows about the device after the last ``poll``."""

    connected: bool
    stimulating: bool
    error: str = ""  # last error reported by the device or the link, "" if none
    pending_acks: int = 0


@runtime_checkable
class Stimulator(Protocol):
    """A current-controlled multi-channel stimulator.

    ``set_intensity`` takes milliamps per channel that the caller has already made
    finite, in range and on the 2 mA grid (RehaStim2 manual); implementations check and
    refuse (raise ValueError before storing anything, cf. pysciencemode hazard 5).
    ``keep_alive`` is called only from the control loop's heartbeat (hazard 1).
    Every method returns or raises within a bounded time (R6).
    """

    n_channels: int

    def arm(self) -> None:
        """Configure the channels (no current flows yet)."""
        ...

    def set_intensity(self, currents_ma: tuple[int, ...]) -> None:
        """Current per channel for the next pulses (starts stimulation on first call)."""
        ...

    def keep_alive(self) -> None:
        """Feed the device watchdog if nothing else was sent recently."""
        ...

    def poll(self) -> DeviceStatus:
        """Read replies without blocking; raise DeviceError on a device or link error."""
        ...

    def stop(self) -> bool:
        """Stop stimulation; True if the device confirmed it within the bounded wait."""
        ...

    def close(self) -> None: ...


@runtime_checkable
class AngleSensor(Protocol):
    """Knee angle encoder."""

    def read(self) -> AngleSample:
        """The latest sample (non-blocking)."""
        ...
