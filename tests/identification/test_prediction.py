"""Validation by prediction: a model fitted to the protocols predicts a held-out RISE
trial (dual period), and RISE gains chosen on the fitted model serve the true subject.

The virtual subject (subject 3 of the recovery cohort, seed 2024) has calcium dynamics
(4-5) and no fatigue; the protocols are simulated with the encoder's quantisation,
0.05 deg noise and the subject's own delay. Acceptance bands of issue 15: prediction RMS
<= 1.5 deg; tracking error on the true subject within 10 % of tuning on the truth.
"""

import numpy as np

from nmes.experiments.registry import get_scenario
from nmes.identification import fit as F
from nmes.identification import model as mdl
from nmes.identification import recovery as R
from nmes.identification.protocols import simulate_recording
from nmes.units import DEG_PER_RAD

OV = ("plant.fatigue=false",)
RISE_OV = ("plant.calcium=true",)
KS_GRID = (1.0, 2.0, 3.0, 4.5, 6.0, 8.0, 11.0, 15.0)


def test_rise_prediction_and_tuning():
    base = get_scenario("id-pendulum-drop", list(OV)).plant
    vals, delay = R.truth(3, 2024, base)
    recs = [simulate_recording(p, plant=vals, delay_s=delay, seed=k, overrides=OV)
            for k, p in enumerate(("id-pendulum-drop", "id-ramp-steps"))]
    known = base.model_copy(update={"m": vals["m"], "l": vals["l"]})
    names = mdl.DEFAULT_PARAMS[(True, False)]
    res = F.fit(F.make_problem(recs, known, names, base_delay_s=0.07, holdout_fraction=0.0))
    assert res.r2 > 0.999

    rise = simulate_recording("rise-dual-period", plant=vals, delay_s=delay, seed=7,
                              overrides=RISE_OV)
    pred = F.make_problem([rise], known, names, base_delay_s=0.07, holdout_fraction=0.0)
    q = mdl.predict(pred, res.z[None, :])[0][0]
    rms = float(np.sqrt(np.mean((q - mdl.measured(pred)[0]) ** 2)) * DEG_PER_RAD)
    assert rms <= 1.5, rms

    fitted = {n: res.values[n] for n in names if n != mdl.DELAY}
    fitted.update(m=vals["m"], l=vals["l"])
    e_fit = R.tracking_errors("rise-dual-period", fitted, res.values[mdl.DELAY], "ks",
                              KS_GRID, RISE_OV)
    e_true = R.tracking_errors("rise-dual-period", vals, delay, "ks", KS_GRID, RISE_OV)
    ks_fit = KS_GRID[int(np.argmin(e_fit))]
    best_true = float(np.min(e_true))
    on_true = float(e_true[KS_GRID.index(ks_fit)])
    print(f"prediction RMS {rms:.3f} deg; ks on fitted model {ks_fit}, on truth "
          f"{KS_GRID[int(np.argmin(e_true))]}; true-subject error {on_true:.3f} vs "
          f"{best_true:.3f} deg")
    assert on_true <= 1.10 * best_true
