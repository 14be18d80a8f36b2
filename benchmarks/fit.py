"""Time to fit the full knee model from the three protocols: ``python benchmarks/fit.py``.

    fit_full_model_s   ``nmes.identification.fit.fit`` on recordings of id-pendulum-drop,
                       id-ramp-steps and id-sustained (189 s at 1 kHz) simulated from
                       virtual subject 0 of the recovery cohort (seed 2024): 15 parameters
                       (passive moments, inertia, recruitment with V_max, calcium rate, fatigue,
                       delay), 4 starts; compile cache warm (one prediction first)
    candidate_runs     candidate trials the engine ran for the fit
    subject_s_per_s    simulated subject-seconds per wall second during the fit

Target (issue 15): under 30 s on this machine. Prints one row per measure and the JSON.
"""

from __future__ import annotations

import json
import os
import sys
import time

from nmes.experiments.registry import get_scenario
from nmes.identification import fit as F
from nmes.identification import model as mdl
from nmes.identification import recovery as R
from nmes.identification.protocols import PROTOCOLS, simulate_recording

TARGET_S = 30.0


def main() -> int:
    base = get_scenario("id-ramp-steps").plant
    vals, delay = R.truth(0, 2024, base)
    recs = [simulate_recording(p, plant=vals, delay_s=delay, seed=k)
            for k, p in enumerate(PROTOCOLS)]
    known = base.model_copy(update={"m": vals["m"], "l": vals["l"]})
    names = mdl.DEFAULT_PARAMS[(True, True)]
    prob = F.make_problem(recs, known, names, base_delay_s=0.07, holdout_fraction=0.0)
    t0 = time.perf_counter()
    mdl.predict(prob, [[float(mdl.to_z(n, delay if n == mdl.DELAY else getattr(known, n)))
                        for n in names]] * 2)
    warm = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = F.fit(prob, starts=4)
    wall = time.perf_counter() - t0
    sim_s = res.evaluations * sum(r.duration_s for r in recs)
    r = {"fit_full_model_s": wall, "candidate_runs": res.evaluations,
         "subject_s_per_s": sim_s / wall, "first_prediction_s": warm,
         "residual_rms_deg": res.rms_fit_deg, "cpus": os.cpu_count(),
         "load_average": os.getloadavg()}
    print(f"{'measure':<22} {'value':>12} {'target':>8}")
    print(f"{'fit_full_model_s':<22} {wall:>12.1f} {TARGET_S:>8.0f}  "
          f"{'ok' if wall < TARGET_S else 'MISSED'}")
    print(f"{'candidate_runs':<22} {res.evaluations:>12d}")
    print(f"{'subject_s_per_s':<22} {sim_s / wall:>12,.0f}")
    print(json.dumps(r, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
