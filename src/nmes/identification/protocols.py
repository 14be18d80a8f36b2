"""The identification protocols (scenarios ``id-*``) and recordings simulated from them.

Each protocol is an open-loop stimulation sequence (the playback controller) at a fixed
30 Hz and 100 us, amplitudes within 0-35 V (the default hardware calibration maps 35 V
to 70 mA, its cap), so each runs unchanged through ``nmes hw run``'s supervisor:

| scenario | what it identifies | length |
|---|---|---|
| id-threshold | where the others are placed: the motor threshold (run first) | <= 55 s |
| id-pendulum-drop | passive moments (2-3), (2-4), inertia (2-2) | 20 s |
| id-ramp-steps | recruitment (4-6), F_max (4-2), calcium rate (4-5), delay | 41 s |
| id-sustained | fatigue and recovery (4-7) | 128 s |

:func:`simulate_recording` runs a protocol (or any amplitude-modulated scenario) on a
virtual subject, with the scenario's encoder (quantisation, noise) and delay, and
returns what a recording of it would hold.

The three fitted protocols are written for the population's median threshold (15 V):
their amplitudes recruit nothing in a person whose threshold is near or above their
35 V top (a tenth of the virtual population, docs/population.md). ``id-threshold``, run
first, ramps at 1 V/s until the knee rises 2 deg; :func:`threshold_from` estimates the
threshold from where it stopped and :func:`placement` shifts the other protocols by the
amount the person's threshold exceeds the median by 1 V or more (never down: the nominal amplitudes
are already above a lower threshold).
"""

from __future__ import annotations

import numpy as np

from nmes.identification.recordings import Recording

THRESHOLD_PROTOCOL = "id-threshold"
MEDIAN_THRESHOLD_V = 15.0  # V, the population's median V_min (docs/population.md)
TOP_V = 35.0  # V, the fitted protocols' highest amplitude before placement
# V: how far above threshold the 1 V/s ramp stops (the delay, the calcium rise and the
# 2 deg rise against gravity and stiffness): 1.4-2.3 V measured over nine virtual
# subjects with thresholds 11-45 V; with it the estimate was -0.37...+0.80 V from the
# truth over the 50 subjects of the recovery study (tests/identification/test_threshold.py
# checks four within 1 V). It places protocols; the fit then identifies V_min itself.
STOP_ABOVE_THRESHOLD_V = 1.8
STOP_RISE_DEG = 2.0  # deg, id-threshold's stop_rise_deg

PROTOCOLS = {
    "id-pendulum-drop": ("passive moments and inertia", 20.0),
    "id-ramp-steps": ("recruitment, peak force, calcium rate, delay", 41.0),
    "id-sustained": ("fatigue and recovery", 128.0),
}


def simulate_recording(scenario: str, *, plant: dict | None = None, delay_s: float | None = None,
                       seed: int = 0, overrides=(), name: str | None = None) -> Recording:
    """A recording of ``scenario`` on the subject with knee/muscle values ``plant``
    (scalars) and electromechanical delay ``delay_s`` (default: the scenario's)."""
    import dataclasses

    from nmes.experiments.components import knee_from_config
    from nmes.experiments.registry import build, get_scenario

    sc = get_scenario(scenario, list(overrides))
    built = build(sc, batch=1, seed=seed, plant=knee_from_config(sc.plant, plant or {}))
    if delay_s is not None:
        built = dataclasses.replace(built, input_delay_s=float(delay_s))
    res = built.simulate()
    stim = built.stimulation
    amp = np.clip(res.u_cmd[0, :, 0], stim.lower, stim.upper)
    return Recording(name=name or sc.name, dt=built.dt, q=res.q_meas[0, :, 0].copy(),
                     amplitude=amp, frequency_hz=stim.frequency_hz,
                     pulse_width_us=stim.pulse_width_us, source="simulated")


def threshold_from(rec: Recording, floor_v: float = 10.0) -> float:
    """The recruitment threshold (V) estimated from an ``id-threshold`` recording: the
    highest amplitude (where the ramp stopped) less :data:`STOP_ABOVE_THRESHOLD_V`.
    Refused when the ramp never stopped (no movement up to its top)."""
    from nmes.errors import ConfigError

    on = np.nonzero(rec.amplitude > floor_v + 1e-9)[0]
    if on.size == 0:
        raise ConfigError(rec.name, "no stimulation above the floor: not an id-threshold "
                                    "recording")
    first, last = int(on[0]), int(on[-1])
    top = float(np.max(rec.amplitude))  # at the stop (the supervisor's slew limit then
    # brings the current down to the floor over a few pulses: not the stop's amplitude)
    rest = float(np.median(rec.q[:max(first, 1)]))
    if np.rad2deg(np.max(rec.q[first: last + 2]) - rest) < STOP_RISE_DEG - 0.5:
        raise ConfigError(rec.name, f"the ramp ended at {top:.1f} V without a "
                                    f"{STOP_RISE_DEG:g} deg movement; the threshold is "
                                    f"above it")
    return max(floor_v, top - STOP_ABOVE_THRESHOLD_V)


def shift_for(threshold_v: float) -> float:
    """How far (V) the fitted protocols' amplitudes move up for threshold ``threshold_v``:
    its excess over the median, none below 1 V (within the estimate's own error)."""
    d = max(0.0, float(threshold_v) - MEDIAN_THRESHOLD_V)
    return d if d >= 1.0 else 0.0


def placement(threshold_v: float) -> tuple[str, ...]:
    """``--set`` overrides that place a fitted protocol above threshold ``threshold_v``."""
    d = shift_for(threshold_v)
    if d == 0.0:
        return ()
    return (f"controller.shift_v={d:.3f}", f"stimulation.upper={TOP_V + d:.3f}")
