"""nmes import: lab CSV and C3D recordings into the recording format nmes fit reads."""

import json

import numpy as np
import pandas as pd
import pytest

from nmes.cli import main
from nmes.interop.imports import Mapping, from_csv
from nmes.interop.recording import COLUMNS, LabRecording, read_recording, write_recording
from nmes.units import RAD_PER_DEG


def _lab_csv(path, n=500, dt=0.01):
    t = 12.0 + np.arange(n) * dt  # a lab clock that does not start at 0
    flex = 60.0 + 20.0 * np.sin(2 * np.pi * t / 4)  # knee flexion, deg
    pd.DataFrame({"Time": t, "KneeFlexion": flex * RAD_PER_DEG,
                  "StimCurrent": 0.5 * np.abs(np.sin(t)), "Hz": 35.0}).to_csv(path, index=False)
    return t, flex


def test_recording_write_read_round_trip(tmp_path):
    n = 300
    rec = LabRecording(time_s=np.arange(n) * 1e-3, angle_deg=np.linspace(4, 50, n),
                       amplitude_v=np.linspace(0, 60, n), frequency_hz=np.full(n, 30.0),
                       pulse_width_us=np.full(n, 100.0))
    write_recording(rec, tmp_path / "r.csv")
    assert pd.read_csv(tmp_path / "r.csv").columns.tolist() == list(COLUMNS)
    back = read_recording(tmp_path / "r.csv")
    for c in COLUMNS:  # written with 9 significant digits: half a unit of the 9th is 5e-9
        np.testing.assert_allclose(getattr(back, c), getattr(rec, c), rtol=5e-9)


def test_lab_csv_with_flexion_in_radians(tmp_path):
    t, flex = _lab_csv(tmp_path / "lab.csv")
    out = tmp_path / "rec"
    assert main(["import", str(tmp_path / "lab.csv"), "--out", str(out), "--time", "Time",
                 "--angle", "KneeFlexion", "--angle-unit", "rad", "--angle-convention",
                 "flexion", "--amplitude", "StimCurrent", "--amplitude-scale", "100",
                 "--frequency", "Hz", "--pulse-width", "250"]) == 0
    rec = read_recording(out / "recording.csv")
    np.testing.assert_allclose(rec.time_s, t - t[0], atol=1e-9)
    np.testing.assert_allclose(rec.angle_deg, 90.0 - flex, atol=1e-6)  # shank from vertical
    np.testing.assert_allclose(rec.amplitude_v, 50.0 * np.abs(np.sin(t)), atol=1e-6)
    assert np.all(rec.frequency_hz == 35.0) and np.all(rec.pulse_width_us == 250.0)
    meta = json.loads((out / "recording.json").read_text())
    assert meta["mapping"]["angle_convention"] == "flexion" and meta["provenance"]["command"]


@pytest.mark.parametrize("change, flag", [
    (lambda df: df.drop(columns=["StimCurrent"]), "--amplitude"),
    (lambda df: df.assign(Time=df["Time"][::-1].to_numpy()), "time_s must increase"),
    (lambda df: df.assign(KneeFlexion=df["KneeFlexion"].where(df.index != 7)),
     "column angle_deg has a missing or non-finite value at data row 8"),
    # values no stimulator or knee gives: a wrong column, unit or scale
    (lambda df: df.assign(StimCurrent=-df["StimCurrent"]), "column amplitude_v must be in"),
    (lambda df: df.assign(Hz=-35.0), "column frequency_hz must be in [0, 10000] Hz"),
    (lambda df: df.assign(KneeFlexion=df["KneeFlexion"] * 1e3),
     "is the angle's unit right?"),
])
def test_bad_lab_files_get_one_line_and_exit_2(tmp_path, capsys, change, flag):
    _lab_csv(tmp_path / "lab.csv")
    change(pd.read_csv(tmp_path / "lab.csv")).to_csv(tmp_path / "bad.csv", index=False)
    out = tmp_path / "rec"
    assert main(["import", str(tmp_path / "bad.csv"), "--out", str(out), "--time", "Time",
                 "--angle", "KneeFlexion", "--amplitude", "StimCurrent", "--frequency", "Hz",
                 "--pulse-width", "250"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and flag in err
    assert not out.exists()


def test_mapping_is_validated():
    with pytest.raises(Exception, match="--angle-unit"):
        Mapping(angle_unit="grad")
    with pytest.raises(Exception, match="--amplitude-scale"):
        Mapping(amplitude_scale=-1.0)


def test_from_csv_with_default_columns_is_the_recording_itself(tmp_path):
    n = 250
    rec = LabRecording(time_s=np.arange(n) * 0.002, angle_deg=np.linspace(4, 40, n),
                       amplitude_v=np.linspace(10, 40, n), frequency_hz=np.full(n, 25.0),
                       pulse_width_us=np.full(n, 150.0))
    write_recording(rec, tmp_path / "r.csv")
    again = from_csv(tmp_path / "r.csv", Mapping())
    np.testing.assert_allclose(again.angle_deg, rec.angle_deg, rtol=5e-9)


def test_c3d_point_angle_and_analog_stimulation(tmp_path):
    ezc3d = pytest.importorskip("ezc3d")
    c = ezc3d.c3d()
    n, rate, a_rate = 300, 100.0, 1000.0
    c["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c["parameters"]["POINT"]["LABELS"]["value"] = ("RKneeAngles", "RANK")
    pts = np.zeros((4, 2, n))
    tt = np.arange(n) / rate
    pts[0, 0] = 50.0 + 30.0 * np.sin(2 * np.pi * tt / 3)  # flexion, deg (x component)
    pts[3] = 1.0
    c["data"]["points"] = pts
    c["parameters"]["ANALOG"]["RATE"]["value"] = [a_rate]
    c["parameters"]["ANALOG"]["LABELS"]["value"] = ("Stim_V",)
    ta = np.arange(n * 10) / a_rate
    c["data"]["analogs"] = (20.0 + 10.0 * ta).reshape(1, 1, -1)
    c.write(str(tmp_path / "trial.c3d"))
    out = tmp_path / "rec"
    assert main(["import", str(tmp_path / "trial.c3d"), "--out", str(out), "--angle",
                 "RKneeAngles:x", "--angle-convention", "flexion", "--amplitude", "Stim_V",
                 "--frequency", "30", "--pulse-width", "100"]) == 0
    rec = read_recording(out / "recording.csv")
    assert rec.time_s.size == n and rec.dt == pytest.approx(0.01)
    np.testing.assert_allclose(rec.angle_deg, 90.0 - pts[0, 0], atol=1e-4)
    np.testing.assert_allclose(rec.amplitude_v, 20.0 + 10.0 * tt, atol=1e-4)


def test_c3d_unknown_channel_is_named(tmp_path, capsys):
    ezc3d = pytest.importorskip("ezc3d")
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100]
    c["parameters"]["POINT"]["LABELS"]["value"] = ("LKneeAngles",)
    p = np.ones((4, 1, 50))
    c["data"]["points"] = p
    c.write(str(tmp_path / "t.c3d"))
    assert main(["import", str(tmp_path / "t.c3d"), "--out", str(tmp_path / "o"),
                 "--angle", "RKneeAngles", "--amplitude", "Stim", "--frequency", "30",
                 "--pulse-width", "100"]) == 2
    err = capsys.readouterr().err
    assert "RKneeAngles" in err and "LKneeAngles" in err


@pytest.mark.parametrize("argv, says", [
    (["--frequency", "-5"], "--frequency: a constant must be in [0, 10000] Hz (got -5)"),
    (["--frequency", "1e308"], "--frequency: a constant must be in"),
    (["--pulse-width", "-1"], "--pulse-width: a constant must be in [0, 1e+06] us (got -1)"),
    (["--amplitude-scale", "1e300"], "column amplitude_v must be in [0, 1000] V"),
    (["--format", "c3d", "--time", "Time"], "--time: is only used with a CSV"),
])
def test_out_of_range_values_and_unused_options_are_refused(tmp_path, capsys, argv, says):
    _lab_csv(tmp_path / "lab.csv")
    out = tmp_path / "rec"
    opts = {"--time": "Time", "--angle": "KneeFlexion", "--angle-unit": "rad",
            "--angle-convention": "flexion", "--amplitude": "StimCurrent", "--frequency": "Hz",
            "--pulse-width": "250"}
    opts.update(dict(zip(argv[::2], argv[1::2])))
    if "--format" in opts:
        opts.pop("--time")
    assert main(["import", str(tmp_path / "lab.csv"), "--out", str(out),
                 *[x for kv in opts.items() for x in kv], *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and says in err, err
    assert not out.exists()
