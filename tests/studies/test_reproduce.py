"""The study machinery on small studies: determinism, --jobs, report files, bad input."""

import json
import re

import pytest

from nmes.cli import main
from nmes.experiments.studies import get_study, list_studies
from nmes.experiments.studies.runner import analyze, collect_trials, reproduce, run_trials

SMALL = ["table-3-1"]  # four 15 s single-leg trials


def _numbers(names, jobs):
    studies = [get_study(n) for n in names]
    outs = analyze(studies, run_trials(collect_trials(studies), jobs=jobs, progress=False),
                   progress=False)
    return {n: ([r.as_dict() for r in o.rows], [c.as_dict() for c in o.claims])
            for n, o in outs.items()}


def test_same_seed_gives_identical_numbers():
    assert _numbers(SMALL, 1) == _numbers(SMALL, 1)


def test_jobs_2_equals_jobs_1():
    assert _numbers(SMALL, 2) == _numbers(SMALL, 1)


def test_trials_repeat_by_default_and_differ_under_each_factor():
    rows, _ = _numbers(SMALL, 1)["table-3-1"]
    rms = [r["simulated"] for r in rows if r["quantity"].startswith("RMS error, trial")]
    assert len(set(rms)) == 1  # quantisation only, no disturbance: a leg cannot learn
    sd = {r["quantity"]: r["simulated"] for r in rows if r["quantity"].startswith("SD across")}
    assert sd["SD across the four trials"] == 0.0
    # each factor alone is drawn per trial
    assert sd["SD across the four trials (encoder noise 0.05 deg)"] > 0.0
    assert sd["SD across the four trials (disturbance 0.5 N m)"] > 0.0


def test_report_files_and_embedded_figures(tmp_path):
    out = tmp_path / "rep"
    doc = reproduce(["table-3-2"], out, jobs=1, progress=False)
    for f in ("report.html", "report.md", "reproduction.json"):
        assert (out / f).is_file()
    saved = json.loads((out / "reproduction.json").read_text())
    study = saved["studies"][0]
    assert study["rows"] and study["claims"]
    for c in study["claims"]:
        assert set(c) >= {"text", "source", "holds", "statistic", "p_value"}
    for r in study["rows"]:
        assert set(r) == {"quantity", "unit", "dissertation", "simulated"}
    html = (out / "report.html").read_text()
    imgs = re.findall(r"<img [^>]*src=\"([^\"]*)\"", html)
    assert len(imgs) == len(study["figures"]) >= 1
    assert all(s.startswith("data:image/png;base64,") for s in imgs)
    for f in study["figures"] + study["tables"]:
        assert (out / f).is_file()
    assert doc["summary"]["claims"] == len(study["claims"])


def test_existing_output_directory_is_refused(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "f").write_text("")
    assert main(["reproduce", "table-3-1", "--out", str(tmp_path / "x"), "--quiet"]) == 2


def test_unknown_study_is_one_line_naming_the_allowed(capsys):
    assert main(["reproduce", "no-such-study", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "no-such-study" in err and "table-3-2" in err


def test_bad_jobs_value_exits_2():
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "table-3-1", "--jobs", "0"])
    assert exc.value.code == 2


def test_every_listed_table_and_figure_has_a_study():
    mirrors = " ".join(s["mirrors"] for s in list_studies())
    for item in ("Table 3-1", "Table 3-2", "Table 3-3", "Fig. 3-6", "Table 3-4",
                 "Table 3-5", "Table 3-6", "Table 3-7", "Fig. 3-13", "Figs. 4-2", "Table 5-1",
                 "Table 5-2", "Table 5-3", "Table 5-4", "Table 5-5", "Figs. 6-1"):
        assert item in mirrors, item
