"""What ``nmes fit`` writes: subject.toml, fit.json and the measured-vs-fitted figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nmes.identification import model as mdl
from nmes.units import DEG_PER_RAD


def subject_toml(result, *, base_scenario: str, calcium: bool, fatigue: bool, dt: float,
                 recordings) -> str:
    """A scenario that extends ``base_scenario`` with the fitted knee: ``nmes run``,
    ``cohort``, ``hw run`` take it as a scenario, ``tune --subject`` as the plant."""
    lines = [
        'name = "fitted-subject"',
        f'title = "Knee model fitted by nmes fit to {len(recordings)} recording(s)"',
        f'extends = "{base_scenario}"',
        'description = """',
        "Fitted from: " + ", ".join(Path(r.name).name for r in recordings) + ".",
        'Estimates, standard errors and warnings are in fit.json beside this file."""',
        "",
    ]
    v = result.values
    if mdl.DELAY in v:
        d = round(float(v[mdl.DELAY]) / dt) * dt  # the scenario schema takes whole samples
        lines += ["[sim]", f"input_delay_s = {d:.6g}  # s, fitted "
                  f"{float(v[mdl.DELAY]):.5f} s, rounded to whole samples", ""]
    lines += ["[plant]", 'kind = "knee"', f"calcium = {str(calcium).lower()}",
              f"fatigue = {str(fatigue).lower()}"]
    for n in result.names:
        if n == mdl.DELAY:
            continue
        lines.append(f"{n} = {float(v[n]):.8g}  # {mdl.PARAMS[n][4]}, +- {result.se[n]:.3g} "
                     "(standard error)")
    return "\n".join(lines) + "\n"


def fit_json(result, *, model: str, calcium: bool, fatigue: bool, base_scenario: str,
             recordings, holdout: dict) -> dict:
    est = {}
    for n in result.corr_names:
        est[n] = {"estimate": result.values[n], "standard_error": result.se[n],
                  "ci95": result.ci95[n], "unit": mdl.PARAMS[n][4],
                  "description": mdl.PARAMS[n][5]}
    return {
        "model": model, "calcium": calcium, "fatigue": fatigue,
        "base_scenario": base_scenario,
        "recordings": [{"name": r.name, "source": r.source, "duration_s": r.duration_s,
                        "dt_s": r.dt, "frequency_hz": r.frequency_hz,
                        "pulse_width_us": r.pulse_width_us} for r in recordings],
        "holdout": holdout,
        "parameters": est,
        "correlations": {"names": result.corr_names,
                         "matrix": np.round(result.corr, 4).tolist()},
        "residual_rms_deg": result.rms_fit_deg,
        "r2": result.r2,
        "prediction": {"rms_deg": result.prediction_rms_deg, "segments": result.prediction},
        "identifiability_warnings": result.warnings,
        "residuals": result.n_residuals,
        "engine_evaluations": result.evaluations,
        "fit_seconds": result.seconds,
        "starts": result.starts,
        "units": "angles in deg, parameters in the units given, delay in s",
    }


def figure(result, problem, path: Path) -> None:
    """Measured vs fitted angle per recording, the held-out samples shaded."""
    from nmes.report.figures import _plt

    plt = _plt()
    recs = problem.recordings
    fig, axes = plt.subplots(len(recs), 1, figsize=(9, 2.6 * len(recs) + 0.6), squeeze=False)
    for ax, rec, pred, hold in zip(axes[:, 0], recs, result.predicted, problem.holdout_masks):
        t = rec.t[:: problem.stride]
        ax.plot(t, rec.q[:: problem.stride] * DEG_PER_RAD, color="0.3", lw=1.2,
                label="measured")
        ax.plot(t, pred * DEG_PER_RAD, color="tab:red", lw=1.0, ls="--", label="fitted model")
        if hold.any():
            idx = np.flatnonzero(hold)
            ax.axvspan(t[idx[0]], t[idx[-1]], color="tab:blue", alpha=0.12,
                       label="held out (predicted)")
        ax.set_title(Path(rec.name).name, fontsize=10)
        ax.set_ylabel("knee angle (deg)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    pr = result.prediction_rms_deg
    fig.suptitle(f"nmes fit: residual RMS {result.rms_fit_deg:.3f} deg, R^2 {result.r2:.4f}"
                 + (f", held-out prediction RMS {pr:.3f} deg" if pr is not None else ""),
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
