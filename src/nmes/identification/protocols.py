"""The identification protocols (scenarios ``id-*``) and recordings simulated from them.

Each protocol is an open-loop stimulation sequence (the playback controller) at a fixed
30 Hz and 100 us, amplitudes within 0-35 V (the default hardware calibration maps 35 V
to 70 mA, its cap), so each runs unchanged through ``nmes hw run``'s supervisor:

| scenario | what it identifies | length |
|---|---|---|
| id-pendulum-drop | passive moments (2-3), (2-4), inertia (2-2) | 20 s |
| id-ramp-steps | recruitment (4-6), F_max (4-2), calcium rate (4-5), delay | 41 s |
| id-sustained | fatigue and recovery (4-7) | 128 s |

:func:`simulate_recording` runs a protocol (or any amplitude-modulated scenario) on a
virtual subject, with the scenario's encoder (quantisation, noise) and delay, and
returns what a recording of it would hold.
"""

from __future__ import annotations

import numpy as np

from nmes.identification.recordings import Recording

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
