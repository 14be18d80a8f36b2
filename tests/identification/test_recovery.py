"""Recovery: recordings simulated from known virtual subjects are fitted.

The normal suite fits one subject (the pendulum-drop and ramp/step protocols, calcium
model without fatigue: about a minute). ``NMES_FIT_SUBJECTS=50`` runs the acceptance
study of issue 15 on the full model and all three protocols (about 75 s per subject
alone on this machine): every parameter the protocols identify in its reported 95 %
interval for >= 90 % of the subjects, and stiffness, recruitment threshold, peak force
and delay within 10 % of the truth for >= 90 %. F_max alone is not identifiable below
recruitment saturation (V_max is far above the stimulator's range): the peak force the
protocols recruit at their top amplitude (35 V, raised with the protocols for a subject
whose threshold is above 16 V) is judged for the 10 % bound. The full model fits V_max as a
nuisance parameter (the fatigue rate (4-7) depends on it); there F_max's and V_max's
intervals are judged too. Where V_max is held at its base value (the calcium model of
the one-subject test), F_max absorbs the subject's other V_max and its interval is
reported only.
"""

import os

import numpy as np
import pytest

from nmes.identification import recovery as R

N = int(os.environ.get("NMES_FIT_SUBJECTS", "0"))
WITHIN_10 = ("k1", "V_min", "peak_force", "delay_s")  # the list ("stiffness": k1)
NOT_JUDGED = ("stiffness_rest",)  # a derived value, no interval


def _check(rows, frac, within=WITHIN_10):
    s = R.summary(rows)
    for name, v in s.items():
        print(f"{name:<10} covered {v['covered']:.2f} within 10 % {v['within_10pct']:.2f} "
              f"median |err| {100 * v['median_abs_rel_error']:.2f} %")
    skip = NOT_JUDGED + (() if "V_max" in rows[0]["params"] else ("F_max",))
    bad = {n: v["covered"] for n, v in s.items() if n not in skip and v["covered"] < frac}
    far = {n: s[n]["within_10pct"] for n in within if s[n]["within_10pct"] < frac}
    assert not bad, f"not covered by the 95 % interval often enough: {bad}"
    assert not far, f"not within 10 % often enough: {far}"


def test_recovery_one_subject():
    """Subject 1: every interval covers its truth; k1 alone is 17 % off (its interval
    covers it: k1, k2, k3 are correlated -0.99), so the stiffness judged here is the
    elastic moment's slope at rest, -dM_e/dq; the study below judges k1 itself."""
    r = R.recover(1, protocols=("id-pendulum-drop", "id-ramp-steps"),
                  overrides=("plant.fatigue=false",))
    assert r["r2"] > 0.999 and r["rms_deg"] < 0.06  # the noise floor is about 0.052 deg
    _check([r], 1.0, within=("stiffness_rest", "V_min", "peak_force", "delay_s"))
    assert np.isfinite(r["params"]["F_max"]["estimate"])


@pytest.mark.skipif(N < 2, reason="set NMES_FIT_SUBJECTS=50 for the acceptance study")
def test_recovery_study():
    rows = [R.recover(i) for i in range(N)]
    _check(rows, 0.90)
