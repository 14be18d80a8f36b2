"""Independent reference implementations: the test oracle of the engine.

These are the per-tick numpy simulator and the numpy forms of every control law and
sensor that the single-source compiled laws replaced, kept verbatim (with imports
pointed here), and per-equation plant derivatives (:mod:`oracle.plants`). The engine's
results are checked against them; they are never used by the package.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from oracle import (
    baseline,
    constant,
    nn_backstepping,
    nn_rise,
    phase_switched,
    playback,
    predictor,
    rise,
    rise_dcal,
    sensors,
)
from oracle.loop import simulate as _simulate
from oracle.plants import DelayedOracle, KneeOracle, TwoLinkOracle, two_link_inertia

_CONTROLLERS = {
    "Rise": rise.Rise, "NNRise": nn_rise.NNRise, "PD": baseline.PD, "PID": baseline.PID,
    "PDCompensated": predictor.PDCompensated, "PIDCompensated": predictor.PIDCompensated,
    "NNBackstepping": nn_backstepping.NNBackstepping, "RiseDcal": rise_dcal.RiseDcal,
    "Constant": constant.Constant, "PhaseSwitched": phase_switched.PhaseSwitched,
    "Playback": playback.Playback,
}


def _copy(obj, cls, **extra):
    names = {f.name for f in dataclasses.fields(cls)}
    kw = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.name in names}
    kw.update(extra)
    return cls(**kw)


def controller(c):
    name = type(c).__name__
    cls = _CONTROLLERS[name]
    if name == "PIDCompensated":
        def inv(q, c=c):
            if c.n_out == 1:
                return np.full((q.shape[0], 1, 1), 1.0 / float(c.inertia))
            return np.linalg.inv(two_link_inertia(c.inertia, q))

        return _copy(c, cls, inverse_inertia=inv)
    if name == "PhaseSwitched":
        return _copy(c, cls, extension=controller(c.extension), flexion=controller(c.flexion))
    return _copy(c, cls)


def plant(p):
    name = type(p).__name__
    return {"KneePlant": KneeOracle, "TwoLinkPlant": TwoLinkOracle,
            "StateDelayedPlant": DelayedOracle}[name](p)


def sensor(s):
    return _copy(s, getattr(sensors, type(s).__name__))


def simulate(built, **over):
    """The reference trial of a built scenario (same arguments as ``built.simulate``)."""
    kw = dict(dt=built.dt, duration_s=built.duration_s,
              integration_step_s=built.integration_step_s, input_delay_s=built.input_delay_s,
              stimulation=built.stimulation, sensor=sensor(built.sensor),
              disturbance=built.disturbance, x0=built.x0, batch=built.batch, seed=built.seed,
              input_limit=built.input_limit, limit_policy=built.limit_policy)
    kw.update(over)
    return _simulate(plant(built.plant), controller(built.controller), built.reference, **kw)
