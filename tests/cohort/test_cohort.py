"""Cohort studies: chunking, the Dask backend, streamed traces, the CLI and the tuner."""

import json

import numpy as np
import pandas as pd
import pytest

from nmes.cli import main
from nmes.cohort.runner import ChunkTask, run_chunk
from nmes.cohort.study import run_study

SHORT = ["sim.duration_s=1.5"]


def test_chunking_and_same_seed_give_the_same_table():
    _, a = run_study("rise-dual-period", subjects=4, seed=2, overrides=SHORT, chunk=4,
                     progress=False)
    _, b = run_study("rise-dual-period", subjects=4, seed=2, overrides=SHORT, chunk=3,
                     progress=False)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_dask_local_cluster_gives_the_local_table():
    pytest.importorskip("dask.distributed")
    _, local = run_study("rise-dual-period", subjects=4, seed=1, overrides=SHORT, chunk=2,
                         progress=False)
    _, dask = run_study("rise-dual-period", subjects=4, seed=1, overrides=SHORT, chunk=2,
                        progress=False, backend="dask", workers=2)
    for k in local:
        np.testing.assert_array_equal(local[k], dask[k])


def test_a_server_that_is_not_a_dask_scheduler_is_one_line(tmp_path, capsys):
    """Its reply, read as a dask frame length, asked for exabytes: the command said "out of
    memory" and blamed the cohort's memory estimate."""
    pytest.importorskip("dask.distributed")
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    port = srv.getsockname()[1]

    def answer():
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" * 4)
            conn.close()

    threading.Thread(target=answer, daemon=True).start()
    try:
        code = main(["cohort", "rise-dual-period", "--subjects", "2", "--quiet", "--backend",
                     "dask", "--scheduler", f"tcp://127.0.0.1:{port}", "--out",
                     str(tmp_path / "o"), *[x for o in SHORT for x in ("--set", o)]])
    finally:
        srv.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--scheduler" in err[0], err
    assert "out of memory" not in err[0] and not (tmp_path / "o").exists()


def test_streamed_traces_read_back_equal_the_in_memory_ones(tmp_path):
    out = tmp_path / "study"
    summary, table = run_study("rise-dual-period", subjects=3, seed=0, overrides=SHORT,
                               chunk=2, traces_every_ms=5, out=out, progress=False)
    disk = pd.read_parquet(out / "traces.parquet").sort_values(["subject", "leg", "time_s"])
    mem = []
    for first, n in ((0, 2), (2, 1)):
        r = run_chunk(ChunkTask(scenario="rise-dual-period", overrides=tuple(SHORT), first=first,
                                n=n, trace_every=5))
        mem.append(pd.DataFrame(r["traces"]))
    mem = pd.concat(mem).sort_values(["subject", "leg", "time_s"])
    pd.testing.assert_frame_equal(disk.reset_index(drop=True), mem.reset_index(drop=True))
    cohort = pd.read_parquet(out / "cohort.parquet")
    assert len(cohort) == 6 and set(cohort["leg"]) == {"left", "right"}
    s = json.loads((out / "summary.json").read_text())
    assert s["legs"] == 6 and s["subject_seconds_per_s"] > 0
    assert set(s["metrics"]["rms_error_deg"]) == {"mean", "std", "n"}


def test_cli_cohort_and_bad_input(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["cohort", "rise-dual-period", "--subjects", "2", "--set", "sim.duration_s=1",
                 "--out", str(out), "--quiet"]) == 0
    assert (out / "summary.json").exists()
    assert main(["cohort", "rise-dual-period", "--subjects", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0]
    assert main(["cohort", "rise-dual-period", "--subjects", "2", "--traces", "0.3",
                 "--out", str(tmp_path / "d"), "--quiet"]) == 2


def test_tune_runs_and_reports_a_held_out_comparison(capsys):
    assert main(["tune", "rise-dual-period", "--param", "controller.ks=5:20",
                 "--subjects", "2", "--set", "sim.duration_s=1", "--maxiter", "1",
                 "--popsize", "2", "--constraint", "max(max_input)<=90", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "held-out cohort" in out and "ks: 6 ->" in out
    assert main(["tune", "rise-dual-period", "--param", "controller.nope=1:2",
                 "--subjects", "2"]) == 2
