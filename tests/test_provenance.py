"""Provenance in every output: metrics.json, manifest.json (nmes run), summary.json (nmes
cohort), reproduction.json, report.html and report.md (nmes reproduce --seed)."""

import json
import re
import shlex
import subprocess
from pathlib import Path

import pytest

import nmes
from nmes.cli import main
from nmes.experiments.studies import get_study
from nmes.experiments.studies.base import Trial
from nmes.experiments.studies.runner import collect_trials, reseed, trial_seeds
from nmes.io.provenance import FIELDS, git_state, invocation, provenance
from nmes.report.md import fmt, sig

ROOT = Path(nmes.__file__).resolve().parents[2]


def _checkout_commit():
    try:
        r = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                           text=True, check=False)
    except OSError:
        return None
    return r.stdout.strip() if r.returncode == 0 and (ROOT / "src" / "nmes").is_dir() else None


def _check(prov: dict, argv: list[str], seeds: dict) -> None:
    assert set(prov) == set(FIELDS)
    assert prov["nmes_version"] == nmes.__version__
    assert prov["git_commit"] == _checkout_commit()  # None for an installed wheel
    if prov["git_commit"] is not None:
        assert re.fullmatch(r"[0-9a-f]{40}", prov["git_commit"])
        assert isinstance(prov["git_dirty"], bool)
    assert shlex.split(prov["command"]) == ["nmes", *argv]
    for k, v in seeds.items():
        assert prov["seeds"][k] == v
    assert prov["platform"]["python"] and prov["platform"]["system"]
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", prov["created_utc"])


def test_run_writes_provenance_in_metrics_and_manifest(tmp_path):
    out = tmp_path / "run"
    argv = ["run", "rise-dual-period", "--set", "sim.duration_s=1", "--seed", "3",
            "--out", str(out), "--quiet"]
    assert main(argv) == 0
    for name in ("metrics.json", "manifest.json"):
        _check(json.loads((out / name).read_text())["provenance"], argv, {"seed": 3})


def test_cohort_summary_has_provenance(tmp_path):
    out = tmp_path / "coh"
    argv = ["cohort", "rise-dual-period", "--subjects", "2", "--set", "sim.duration_s=1",
            "--seed", "7", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    _check(json.loads((out / "summary.json").read_text())["provenance"], argv, {"seed": 7})


def test_reproduce_seed_is_recorded_in_json_html_and_md(tmp_path):
    out = tmp_path / "rep"
    argv = ["reproduce", "table-3-1", "--seed", "5", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    prov = json.loads((out / "reproduction.json").read_text())["provenance"]
    _check(prov, argv, {"seed": 5})
    # the trial seeds recorded are those the trials ran with: the studies' own, mixed
    own = trial_seeds(collect_trials([get_study("table-3-1")]))
    assert set(prov["seeds"]["trials"]) == set(own)
    for key, seeds in own.items():
        for k, v in seeds.items():
            assert prov["seeds"]["trials"][key][k] != v
    # another base seed is another virtual subject: the simulated numbers change
    base = tmp_path / "rep0"
    assert main(["reproduce", "table-3-1", "--out", str(base), "--quiet"]) == 0
    sim = [[r["simulated"] for r in json.loads((d / "reproduction.json").read_text())
            ["studies"][0]["rows"]] for d in (out, base)]
    assert sim[0] != sim[1]
    for name in ("report.html", "report.md"):
        text = (out / name).read_text()
        assert "Provenance" in text
        assert nmes.__version__ in text
        assert "reproduce table-3-1 --seed 5" in text
        assert (prov["git_commit"] or "not run from a git checkout") in text


def test_reseed_zero_is_identity_and_other_bases_are_stable():
    t = Trial("k", "m:f", {"seed": 31, "cohort": {"n_subjects": 1, "seed": 4, "legs": "left"},
                           "cohort_seed": 9, "every": 10})
    assert reseed(t, 0) is t
    a, b = reseed(t, 5), reseed(t, 5)
    assert a == b  # a pure function of (base, seed): the same in every process
    assert a.kwargs["every"] == 10 and a.kwargs["cohort"]["legs"] == "left"
    assert len({a.kwargs["seed"], a.kwargs["cohort"]["seed"], a.kwargs["cohort_seed"], 31, 4,
                9}) == 6
    assert reseed(t, 6).kwargs["seed"] != a.kwargs["seed"]
    assert t.kwargs["cohort"]["seed"] == 4  # the original is not mutated
    unseeded = Trial("k", "m:f", {"every": 20})
    assert reseed(unseeded, 5) == unseeded


def test_command_line_is_the_invocation_not_sys_argv():
    with invocation(["nmes", "run", "a b"]):
        assert provenance(seeds={})["command"] == "nmes run 'a b'"


def test_git_state_matches_the_checkout():
    commit, dirty = git_state()
    assert commit == _checkout_commit()
    assert (dirty is None) == (commit is None)


@pytest.mark.parametrize("v, text", [
    (0.5, "0.500"), (12.0, "12.0"), (1234.5, "1230"), (9.996, "10.0"), (-0.0712, "-0.0712"),
    (99.95, "100"), (1.5e-4, "1.50e-04"), (2.5e6, "2.50e+06"), (0.0, "0.00"),
])
def test_report_numbers_have_three_significant_digits(v, text):
    assert sig(v) == text
    assert fmt(v) == text


def test_report_cells_other_than_floats():
    assert fmt(None) == "-" and fmt(True) == "yes" and fmt(3) == "3" and fmt("n/a") == "n/a"


def test_a_command_line_with_bytes_that_are_not_utf8_is_recorded_as_escapes(tmp_path):
    """A folder named with a byte that is not UTF-8 (os.fsdecode gives a surrogate): the
    Parquet writers took the path as a URI and could not encode it, and report.md could
    not hold the command line; both were internal errors."""
    import os

    from nmes.io.provenance import command_line, invocation

    with invocation(("nmes", "run", "x", "--out", os.fsdecode(b"o\xff"))):
        assert command_line() == "nmes run x --out 'o\\xff'"
    out = os.fsdecode(os.fsencode(str(tmp_path)) + b"/o\xff")
    short = ["--set", "sim.duration_s=0.2", "--set", "sim.settle_s=0.1", "--quiet"]
    assert main(["run", "rise-dual-period", *short, "--out", out]) == 0
    assert main(["cohort", "rise-dual-period", "--subjects", "2", "--traces", "10", *short,
                 "--out", out + "c"]) == 0
    assert main(["export", out, "--format", "csv", "--out", out + "e"]) == 0
    for folder, name in ((out, "timeseries.parquet"), (out + "c", "traces.parquet"),
                         (out + "e", "rise-dual-period.csv")):
        assert os.path.getsize(os.path.join(folder, name)) > 0
    man = json.loads(Path(out, "manifest.json").read_text())
    assert "o\\xff" in man["command"], man["command"]  # UTF-8 text, the byte escaped
