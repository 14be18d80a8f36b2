"""`nmes cohort` and a tiny `nmes tune` on every built-in scenario: the knee, the
two-link robot and the state-delayed plant each have a population."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from nmes.cli import main
from nmes.experiments.registry import get_scenario, list_scenarios
from nmes.plants.two_link import TwoLinkParams
from nmes.population.plants import PLANT_643, ROBOT, generate_members

NAMES = [s["name"] for s in list_scenarios()]


def _tuned_gain(name: str) -> tuple[str, float]:
    """The first number among the controller's settings (element 0 of a per-joint gain)."""
    c = get_scenario(name).controller
    for k in type(c).model_fields:
        v = getattr(c, k)
        if k in ("kind", "bias", "dt") or isinstance(v, bool):
            continue
        if isinstance(v, int | float) and v != 0:
            return k, float(v)
        if isinstance(v, list) and v and isinstance(v[0], int | float):
            return f"{k}[0]", float(v[0])
    return "value", 0.0


@pytest.mark.parametrize("name", NAMES)
def test_cohort_of_20_and_a_tiny_tune_run(name, tmp_path, capsys):
    out = tmp_path / "c"
    code = main(["cohort", name, "--subjects", "20", "--out", str(out), "--quiet"])
    assert code in (0, 3), capsys.readouterr().err  # 3: some member's trial aborted
    s = json.loads((out / "summary.json").read_text())
    table = pd.read_parquet(out / "cohort.parquet")
    two_legs = get_scenario(name).plant.kind == "knee"
    assert s["subjects"] == 20 and s["members"] == (40 if two_legs else 20) == len(table)
    assert s["completed"] > 0, s  # a population where every trial fails says nothing
    assert (code == 0) == (s["aborted"] == 0)
    # members differ: the population varies the plant
    varied = [c for c in table.columns if c.startswith(("F_max", "p1", "a_f"))]
    assert varied and table[varied[0]].std() > 0
    capsys.readouterr()

    gain, v = _tuned_gain(name)
    lo, hi = (0.9 * v, 1.1 * v) if v > 0 else (0.0, 1.0)
    objective = "rms_error_deg_j1" if get_scenario(name).plant.kind == "two_link" else \
        "rms_error_deg"
    code = main(["tune", name, "--param", f"controller.{gain}={lo:g}:{hi:g}", "--subjects", "2",
                 "--holdout", "2", "--popsize", "2", "--maxiter", "1", "--objective", objective,
                 "--set", "sim.duration_s=1", "--out", str(tmp_path / "t"), "--quiet"])
    assert code == 0, capsys.readouterr().err
    r = json.loads((tmp_path / "t" / "tune.json").read_text())
    assert lo <= r["best_gains"][gain] <= hi
    assert np.isfinite(r["holdout"]["metrics"][objective]["defaults"])


def test_members_replay_alone_and_follow_their_table():
    nominal = TwoLinkParams()
    a = generate_members(300, seed=4, nominal=nominal, table=ROBOT)
    one = generate_members(1, seed=4, first=17, nominal=nominal, table=ROBOT)
    for k in ROBOT:
        assert a.params[k][17] == one.params[k][0]
    # lognormal CV 10 % around p1: the median near nominal, the CV near 10 %
    p1 = a.params["p1"]
    assert abs(np.median(p1) / nominal.p1 - 1) < 0.03
    assert 0.08 < np.std(np.log(p1)) < 0.12
    from nmes.plants.delayed import Example643

    d = generate_members(300, seed=1, nominal=Example643(), table=PLANT_643)
    assert np.all(d.params["b"] > 0)
    assert abs(np.mean(d.params["a_f"]) - 0.5) < 0.03


def test_multi_joint_objective_must_name_a_joint(capsys):
    code = main(["tune", "robot-pd-comp-100ms", "--param", "controller.k_b[0]=30:50",
                 "--subjects", "2", "--popsize", "2", "--maxiter", "1", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "rms_error_deg_j1" in err
