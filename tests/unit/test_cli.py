"""The command line: outputs of a run, and one-line errors with exit status 2."""

import json
import subprocess
import sys

import pandas as pd
import pytest

from nmes.cli import main


def _run(args):
    return subprocess.run([sys.executable, "-m", "nmes.cli", *args], capture_output=True,
                          text=True, timeout=120)


def test_list_names_every_builtin_scenario_with_what_it_mirrors(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "rise-dual-period" in out and "Table 3-2" in out
    assert "rise-steps-load" in out and "Fig. 3-6" in out


def test_run_writes_the_four_outputs(tmp_path, capsys):
    out = tmp_path / "r"
    code = main(["run", "rise-dual-period", "--set", "sim.duration_s=6", "--seed", "3",
                 "--out", str(out), "--quiet"])
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "figure.png", "manifest.json", "metrics.json", "timeseries.parquet"]
    m = json.loads((out / "metrics.json").read_text())
    for key in ("scenario", "seed", "status", "duration_s", "rms_error_deg",
                "max_steady_state_error_deg", "rms_input", "max_steady_state_input",
                "input_unit"):
        assert key in m
    assert m["seed"] == 3 and m["status"] == "completed" and m["input_unit"] == "V"
    assert m["duration_s"] == pytest.approx(6.0)
    ts = pd.read_parquet(out / "timeseries.parquet")
    assert {"time_s", "q_des_deg", "q_deg", "error_deg", "u_cmd_V", "u_applied_V"} <= set(ts)
    assert len(ts) == 6000
    man = json.loads((out / "manifest.json").read_text())
    assert man["scenario"]["sim"]["duration_s"] == 6.0
    assert man["versions"]["numpy"]
    assert "RMS error" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, field",
    [
        (["run", "no-such-scenario"], "unknown scenario"),
        (["run", "rise-dual-period", "--set", "controller.kss=3"], "controller.kss"),
        (["run", "rise-dual-period", "--set", "controller.ks=fast"], "controller.ks"),
        (["run", "rise-dual-period", "--set", "plant.I_com=-0.1"], "plant.I_com"),
        (["run", "rise-dual-period", "--set", "plant.m=inf"], "plant.m"),
        (["run", "rise-dual-period", "--set", "sim.dt_s=0"], "sim.dt_s"),
        (["run", "rise-dual-period", "--set", "sim.integration_step_s=0.0003"],
         "integer multiple"),
        (["run", "rise-dual-period", "--set", "reference.kind=zigzag"], "reference.kind"),
        (["run", "rise-dual-period", "--seed", "-1"], "--seed"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, field, tmp_path):
    r = _run([*args, "--out", str(tmp_path / "x")] if args[0] == "run" else args)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert field in lines[0]
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "x").exists()


def test_unwritable_or_nonempty_output_directory(tmp_path):
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("data")
    r = _run(["run", "rise-dual-period", "--out", str(full)])
    assert r.returncode == 2 and "--out" in r.stderr
    assert (full / "keep.txt").read_text() == "data"
    blocker = tmp_path / "file"
    blocker.write_text("")
    r = _run(["run", "rise-dual-period", "--out", str(blocker / "sub")])
    assert r.returncode == 2 and "--out" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_interrupted_run_leaves_nothing_that_looks_complete(tmp_path, monkeypatch):
    from nmes.report.figure_worker import FigureProcess

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(FigureProcess, "wait", boom)  # Ctrl-C while the figure is drawn
    out = tmp_path / "r"
    code = main(["run", "rise-dual-period", "--set", "sim.duration_s=1", "--out", str(out),
                 "--quiet"])
    assert code == 130
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []  # the partial directory was removed
