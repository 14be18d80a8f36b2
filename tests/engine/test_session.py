"""A trial held open (Session): stopping and going on changes nothing, and gain rows
set between ticks are what the next ticks use."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nmes.controllers.constant import Constant
from nmes.engine.build import Session, run, trace_array
from nmes.errors import ConfigError
from nmes.experiments.registry import build, get_scenario
from nmes.signals.disturbances import spasticity
from nmes.signals.sensors import EncoderSensor
from nmes.sim.loop import make_trial, subject_rngs


def _trial(controller=None, batch=3):
    b = build(get_scenario("rise-dual-period", ["sim.duration_s=0.5"]), batch=batch, seed=3)
    sensor = dataclasses.replace(b.sensor, noise_rad=2e-4) if isinstance(
        b.sensor, EncoderSensor) else b.sensor
    return make_trial(b.plant, controller or b.controller, b.reference, dt=b.dt,
                      duration_s=b.duration_s, integration_step_s=b.integration_step_s,
                      input_delay_s=b.input_delay_s, stimulation=b.stimulation, sensor=sensor,
                      disturbance=spasticity(subject_rngs(5, batch), rms_nm=0.4), batch=batch,
                      seed=3, settle_s=0.2)


def test_advancing_in_pieces_equals_one_run():
    trial = _trial()
    whole = run(trial, time_block=200)
    s = Session(trial, time_block=200)
    for stop in (1, 7, 199, 200, 201, 333, 10_000):  # inside blocks and on their edges
        s.advance(stop)
    assert s.k == trial.T
    part = s.result()
    np.testing.assert_array_equal(part.x_final, whole.x_final)
    for k, v in whole.metrics.items():
        np.testing.assert_array_equal(part.metrics[k], v, err_msg=k)


def test_traces_of_pieces_equal_one_run():
    trial = _trial()
    one, got = [], []
    run(trial, time_block=200, trace_every=5, trace_sink=lambda k, t, r, tr: one.append(tr))
    s = Session(trial, time_block=200, trace_every=5,
                trace_sink=lambda k, t, r, tr: got.append(tr.copy()))
    for stop in (5, 150, 200, 205, 495):
        s.advance(stop)
    s.advance()
    np.testing.assert_array_equal(np.concatenate(got), np.concatenate(one))


def test_trace_written_in_place_equals_the_traces_the_sink_gets():
    """trace_out: the kernel writes the whole trace into one array, in pieces too."""
    trial = _trial()
    one, ticks = [], []
    run(trial, time_block=200, trace_every=5, trace_sink=lambda k, t, r, tr: one.append(tr))
    full = trace_array(trial, 5)
    full[:] = np.nan
    s = Session(trial, time_block=200, trace_every=5, trace_out=full,
                trace_sink=lambda k, t, r, tr: ticks.append(k.copy()))
    for stop in (5, 150, 200, 205, 495):
        s.advance(stop)
    s.advance()
    np.testing.assert_array_equal(full[:, :, :trial.batch], np.concatenate(one))
    np.testing.assert_array_equal(np.concatenate(ticks), np.arange(0, trial.T, 5))


@pytest.mark.parametrize("batch, threads", [(1, True), (3, True), (3, False)])
def test_refs_out_holds_the_reference_samples_the_sink_gets(batch, threads):
    """refs_out: every tick's reference samples, filled block by block (on the inputs'
    own thread when they are prefetched, which also writes into the next block's trace
    rows before the kernel does: the trace must still be the sink's)."""
    trial = _trial(batch=batch)
    refs, one = [], []
    run(trial, time_block=200, trace_every=1, threads=threads,
        trace_sink=lambda k, t, r, tr: (refs.append(r.copy()), one.append(tr.copy())))
    out = np.full((trial.T, 5, 1), np.nan)
    full = trace_array(trial, 1)
    full[:] = np.nan
    s = Session(trial, time_block=200, trace_every=1, threads=threads, trace_out=full,
                refs_out=out)
    for stop in (1, 150, 200, 205, 495):
        s.advance(stop)
    s.advance()
    np.testing.assert_array_equal(out, np.concatenate(refs))
    np.testing.assert_array_equal(full[:, :, :batch], np.concatenate(one))


@pytest.mark.parametrize("bad", ["ticks", "joints", "derivatives", "dtype", "order"])
def test_a_refs_out_of_the_wrong_form_is_refused(bad):
    trial = _trial()
    arr = np.empty((trial.T, 5, 1))
    arr = {"ticks": arr[1:], "joints": np.empty((trial.T, 5, 2)),
           "derivatives": np.empty((trial.T, 4, 1)), "dtype": arr.astype(np.float32),
           "order": np.asfortranarray(np.empty((trial.T, 5, 3)))[:, :, :1]}[bad]
    with pytest.raises(ConfigError, match="refs_out"):
        run(trial, refs_out=arr)


@pytest.mark.parametrize("bad", ["shape", "dtype", "order", "every"])
def test_a_trace_out_of_the_wrong_form_is_refused(bad):
    trial = _trial()
    every = 0 if bad == "every" else 5
    arr = trace_array(trial, 5)
    arr = {"shape": arr[1:], "dtype": arr.astype(np.float32),
           "order": np.asfortranarray(arr), "every": arr}[bad]
    with pytest.raises(ConfigError, match="trace_out"):
        Session(trial, trace_every=every, trace_out=arr)


def test_gain_rows_set_between_ticks_are_the_commands():
    """Constant's gain rows are its commands: an action set from outside (a gym step)."""
    c = Constant(value=0.0, dt=1e-3)
    s = Session(_trial(c, batch=2))
    s.G[0] = [25.0, 40.0]
    s.advance(1)
    np.testing.assert_array_equal(s.UC[0], [25.0, 40.0])
    s.G[0] = [30.0, 0.0]
    s.advance(2)
    np.testing.assert_array_equal(s.UC[0], [30.0, 0.0])
    assert s.alive.all()


def _traces(trial, threads):
    got = []
    res = run(trial, time_block=50, trace_every=1, threads=threads,
              trace_sink=lambda k, t, r, tr: got.append((k.copy(), r.copy(), tr.copy())))
    return res, got


def test_prefetched_inputs_equal_inputs_computed_in_turn():
    """With threads, the next block's reference, features and noise are computed on a
    second thread while the current block runs, and the first blocks are short and
    double up to the time block; every number is what the one-thread path computes in
    full blocks (noise streams drawn in the same order)."""
    for batch in (1, 3):
        trial = _trial(batch=batch)
        s = Session(trial, time_block=50)
        assert s._prefetch
        assert not Session(trial, time_block=50, threads=False)._prefetch
        (a, ta), (b, tb) = _traces(trial, True), _traces(trial, False)
        assert [len(k) for k, _, _ in ta] == [6, 12, 24, 48] + [50] * 8 + [10]
        assert [len(k) for k, _, _ in tb] == [50] * 10
        for i in range(3):  # ticks, references, traces
            np.testing.assert_array_equal(np.concatenate([x[i] for x in ta]),
                                          np.concatenate([x[i] for x in tb]))
        for k, v in a.metrics.items():
            np.testing.assert_array_equal(b.metrics[k], v, err_msg=k)


def _child(q):
    trial = _trial(batch=1)
    q.put(run(trial, time_block=50).x_final)


def test_prefetch_works_in_a_forked_child():
    """A child forked after the parent used the prefetch thread gets a pool of its own
    (an inherited pool has no thread and would never run the child's work)."""
    import multiprocessing as mp

    trial = _trial(batch=1)
    want = run(trial, time_block=50).x_final  # the parent's pool now exists
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_child, args=(q,))
    p.start()
    try:
        got = q.get(timeout=60)
    finally:
        p.join(timeout=30)
        if p.is_alive():
            p.kill()
    assert p.exitcode == 0
    np.testing.assert_array_equal(got, want)


def test_padded_batch_widths():
    """Row strides within 128 bytes of a multiple of 4 KiB are widened (4K aliasing)."""
    from nmes.engine.build import padded_batch

    for B, want in ((1, 1), (3, 3), (64, 64), (496, 496), (497, 544), (512, 544), (520, 544),
                    (527, 544), (528, 528), (1000, 1000), (1024, 1056), (1040, 1040),
                    (2000, 2000), (2047, 2080), (2048, 2080), (2100, 2100)):
        assert padded_batch(B) == want, B
        r = (8 * padded_batch(B)) % 4096
        assert B <= 64 or min(r, 4096 - r) >= 128


def test_dummy_columns_change_no_subject(monkeypatch):
    """A batch whose arrays get dummy columns (520 subjects: 544 columns) gives every
    subject the numbers it gets without them: states, metrics, statuses and traces."""
    from nmes.engine import build as engine

    trial = _trial(batch=520)
    padded, plain = [], []
    s = Session(trial, trace_every=5, trace_sink=lambda k, t, r, tr: padded.append(tr.copy()))
    assert s._Bp == 544 and s.X.shape == (4, 520) and s.G.shape[1] == 520
    a = s.advance().result()
    monkeypatch.setattr(engine, "padded_batch", lambda B: B)
    b = run(trial, trace_every=5, trace_sink=lambda k, t, r, tr: plain.append(tr.copy()))
    np.testing.assert_array_equal(a.x_final, b.x_final)
    np.testing.assert_array_equal(a.end_index, b.end_index)
    assert a.status == b.status
    for k, v in b.metrics.items():
        assert v.shape == (520,)
        np.testing.assert_array_equal(a.metrics[k], v, err_msg=k)
    np.testing.assert_array_equal(np.concatenate(padded), np.concatenate(plain))
