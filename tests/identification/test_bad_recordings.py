"""Bad recordings and options: one line naming the problem, exit 2, nothing written."""

import numpy as np
import pytest

from nmes.cli import main as _main


def main(argv):
    """The CLI's exit status (argparse's usage errors leave through SystemExit(2))."""
    try:
        return _main(argv)
    except SystemExit as exc:
        return exc.code


def _csv(path, n=3000, dt=0.001, **edit):
    t = np.arange(n) * dt
    cols = {"time_s": t, "angle_deg": 4.0 + 10.0 * np.sin(t), "amplitude_v": 10.0 + 10 * (t > 1),
            "frequency_hz": np.full(n, 30.0), "pulse_width_us": np.full(n, 100.0)}
    for k, v in edit.items():
        if v is None:
            cols.pop(k)
        else:
            cols[k] = v(cols[k]) if callable(v) else v
    import pandas as pd

    pd.DataFrame(cols).to_csv(path, index=False)
    return str(path)


def _nan_at(i):
    def f(a):
        a = a.copy()
        a[i] = np.nan
        return a
    return f


def _swap(a):
    a = a.copy()
    a[100], a[101] = a[101], a[100]
    return a


CASES = [
    ("missing", dict(amplitude_v=None), "missing column(s) amplitude_v"),
    ("nonmono", dict(time_s=_swap), "time_s must increase strictly"),
    ("nan", dict(angle_deg=_nan_at(50)), "column angle_deg has a missing or non-finite value"),
    ("short", dict(n=150), "too short to fit"),
    # the recording format's value rules, shared with nmes import (nmes.interop.recording)
    ("negative", dict(amplitude_v=lambda a: -a), "column amplitude_v must be in [0, 1000] V"),
    ("width", dict(pulse_width_us=lambda a: -a), "column pulse_width_us must be in"),
    ("radians", dict(angle_deg=lambda a: a * 57.3), "is the angle's unit right?"),
]


@pytest.mark.parametrize("name,edit,msg", CASES, ids=[c[0] for c in CASES])
def test_bad_csv(tmp_path, capsys, name, edit, msg):
    n = edit.pop("n", 3000)
    p = _csv(tmp_path / f"{name}.csv", n=n, **edit)
    out = tmp_path / "out"
    code = main(["fit", p, "--params", "k1", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and msg in err and "Traceback" not in err
    assert not out.exists()


def test_no_excitation(tmp_path, capsys):
    const = _csv(tmp_path / "const.csv", amplitude_v=np.full(3000, 20.0))
    code = main(["fit", const, "--params", "V_min,F_max", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "no excitation" in err and "V_min" in err
    steps = _csv(tmp_path / "steps.csv")
    code = main(["fit", steps, "--model", "knee-fatigue", "--params", "T_f",
                 "--out", str(tmp_path / "o2")])
    err = capsys.readouterr().err
    assert code == 2 and "no sustained stimulation" in err
    still = _csv(tmp_path / "still.csv", angle_deg=np.full(3000, 4.0))
    code = main(["fit", still, "--params", "k1", "--out", str(tmp_path / "o3")])
    assert code == 2 and "no excitation" in capsys.readouterr().err


def test_bad_options(tmp_path, capsys):
    p = _csv(tmp_path / "ok.csv")
    for argv, msg in (
        (["--params", "k9"], "unknown parameter 'k9'"),
        (["--params", "T_f", "--model", "knee-static"], "T_f needs --model knee-fatigue"),
        (["--model", "hip"], "unknown model 'hip'"),
        (["--set", "controller.ks=3"], "fit takes known plant values"),
        (["--holdout", "0.95"], "must be in [0, 0.9)"),
        (["--refine", "5"], "--refine: at most --starts (4); got 5"),
    ):
        code = main(["fit", p, "--out", str(tmp_path / "x"), *argv])
        err = capsys.readouterr().err
        assert code == 2 and msg in err, (argv, err)
    code = main(["fit", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "x")])
    assert code == 2 and "recording not found" in capsys.readouterr().err
