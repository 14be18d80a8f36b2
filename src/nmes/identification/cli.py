"""``nmes fit``: identify a person's knee model from recorded trials; ``nmes threshold``:
where to place the identification protocols for that person.

    nmes threshold RECORDING [--hw-config FILE]

    nmes fit RECORDING... --out DIR [--model knee] [--params LIST] [--base SCENARIO]
             [--set plant.KEY=VALUE ...] [--holdout FRACTION] [--validate RECORDING ...]
             [--extends SCENARIO] [--starts N] [--refine N] [--seed N] [--hw-config FILE] [--quiet]

Writes DIR/subject.toml (a scenario extending ``--extends`` with the fitted knee),
DIR/fit.json (estimates, standard errors, 95 % intervals, correlations, residual RMS,
R^2, identifiability warnings, held-out prediction RMS) and DIR/figure.png. Exit 2 with
one line for a bad recording or option; the folder appears complete or not at all.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from nmes.argtypes import nonneg_int, pos_int


def _fraction(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a fraction in [0, 0.9), got {text!r}") \
            from None
    if not 0.0 <= v < 0.9:
        raise argparse.ArgumentTypeError(f"must be in [0, 0.9) (got {text})")
    return v


def register(subparsers) -> None:
    s = subparsers.add_parser("fit", help="fit a knee model to recorded trials")
    s.add_argument("recordings", nargs="+", metavar="RECORDING",
                   help="CSV (time_s, angle_deg, amplitude_v, frequency_hz), nmes run folder "
                        "or timeseries.parquet, nmes hw run folder or trial.log.jsonl")
    s.add_argument("--out", required=True, metavar="DIR", help="output directory")
    s.add_argument("--model", default="knee",
                   help="knee (the base plant's muscle options), knee-static, knee-calcium, "
                        "knee-fatigue")
    s.add_argument("--params", help="comma-separated parameters to fit (default: the model's "
                                    "full set; see docs/identification.md)")
    s.add_argument("--base", default="id-ramp-steps",
                   help="scenario whose [plant] gives the values not fitted and the first "
                        "guess (default id-ramp-steps)")
    s.add_argument("--set", action="append", default=[], metavar="plant.KEY=VALUE",
                   help="a known value of the base plant, e.g. plant.m=4.1 (repeatable)")
    s.add_argument("--extends", default="rise-dual-period",
                   help="scenario that subject.toml extends (default rise-dual-period)")
    s.add_argument("--holdout", type=_fraction, default=None,
                   help="fraction at the end of each recording held out (default 0.15, or 0 "
                        "with --validate)")
    s.add_argument("--validate", action="append", default=[], metavar="RECORDING",
                   help="a further recording, predicted and never fitted (repeatable)")
    s.add_argument("--starts", type=pos_int, default=4, help="optimiser starts (4)")
    s.add_argument("--refine", type=pos_int, default=1,
                   help="how many of the best-screened starts are refined at least (1; up to "
                        "--starts): more find the lowest minimum along the k1-k3 valley of "
                        "(2-3) more often, at that many times the time. Further starts are "
                        "refined while the residual stays above the recordings' noise")
    s.add_argument("--seed", type=nonneg_int, default=0, help="seed of the starts (0)")
    s.add_argument("--hw-config", help="hardware configuration of nmes hw run logs")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_fit)

    t = subparsers.add_parser(
        "threshold", help="the motor threshold from an id-threshold recording, and the "
                          "--set values that place the other protocols above it")
    t.add_argument("recording", metavar="RECORDING",
                   help="an id-threshold trial: nmes hw run / nmes run folder, or a CSV")
    t.add_argument("--hw-config", help="hardware configuration of an nmes hw run log")
    t.set_defaults(func=cmd_threshold)


def cmd_threshold(args) -> int:
    from nmes.experiments.registry import get_scenario
    from nmes.identification.protocols import (
        STOP_ABOVE_THRESHOLD_V,
        THRESHOLD_PROTOCOL,
        placement,
        threshold_from,
    )
    from nmes.identification.recordings import read_recording

    rec = read_recording(args.recording, hw_config=args.hw_config)
    v = threshold_from(rec)
    print(f"threshold {v:.1f} V (where the ramp stopped, less {STOP_ABOVE_THRESHOLD_V:g} V)")
    shift = placement(v)
    if shift:
        sets = " ".join(f"--set {s}" for s in shift)
        print(f"place id-pendulum-drop, id-ramp-steps and id-sustained above it: {sets}")
        print("  (the hardware configuration's subject maximum must allow the new upper limit)")
    else:
        print("the protocols as written are above it: run them unchanged")
    base = get_scenario(THRESHOLD_PROTOCOL).plant
    print(f"first guess for nmes fit: --set plant.V_min={v:.1f} "
          f"--set plant.V_max={v + base.V_max - base.V_min:.1f}")
    return 0


def cmd_fit(args) -> int:
    from nmes.errors import ConfigError
    from nmes.experiments.components import KneeConfig
    from nmes.experiments.registry import get_scenario
    from nmes.identification import fit as F
    from nmes.identification import model as mdl
    from nmes.identification import report
    from nmes.identification.recordings import read_recording
    from nmes.io.outputs import OutputClaim, write_json

    if args.refine > args.starts:
        raise ConfigError("--refine", f"at most --starts ({args.starts}); got {args.refine}")

    for item in args.set:
        if not item.startswith("plant."):
            raise ConfigError("--set", f"fit takes known plant values (plant.KEY=VALUE), got "
                                       f"{item!r}")
    sc = get_scenario(args.base, args.set)
    if not isinstance(sc.plant, KneeConfig):
        raise ConfigError("--base", f"{args.base}: the fit needs a knee plant")
    calcium, fatigue = mdl.model_options(args.model, sc.plant)
    base = sc.plant.model_copy(update={"calcium": calcium, "fatigue": fatigue})
    names = mdl.parse_params(args.params, calcium, fatigue)
    ext = get_scenario(args.extends)  # refused now, not after the fit
    if not isinstance(ext.plant, KneeConfig):
        raise ConfigError("--extends", f"{args.extends}: needs a knee plant")
    recs = [read_recording(p, hw_config=args.hw_config) for p in args.recordings]
    val = [read_recording(p, hw_config=args.hw_config) for p in args.validate]
    F.check_excitation(recs, names)
    holdout = args.holdout if args.holdout is not None else (0.0 if val else 0.15)
    delay0 = sc.sim.input_delay_s if sc.sim.input_delay_s != "emd" else 0.07
    problem = F.make_problem([*recs, *val], base, names, base_delay_s=float(delay0),
                             holdout_fraction=holdout,
                             holdout_recordings=tuple(range(len(recs), len(recs) + len(val))))
    claim = OutputClaim(Path(args.out))  # claimed before the fit: a busy folder is refused
    with claim:
        if not args.quiet:
            print(f"fitting {len(names)} parameters ({', '.join(names)}) to {len(recs)} "
                  f"recording(s), {len(val)} held out ...", flush=True)
        res = F.fit(problem, starts=args.starts, refine=args.refine, seed=args.seed)
        hold = {"fraction_of_each_recording": holdout,
                "recordings": [r.name for r in val]}
        data = report.fit_json(res, model=args.model, calcium=calcium, fatigue=fatigue,
                               base_scenario=sc.name, recordings=problem.recordings,
                               holdout=hold)
        toml = report.subject_toml(res, base_scenario=args.extends, calcium=calcium,
                                   fatigue=fatigue, dt=recs[0].dt, recordings=recs)
        toml += _known_values(base, ext.plant, names)
        report.figure(res, problem, claim.tmp / "figure.png")
        (claim.tmp / "subject.toml").write_text(toml)
        write_json(claim.tmp / "fit.json", data)  # last: the folder is complete
    _print(res)
    print(f"results in {claim.out}/")
    return 0


def _known_values(base, extended, names) -> str:
    """Plant values of the fit's base that the extended scenario does not share."""
    out = []
    for k, v in base.model_dump().items():
        if k in names or k in ("kind", "calcium", "fatigue") or v == getattr(extended, k):
            continue
        out.append(f"{k} = {v!r}  # known (base plant)" if v is not None else "")
    return "".join(line + "\n" for line in out if line)


def _print(res) -> None:
    from nmes.identification import model as mdl

    print(f"  residual RMS {res.rms_fit_deg:.4f} deg, R^2 {res.r2:.5f}, "
          f"{res.evaluations} candidate runs, {res.seconds:.1f} s")
    if res.prediction_rms_deg is not None:
        print(f"  held-out prediction RMS {res.prediction_rms_deg:.4f} deg")
    for n in res.corr_names:
        lo, hi = res.ci95[n]
        print(f"  {n:<8} {res.values[n]:12.5g} +- {res.se[n]:<10.3g} 95 % [{lo:.5g}, {hi:.5g}] "
              f"{mdl.PARAMS[n][4]}")
    for w in res.warnings:
        print(f"  warning: {w}")
