"""nmes export: OpenSim .mot/.sto, BIDS-motion and CSV from a simulated and an emulated
(hardware path) run; round trips, format checks, OpenSim's own reader where installed."""

import json
import os
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from nmes.cli import main
from nmes.interop.bids import read_bids_motion
from nmes.interop.opensim import read_storage, shank_angle_deg
from nmes.interop.runs import load_run


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "run"
    assert main(["run", "rise-dual-period", "--set", "sim.duration_s=3", "--set",
                 "sim.settle_s=2", "--seed", "2", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def hw_run(tmp_path_factory):
    """An emulated trial stopped by the supervisor: a NaN command at 0.5 s."""
    out = tmp_path_factory.mktemp("hw") / "run"
    code = main(["hw", "run", "rise-dual-period", "--device", "emulator", "--duration", "1.5",
                 "--inject", "controller-nan@0.5", "--out", str(out)])
    assert code == 3
    return out


def _export(run, fmt, tmp_path, *extra):
    out = tmp_path / fmt
    assert main(["export", str(run), "--format", fmt, "--out", str(out), *extra]) == 0
    assert json.loads((out / "export.json").read_text())["format"] == fmt
    return out


def test_mot_round_trip_and_header(sim_run, tmp_path):
    run = load_run(sim_run)
    out = _export(sim_run, "opensim", tmp_path)
    head, cols = read_storage(out / "rise-dual-period.mot")
    assert head["name"].startswith("rise-dual-period")
    assert head["version"] == "1" and head["inDegrees"] == "yes"
    assert int(head["nRows"]) == run.t.size == 3000
    assert int(head["nColumns"]) == 2 and list(cols) == ["time", "knee_angle_r"]
    np.testing.assert_allclose(cols["time"], run.t, atol=1e-9)
    np.testing.assert_allclose(shank_angle_deg(cols["knee_angle_r"]), run.q_deg, atol=1e-6)
    # the leg hangs near the vertical at rest: about 86 deg of flexion
    assert 80 < cols["knee_angle_r"][0] < 90


def test_flexion_negative_flips_the_coordinate(sim_run, tmp_path):
    out = _export(sim_run, "opensim", tmp_path, "--flexion-negative", "--coordinate", "knee")
    _, cols = read_storage(out / "rise-dual-period.mot")
    np.testing.assert_allclose(shank_angle_deg(cols["knee"], -1), load_run(sim_run).q_deg,
                               atol=1e-6)


def test_sto_holds_stimulation_and_torques_that_balance_the_motion(sim_run, tmp_path):
    out = _export(sim_run, "opensim", tmp_path)
    head, cols = read_storage(out / "rise-dual-period.sto")
    assert head["inDegrees"] == "no"
    for c in ("stim_cmd_V", "stim_applied_V", "stim_frequency_Hz", "stim_pulse_width_us",
              "q_des_deg", "q_meas_deg", "muscle_torque_Nm", "passive_moment_Nm"):
        assert c in cols
    ts = pd.read_parquet(sim_run / "timeseries.parquet")
    np.testing.assert_allclose(cols["stim_applied_V"], ts["u_applied_V"], atol=1e-6)
    assert np.all(cols["stim_frequency_Hz"] == 30.0)
    # (2-1) without disturbance: J q'' = tau + M_passive, the input held over each step.
    # Forward differences of the recorded velocity against the exported torques at the
    # step's start (measured: 0.3 % relative RMS; a wrong delay shift gave 75 %).
    from nmes.experiments.registry import build, get_scenario

    J = float(build(get_scenario("rise-dual-period"), seed=2).plant.params.inertia(0.0))
    dq = ts["x_dq_rad_s"].to_numpy()
    lhs = J * np.diff(dq) / 1e-3
    rhs = (cols["muscle_torque_Nm"] + cols["passive_moment_Nm"])[:-1]
    assert np.abs(cols["muscle_torque_Nm"]).max() > 5.0  # the muscle did work
    resid = np.sqrt(np.mean((lhs - rhs) ** 2)) / np.sqrt(np.mean(rhs ** 2))
    assert resid < 0.01, resid


def test_opensim_reads_the_files(sim_run, hw_run, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # OpenSim writes opensim.log into the working folder
    osim = pytest.importorskip("opensim")
    for run, n in ((sim_run, 3000), (hw_run, None)):
        out = _export(run, "opensim", tmp_path / run.parent.name)
        mot = osim.TimeSeriesTable(str(out / "rise-dual-period.mot"))
        assert list(mot.getColumnLabels()) == ["knee_angle_r"]
        assert mot.getTableMetaDataAsString("inDegrees") == "yes"
        rows = mot.getNumRows()
        assert rows == (n or load_run(run).t.size)
        _, cols = read_storage(out / "rise-dual-period.mot")
        col = mot.getDependentColumn("knee_angle_r")
        assert col[rows - 1] == pytest.approx(cols["knee_angle_r"][-1], abs=1e-6)
        assert osim.Storage(str(out / "rise-dual-period.mot")).isInDegrees()
        sto = osim.TimeSeriesTable(str(out / "rise-dual-period.sto"))
        assert "stim_applied_V" in sto.getColumnLabels() or \
            "stim_applied_mA" in sto.getColumnLabels()


def test_bids_layout_and_round_trip(sim_run, tmp_path):
    run = load_run(sim_run)
    out = _export(sim_run, "bids", tmp_path, "--subject", "P-07")
    desc = json.loads((out / "dataset_description.json").read_text())
    assert desc["BIDSVersion"] and desc["Name"]
    d = out / "sub-P07" / "motion"
    stem = "sub-P07_task-risedualperiod_tracksys-nmessim"
    chans, data, side = read_bids_motion(d / f"{stem}_motion.tsv")
    assert (d / f"{stem}_motion.tsv").read_text().split("\n", 1)[0][0].isdigit()  # no header
    assert [c["name"] for c in chans][:5] == ["knee_angle", "knee_angle_measured",
                                               "knee_angle_desired", "stim_command",
                                               "stim_applied"]
    assert {c["units"] for c in chans} == {"deg", "V", "N.m"}
    assert all(c["type"] in ("JNTANG", "MISC") for c in chans)
    assert data.shape == (3000, len(chans))
    np.testing.assert_allclose(data[:, 0], run.q_deg, atol=1e-6)
    np.testing.assert_allclose(data[:, 4], run.u_applied, atol=1e-6)
    assert side["SamplingFrequency"] == 1000.0 and side["TaskName"] == "risedualperiod"
    assert side["RecordingDuration"] == pytest.approx(2.999)
    assert side["MotionChannelCount"] == len(chans)
    assert side["JNTANGChannelCount"] == 3
    assert "30 Hz, 100 us pulses" in chans[4]["description"]
    ev = pd.read_csv(d / "sub-P07_task-risedualperiod_events.tsv", sep="\t")
    assert list(ev.columns[:3]) == ["onset", "duration", "trial_type"]
    assert ev["value"].tolist() == ["completed"]


def test_bids_events_hold_the_supervisor_fault(hw_run, tmp_path):
    out = _export(hw_run, "bids", tmp_path)
    d = out / "sub-01" / "motion"
    ev = pd.read_csv(d / "sub-01_task-risedualperiod_events.tsv", sep="\t")
    faults = ev[ev["trial_type"] == "fault"]
    assert len(faults) >= 1
    assert 0.45 < faults["onset"].iloc[0] < 0.7  # injected at 0.5 s of the trial
    assert "running->fault" in ev["value"].tolist() or \
        any(v.startswith("running->") for v in ev["value"].astype(str))
    assert ev["trial_type"].iloc[-1] == "end" and ev["value"].iloc[-1] != "completed"
    chans, data, side = read_bids_motion(d / "sub-01_task-risedualperiod_tracksys-nmeshw_"
                                         "motion.tsv")
    assert chans[4]["units"] == "mA"
    assert data.shape[1] == 5  # no torques from a device


def test_csv_export_round_trips_through_import(sim_run, tmp_path):
    run = load_run(sim_run)
    out = _export(sim_run, "csv", tmp_path)
    frame = pd.read_csv(out / "rise-dual-period.csv")
    np.testing.assert_allclose(frame["q_deg"], run.q_deg, atol=1e-6)
    rec_dir = tmp_path / "rec"
    assert main(["import", str(out / "rise-dual-period.csv"), "--out", str(rec_dir),
                 "--angle", "q_meas_deg", "--amplitude", "stim_applied_V"]) == 0
    from nmes.interop.recording import read_recording

    rec = read_recording(rec_dir / "recording.csv")
    np.testing.assert_allclose(rec.time_s, run.t, atol=1e-9)
    np.testing.assert_allclose(rec.angle_deg, run.q_meas_deg, atol=1e-6)
    np.testing.assert_allclose(rec.amplitude_v, run.u_applied, atol=1e-6)
    assert np.all(rec.frequency_hz == 30.0) and np.all(rec.pulse_width_us == 100.0)


@pytest.mark.parametrize("what", ["not-a-run", "missing"])
def test_export_of_something_that_is_not_a_run_is_refused(tmp_path, capsys, what):
    src = tmp_path / what
    if what == "not-a-run":
        src.mkdir()
        (src / "x.txt").write_text("x")
    out = tmp_path / "out"
    assert main(["export", str(src), "--format", "bids", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "RUN_DIR" in err
    assert not out.exists()


def test_export_refuses_a_full_out_folder(sim_run, tmp_path, capsys):
    out = tmp_path / "full"
    out.mkdir()
    (out / "keep").write_text("mine")
    assert main(["export", str(sim_run), "--format", "csv", "--out", str(out)]) == 2
    assert "--out" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["keep"]


@pytest.mark.parametrize("fmt, extra, says", [
    ("bids", ["--subject", ""], "--subject: a BIDS label needs letters or digits (got '')"),
    ("bids", ["--subject", "-.-"], "--subject: a BIDS label needs letters or digits"),
    # argparse read --subject=-- as an empty list (an internal error here; --out=-- in
    # nmes run used the default folder without a word)
    ("bids", ["--subject", "--"], "argument --subject: '--' is not a value"),
    ("opensim", ["--coordinate", ""], "--coordinate: an OpenSim column name is printable"),
    ("opensim", ["--coordinate", "knee angle"], "no space (got 'knee angle')"),
    ("csv", ["--subject", "02"], "--subject: is only used with --format bids"),
    ("bids", ["--coordinate", "knee_angle_l"], "--coordinate: is only used with --format"),
    ("csv", ["--flexion-negative"], "--flexion-negative: is only used with --format opensim"),
])
def test_bad_labels_and_unused_options_are_refused(sim_run, tmp_path, capsys, fmt, extra,
                                                   says):
    out = tmp_path / "o"
    argv = ["export", str(sim_run), "--format", fmt, "--out", str(out),
            f"--subject={extra[1]}" if extra[0] == "--subject" else extra[0],
            *extra[2 if extra[0] == "--subject" else 1:]]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and says in err, err
    assert not out.exists()


def test_a_path_like_subject_keeps_only_its_letters_and_digits(sim_run, tmp_path):
    out = _export(sim_run, "bids", tmp_path, "--subject", "../x/07")
    assert [p.name for p in out.glob("sub-*")] == ["sub-x07"]
    assert not (tmp_path / "x").exists()


def test_a_two_joint_run_is_refused_with_its_joint_count(tmp_path, capsys):
    run = tmp_path / "robot"
    assert main(["run", "robot-pd-comp-100ms", "--set", "sim.duration_s=0.3", "--out", str(run),
                 "--quiet"]) in (0, 3)
    assert main(["export", str(run), "--format", "opensim", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "2-joint run" in err and not (tmp_path / "o").exists()


def _damaged(hw_run, tmp_path, kind, key, value, name):
    """A copy of the hardware run whose log has ``key`` of every ``kind`` record set."""
    out = tmp_path / name
    shutil.copytree(hw_run, out)
    lines = []
    for ln in (out / "trial.log.jsonl").read_text().splitlines():
        r = json.loads(ln)
        if r.get("k") == kind:
            r[key] = value
        lines.append(json.dumps(r))
    (out / "trial.log.jsonl").write_text("\n".join(lines) + "\n")
    return out


@pytest.mark.parametrize("kind, key, value, says", [
    ("cmd", "ma", "x", "cmd record whose ma is not a number ('x')"),
    ("sample", "q", [1, 2], "sample record whose q is not a number ([1, 2])"),
    ("state", "t", None, "state record whose t is not a finite number (None)"),
    ("sample", "t", 5.0, "time must increase strictly through the log"),
])
def test_a_damaged_trial_log_is_one_line_for_every_reader(hw_run, tmp_path, capsys, kind, key,
                                                          value, says):
    """A log edited by hand or damaged: internal errors (ValueError, ZeroDivisionError)
    in nmes export, fit and threshold before."""
    run = _damaged(hw_run, tmp_path, kind, key, value, "damaged")
    for argv in (["export", str(run), "--format", "bids", "--out", str(tmp_path / "e")],
                 ["fit", str(run), "--params", "k1", "--out", str(tmp_path / "f")],
                 ["threshold", str(run)]):
        code = main(argv)
        err = capsys.readouterr().err.strip()
        assert code == 2 and err.count("\n") == 0 and says in err, (argv, err)
    assert not (tmp_path / "e").exists() and not (tmp_path / "f").exists()


@pytest.mark.parametrize("name, text, says", [
    ("manifest.json", "{garbage", "manifest.json is not valid JSON"),
    ("manifest.json", '{"scenario": 5}', "scenario is not an object with a name"),
    ("metrics.json", "[1, 2]", "metrics.json is not a JSON object"),
    ("timeseries.parquet", "not parquet", "timeseries.parquet is not a readable Parquet file"),
    ("timeseries.parquet", None, "timeseries.parquet is not a readable Parquet file"),  # cut
])
def test_a_damaged_run_folder_is_one_line_for_export_and_fit(sim_run, tmp_path, capsys, name,
                                                            text, says):
    """Internal errors before (JSONDecodeError, ArrowInvalid, AttributeError); fit named
    the Parquet file for a damaged manifest."""
    run = tmp_path / "damaged"
    shutil.copytree(sim_run, run)
    f = run / name
    if text is None:
        f.write_bytes(f.read_bytes()[:3000])
    else:
        f.write_text(text)
    argvs = [["export", str(run), "--format", "csv", "--out", str(tmp_path / "e")]]
    if name != "metrics.json":  # (fit does not read metrics.json)
        argvs.append(["fit", str(run), "--params", "k1", "--out", str(tmp_path / "f")])
    for argv in argvs:
        code = main(argv)
        err = capsys.readouterr().err.strip()
        assert code == 2 and err.count("\n") == 0 and says in err, (argv, err)
    assert not (tmp_path / "e").exists() and not (tmp_path / "f").exists()


# The legacy validator reads the first row of the headerless *_motion.tsv as a header
# (and so reports "custom columns"); BIDS-motion has no header row. No authors: ours.
ALLOWED_WARNINGS = {"CUSTOM_COLUMN_WITHOUT_DESCRIPTION", "NO_AUTHORS"}


def test_bids_validator_finds_no_error(sim_run, hw_run, tmp_path):
    exe = os.environ.get("NMES_BIDS_VALIDATOR") or shutil.which("bids-validator")
    if not exe:
        pytest.skip("bids-validator (npm) is not installed")
    for run in (sim_run, hw_run):
        out = _export(run, "bids", tmp_path / run.parent.name)
        r = subprocess.run([exe, str(out), "--json"], capture_output=True, text=True,
                           timeout=300, check=False)
        issues = json.loads(r.stdout)["issues"]
        assert issues["errors"] == [], [e["key"] for e in issues["errors"]]
        assert {w["key"] for w in issues["warnings"]} <= ALLOWED_WARNINGS
