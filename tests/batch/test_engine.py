"""The batch engine computes the trials of nmes.sim.loop.simulate, batched or alone."""

import dataclasses

import numpy as np
import pytest

from nmes import batch
from nmes.analysis.metrics import result_metrics
from nmes.batch import kernel as K
from nmes.cohort.runner import ChunkTask, chunk_spec
from nmes.experiments.registry import build, get_scenario

ENGINES = ["numpy"] + (["numba"] if K.HAVE_NUMBA else [])
KEYS = ("rms_error_deg", "max_steady_state_error_deg", "rms_steady_state_error_deg",
        "rms_input", "max_steady_state_input", "max_abs_input", "rms_applied_input",
        "rms_error_extension_deg", "rms_error_flexion_deg")


def _close(a, b, rtol=1e-9):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    ok = ~np.isnan(a)
    np.testing.assert_allclose(a[ok], b[ok], rtol=rtol, atol=1e-12)


def _check_against_simulate(built, engine):
    ref = result_metrics(built.simulate(), settle_s=built.settle_s)
    res = batch.run(batch.from_built(built), backend=engine)
    for k in KEYS:
        _close(res.metrics[k], [m[k] for m in ref])
    assert res.status == [m["status"] for m in ref]


@pytest.mark.parametrize("engine", ENGINES)
def test_rise_with_noise_and_disturbance_equals_simulate(engine):
    sc = get_scenario("rise-trial-15s", ["sim.duration_s=5.0"])  # encoder noise + spasticity
    _check_against_simulate(build(sc, batch=3, seed=11), engine)


def _other_controller(kind, built):
    from nmes.controllers.nn_rise import NNRise
    from nmes.controllers.predictor import PDCompensated

    c = built.controller
    if kind == "nn_rise":
        ctrl = NNRise(ks=c.ks, beta=c.beta, alpha1=c.alpha1, alpha2=c.alpha2, dt=c.dt)
    else:
        ctrl = PDCompensated(k_b=25.0, alpha=3.0, B=0.4, delay_s=0.07, dt=c.dt, n_out=1,
                             unit="V")
    return dataclasses.replace(built, controller=ctrl)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("kind", ["nn_rise", "pd_compensated"])
def test_nn_rise_and_pd_compensator_equal_simulate(kind, engine):
    sc = get_scenario("rise-dual-period", ["sim.duration_s=5.0"])
    _check_against_simulate(_other_controller(kind, build(sc, batch=2, seed=3)), engine)


@pytest.mark.parametrize("engine", ENGINES)
def test_batch_equals_its_subjects_run_one_at_a_time(engine):
    # Varied subjects, per-leg delays, noise streams, disturbances and gains.
    task = ChunkTask(scenario="rise-dual-period", overrides=("sim.duration_s=2.0",), seed=4,
                     first=0, n=3, gains=(("ks", np.array([8.0, 10, 12, 14, 9, 11])),))
    spec, _ = chunk_spec(task)
    assert len(set(spec.delay_samples)) > 1
    whole = batch.run(spec, backend=engine)
    for b in range(spec.batch):
        alone = batch.run(spec.subset([b]), backend=engine)
        for k in KEYS:
            _close(alone.metrics[k][0], whole.metrics[k][b])
        np.testing.assert_allclose(alone.x_final[0], whole.x_final[b], rtol=1e-9, atol=1e-12)


@pytest.mark.skipif(not K.HAVE_NUMBA, reason="numba not installed")
def test_numba_and_numpy_paths_agree_on_a_cohort_chunk():
    spec, _ = chunk_spec(ChunkTask(scenario="rise-dual-period", seed=9, n=2,
                                   overrides=("sim.duration_s=2.0",)))
    a = batch.run(spec, backend="numba")
    b = batch.run(spec, backend="numpy")
    for k in KEYS:
        _close(a.metrics[k], b.metrics[k])


@pytest.mark.parametrize("engine", ENGINES)
def test_decimated_traces_equal_the_full_result(engine):
    sc = get_scenario("rise-trial-15s", ["sim.duration_s=1.0"])
    built = build(sc, batch=2, seed=2)
    full = built.simulate()
    got = []
    batch.run(batch.from_built(built), backend=engine, trace_every=10, time_block=300,
              trace_sink=lambda k, t, qd, tr: got.append((k, tr.copy())))
    k = np.concatenate([g[0] for g in got])
    tr = np.concatenate([g[1] for g in got], axis=1)
    np.testing.assert_array_equal(k, np.arange(0, 1000, 10))
    np.testing.assert_allclose(tr[K.TR_Q].T, full.q[:, k, 0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tr[K.TR_QM].T, full.q_meas[:, k, 0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tr[K.TR_UCMD].T, full.u_cmd[:, k, 0], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(tr[K.TR_UA].T, full.u_applied[:, k, 0], rtol=1e-9, atol=1e-9)


def test_time_blocks_do_not_change_the_result():
    spec = batch.from_built(build(get_scenario("rise-trial-15s", ["sim.duration_s=1.0"]),
                                  batch=2, seed=1))
    a = batch.run(spec, time_block=1000)
    b = batch.run(spec, time_block=137)
    for k in KEYS:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k])


def test_unsupported_components_are_refused_in_one_line():
    from nmes.controllers.constant import Constant
    from nmes.errors import ConfigError

    built = build(get_scenario("rise-dual-period", ["sim.duration_s=1.0"]))
    built = dataclasses.replace(built, controller=Constant(value=1.0, dt=0.001))
    with pytest.raises(ConfigError, match="controller.kind"):
        batch.from_built(built)
    # per-member assumed delays are for the numpy simulator only
    built = build(get_scenario("knee-pd-comp-2s", ["sim.duration_s=1.0"]), batch=2)
    c = built.controller
    built = dataclasses.replace(built, controller=dataclasses.replace(
        c, delay_s=np.array([c.delay_s, 2 * c.delay_s])))
    with pytest.raises(ConfigError, match="one assumed delay and one B"):
        batch.from_built(built)


@pytest.mark.skipif(not K.HAVE_NUMBA, reason="numba not installed")
def test_single_subject_build_first_then_a_batch():
    # The single-subject build runs first here: the batch builds loaded after it (from
    # numba's cache, in a later process) must still compute every subject of a block.
    spec, _ = chunk_spec(ChunkTask(scenario="rise-dual-period", seed=5, n=40,
                                   overrides=("sim.duration_s=0.3",), variation=False))
    alone = [batch.run(spec.subset([b]), backend="numba") for b in (0, 70, 79)]
    whole = batch.run(spec, backend="numba")
    ref = batch.run(spec, backend="numpy")
    for k in KEYS:
        _close(whole.metrics[k], ref.metrics[k])
    for a, b in zip(alone, (0, 70, 79)):
        np.testing.assert_allclose(a.x_final[0], whole.x_final[b], rtol=1e-9, atol=1e-12)
