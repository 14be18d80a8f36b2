"""The run figure drawn by its own process: the same figure, failures in one line, and
no process left behind."""

import errno
import os
import subprocess
import sys
import time

import pytest
from test_figures_readable import fake_result

from nmes.report.figure_worker import FigureProcess
from nmes.report.figures import trial_figure


def test_the_drawing_process_draws_the_figure_of_the_one_source(tmp_path):
    res = fake_result(1, 1)
    with FigureProcess() as fp:
        fp.submit(res, tmp_path / "a.png", settle_s=4.0, title="t")
        fp.wait()
    assert fp.proc.returncode == 0
    trial_figure(res, tmp_path / "b.png", settle_s=4.0, title="t")
    a, b = (tmp_path / "a.png").read_bytes(), (tmp_path / "b.png").read_bytes()
    assert len(a) > 10_000 and a == b  # the same pixels as drawing it in this process


def test_given_metrics_draw_the_figure_the_computed_ones_do(tmp_path):
    # nmes run hands the drawing process its metrics row, so that it needs no numba
    from nmes.analysis.metrics import compute_metrics

    res = fake_result(2, 2)
    row = {}
    for j in range(2):
        m = compute_metrics(res.t, res.q_des[:, 0, j], res.q[0, :, j], res.u_cmd[0, :, j],
                            settle_s=4.0)
        row.update({f"{k}_j{j + 1}": v for k, v in m.items()})
    trial_figure(res, tmp_path / "a.png", settle_s=4.0, title="t", metrics=row)
    trial_figure(res, tmp_path / "b.png", settle_s=4.0, title="t")
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()


def test_the_drawing_process_does_not_import_numba():
    # numba's import (about 0.4 s, and a compiled law's load) is the command's, not the
    # drawing process's: it imports matplotlib meanwhile (nmes run's wall time)
    code = ("import sys\n"
            "from nmes.report import figure_worker, figures\n"
            "figures._plt(); figure_worker._warm_up(figures)\n"
            "print('numba' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def test_a_failed_drawing_is_one_line_naming_the_cause(tmp_path):
    res = fake_result(1, 1)
    res.q = res.q[:, :10]  # fewer samples than times: matplotlib refuses to plot it
    with FigureProcess() as fp:
        fp.submit(res, tmp_path / "f.png", settle_s=4.0)
        with pytest.raises(RuntimeError, match=r"the figure process failed: .*Error") as exc:
            fp.wait()
    assert "\n" not in str(exc.value)


def test_a_file_it_cannot_write_is_an_oserror_naming_it(tmp_path):
    # as a figure drawn in this process would raise, so that the command says "cannot
    # write or read PATH: REASON" (a full disk was an internal error)
    path = tmp_path / "missing" / "f.png"
    with FigureProcess() as fp:
        fp.submit(fake_result(1, 1), path, settle_s=4.0)
        with pytest.raises(OSError) as exc:
            fp.wait()
    assert exc.value.errno == errno.ENOENT and exc.value.filename == str(path)
    assert exc.value.strerror == os.strerror(errno.ENOENT)


def test_closed_before_a_job_it_is_gone_at_once():
    fp = FigureProcess()
    t0 = time.monotonic()
    fp.close()
    assert fp.proc.poll() is not None and time.monotonic() - t0 < 5.0


def test_without_a_job_it_leaves_quietly_at_end_of_input():
    fp = FigureProcess()
    _, err = fp.proc.communicate(timeout=60)  # closes its input
    assert fp.proc.returncode == 0 and err == b""


def test_its_command_gone_it_ends_at_once_even_while_it_starts(tmp_path):
    # a stop while the command was starting it (before it could be killed) left it running
    # until its warm-up was over: it reads its input from its start, and ends on its end.
    # Here pyplot's import would take 600 s (a stand-in matplotlib that sleeps).
    fake = tmp_path / "matplotlib"
    fake.mkdir()
    (fake / "__init__.py").write_text("import time\ntime.sleep(600)\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    p = subprocess.Popen([sys.executable, "-m", "nmes.report.figure_worker"],
                         stdin=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    try:
        time.sleep(1.0)  # it is in the import
        assert p.poll() is None
        p.stdin.close()  # what the command's end does to its input
        p.wait(timeout=120)
    finally:
        p.kill()
    assert p.returncode == 0 and p.stderr.read() == b""
