"""Every built-in scenario through the one engine: a batch equals its members run alone
(to the last bit), and both equal the independent reference implementations of
tests/oracle (1e-9 relative).

Each trial runs 0.6 s with what makes the tick's branches matter turned on: encoder
noise and a spasticity-like disturbance on the knee, per-member plant parameters, the
PD + compensator's resting bias and stimulator limits, and the robot's torque limits
under both policies (tightened so that they act within the trial).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import oracle
from nmes.engine.build import METRIC_NAMES
from nmes.experiments.registry import build, get_scenario, list_scenarios
from nmes.plants.knee import KneePlant
from nmes.plants.two_link import TwoLinkPlant
from nmes.signals.disturbances import spasticity
from nmes.signals.sensors import EncoderSensor
from nmes.sim.loop import simulate, subject_rngs

NAMES = [s["name"] for s in list_scenarios()]
B = 3
DURATION = "sim.duration_s=0.6"


def _vary(obj, name, values):
    return dataclasses.replace(obj, **{name: np.asarray(values, dtype=float)})


def _prepared(name: str, policy: str = "abort"):
    """The scenario's batch of 3 with per-member parameters, noise and disturbance on."""
    built = build(get_scenario(name, [DURATION]), batch=B, seed=7)
    plant = built.plant
    ch = {}
    if isinstance(plant, KneePlant):
        plant = dataclasses.replace(plant, params=_vary(plant.params, "m", [4.0, 4.3, 4.7]),
                                    muscle=_vary(plant.muscle, "F_max",
                                                 np.array([0.9, 1.0, 1.15]) * plant.muscle.F_max))
        ch["disturbance"] = spasticity(subject_rngs(3, B), rms_nm=0.4)
        if isinstance(built.sensor, EncoderSensor):
            ch["sensor"] = dataclasses.replace(built.sensor, noise_rad=2e-4)
    if isinstance(plant, TwoLinkPlant):
        plant = dataclasses.replace(plant, params=_vary(plant.params, "p1", [3.2, 3.473, 3.7]))
        ch["input_limit"] = [60.0, 6.0]
        ch["limit_policy"] = policy
    return dataclasses.replace(built, plant=plant, **ch)


def _run(built):
    return simulate(built.plant, built.controller, built.reference, dt=built.dt,
                    duration_s=built.duration_s, integration_step_s=built.integration_step_s,
                    input_delay_s=built.input_delay_s, stimulation=built.stimulation,
                    sensor=built.sensor, disturbance=built.disturbance, x0=built.x0,
                    batch=built.batch, seed=built.seed, input_limit=built.input_limit,
                    limit_policy=built.limit_policy, settle_s=0.3)


def _close(a, b, what):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, what
    assert np.array_equal(np.isnan(a), np.isnan(b)), what
    ok = ~np.isnan(a)
    scale = max(float(np.max(np.abs(b[ok]), initial=0.0)), 1e-300)
    np.testing.assert_allclose(a[ok], b[ok], rtol=1e-9, atol=1e-9 * scale, err_msg=what)


def _subset(obj, b):
    """The member b of a batch object: every (B, ...) array field sliced, recursively."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        ch = {}
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == B:
                ch[f.name] = v[b: b + 1]
            elif dataclasses.is_dataclass(v):
                ch[f.name] = _subset(v, b)
        return dataclasses.replace(obj, **ch) if ch else obj
    return obj


def _member_alone(built, b):
    one = dataclasses.replace(built, plant=_subset(built.plant, b),
                              disturbance=_subset(built.disturbance, b), batch=1)
    # member b's noise stream is child b of the batch's seed sequence
    seeds = tuple(np.random.SeedSequence(built.seed).spawn(B))
    from nmes.engine.build import run
    from nmes.sim.loop import make_trial

    keep = {}

    def sink(k, t, r, tr):
        keep.setdefault("tr", []).append(tr)

    trial = make_trial(one.plant, one.controller, one.reference, dt=one.dt,
                       duration_s=one.duration_s, integration_step_s=one.integration_step_s,
                       input_delay_s=one.input_delay_s, stimulation=one.stimulation,
                       sensor=one.sensor, disturbance=one.disturbance, batch=1,
                       noise_seeds=(seeds[b],), input_limit=one.input_limit,
                       limit_policy=one.limit_policy, settle_s=0.3)
    out = run(trial, trace_every=1, trace_sink=sink)
    return out, np.concatenate(keep["tr"], axis=0)[:, :, 0]


def _check(built):
    res = _run(built)
    ref = oracle.simulate(built)
    assert res.status == ref.status
    np.testing.assert_array_equal(res.end_index, ref.end_index)
    _close(res.x, ref.x, "plant states")
    _close(res.q_meas, ref.q_meas, "measured angle")
    _close(res.u_cmd, ref.u_cmd, "commands")
    _close(res.u_applied, ref.u_applied, "applied inputs")
    from oracle.metrics import result_metrics

    for mine, theirs in zip(res.extras["metrics"], result_metrics(ref, settle_s=0.3)):
        # the streaming metrics (the oscillation measure is computed from the traces)
        assert {k.split("_j")[0] for k in mine} >= set(METRIC_NAMES)
        for k, v in mine.items():
            if k != "status":
                _close(v, theirs[k], f"metric {k}")
    _equal_alone(built, res)
    return res


def _equal_alone(built, res):
    """A member alone runs the single-subject build (controllers may take other loops for
    a lone subject, e.g. the NN laws' unit-stride ones); it gives the same bits."""
    nx = res.x.shape[2]
    for b in range(B):
        out, tr = _member_alone(built, b)
        assert out.status[0] == res.status[b]
        np.testing.assert_array_equal(tr[:, :nx], res.x[b], f"member {b} alone: states")
        nq, m = res.q_meas.shape[2], res.u_cmd.shape[2]
        np.testing.assert_array_equal(tr[:, nx + nq: nx + nq + m], res.u_cmd[b],
                                      f"member {b} alone: commands")
        for k, v in out.rows()[0].items():
            if k != "status":
                np.testing.assert_array_equal(v, res.extras["metrics"][b][k],
                                              f"member {b} alone: {k}")


@pytest.mark.parametrize("name", NAMES)
def test_engine_equals_members_alone_and_the_reference(name):
    res = _check(_prepared(name))
    assert np.all(np.isfinite(res.x))


@pytest.mark.parametrize("name", [n for n in NAMES if n.startswith("robot-")][:2])
def test_robot_limits_saturate_as_the_reference(name):
    res = _check(_prepared(name, policy="saturate"))
    assert all(s == "completed" for s in res.status)
    assert np.max(np.abs(res.u_cmd[..., 1])) <= 6.0


@pytest.mark.parametrize("name", ["knee-pd-comp-2s", "robot-pd-comp-100ms", "robot-pid-comp-100ms"])
def test_implicit_compensators_equal_members_alone_and_the_reference(name):
    """The compensators' trapezoid form (tests/oracle has the printed, explicit one), to
    the last bit against each member alone: a batch's vectorised loops must fuse the
    same multiply-adds as a lone subject's scalar ones (LLVM may fuse either product of
    a b + c d, and its choice can follow where the operands come from)."""
    built = _prepared(name)
    built = dataclasses.replace(built, controller=dataclasses.replace(
        built.controller, discretisation="implicit"))
    res = _run(built)
    assert all(s == "completed" for s in res.status)
    _equal_alone(built, res)
