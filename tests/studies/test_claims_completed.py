"""The central rule of the claim machinery: no claim holds through an aborted trial.

A synthetic study whose analysis (wrongly) lets an aborted trial count as a larger error;
the runner's analysis step must turn that claim down for every study, whatever its
analysis does."""

import numpy as np
import pytest

from nmes.experiments.studies.base import Claim, Study, StudyOutput, Trial, trial_statuses
from nmes.experiments.studies.runner import analyze

FN = "nmes.experiments.studies.base:Trial"  # never run: results are given directly


def _results():
    return {
        "syn/new": {"status": ["completed"], "rms_deg": np.array([0.5])},
        "syn/old": {"status": ["aborted: input limit reached at t = 0.06 s"],
                    "rms_deg": np.array([np.inf])},
        "syn/family": {"syn/fam/a": {"status": "completed", "rms_deg": np.array([1.0])},
                       "syn/fam/b": {"status": "aborted: input limit", "rms_deg": np.inf}},
    }


def _study(make_claims):
    def _analyze(res):
        out = StudyOutput()
        out.claims = make_claims(res)
        return out
    return Study(name="synthetic", mirrors="none", title="synthetic", analyze=_analyze,
                 trials=lambda: [Trial(k, FN) for k in _results()])


def _claims(make_claims):
    return analyze([_study(make_claims)], _results(), progress=False)["synthetic"].claims


def _flat(res):
    out = dict(res)
    out.update(res["syn/family"])
    return out


def _lower(res, new, old, **kw):
    res = _flat(res)
    a, b = res[new]["rms_deg"], res[old]["rms_deg"]
    return Claim("new has the lower error", "synthetic", bool(np.all(a < b)),
                 f"{a} vs {b}", **kw)


def test_a_claim_cannot_hold_through_an_aborted_trial():
    # the study's own check says "holds" (0.5 < inf); the rule says no
    (c,) = _claims(lambda r: [_lower(r, "syn/new", "syn/old", trials=("syn/new", "syn/old"))])
    assert c.holds is False
    assert "syn/old" in c.reason and "aborted" in c.reason


def test_a_claim_without_named_trials_depends_on_the_whole_study():
    (c,) = _claims(lambda r: [_lower(r, "syn/new", "syn/old")])
    assert c.holds is False


def test_claims_on_completed_trials_are_untouched():
    (c,) = _claims(lambda r: [_lower(r, "syn/new", "syn/fam/a", trials=("syn/new",
                                                                         "syn/fam/a"))])
    assert c.holds is True and c.reason == ""


def test_records_inside_a_family_trial_count_by_their_own_key():
    (c,) = _claims(lambda r: [_lower(r, "syn/fam/a", "syn/fam/b",
                                     trials=("syn/fam/a", "syn/fam/b"))])
    assert c.holds is False and "syn/fam/b" in c.reason
    # and naming the family trial itself takes in all of its records
    (c,) = _claims(lambda r: [_lower(r, "syn/new", "syn/fam/a", trials=("syn/family",))])
    assert c.holds is False


def test_an_abort_the_dissertation_reports_may_be_allowed_explicitly():
    (c,) = _claims(lambda r: [_lower(r, "syn/new", "syn/old", trials=("syn/new", "syn/old"),
                                     aborts_reported=("syn/old",))])
    assert c.holds is True


def test_a_claim_that_fails_anyway_keeps_its_own_reason_after_the_abort():
    (c,) = _claims(lambda r: [Claim("x", "s", False, "stat", reason="own reason",
                                    trials=("syn/old",))])
    assert c.holds is False and c.reason.endswith("own reason") and "aborted" in c.reason


def test_a_misspelt_trial_name_is_refused():
    with pytest.raises(KeyError, match="syn/nwe"):
        _claims(lambda r: [_lower(r, "syn/new", "syn/fam/a", trials=("syn/nwe",))])


def test_statuses_of_metrics_rows_are_collected():
    st = trial_statuses({"k": {"metrics": [{"status": "completed"},
                                           {"status": "aborted: x"}]}})
    assert st == {"k": ["completed", "aborted: x"]}
