"""``nmes cohort`` and ``nmes tune``: registered into the main CLI by ``register``."""

from __future__ import annotations

import json
import time
from pathlib import Path

from nmes.argtypes import int_range, nonneg_int, pos_float, pos_int


def _common(s):
    s.add_argument("scenario", help="a built-in scenario name (nmes list) or a .toml file")
    s.add_argument("--subjects", type=pos_int, required=True,
                   help="number of virtual subjects (knee: two legs each; robot and "
                        "state-delayed plant: one member each)")
    s.add_argument("--seed", type=nonneg_int, default=0, help="cohort seed (default 0)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value (repeatable)")
    s.add_argument("--backend", choices=("local", "dask"), default="local")
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a LocalCluster)")
    s.add_argument("--chunk", type=int_range(1, 100_000), default=500,
                   help="subjects per chunk (500)")
    s.add_argument("--engine", choices=("auto", "numba"), default="auto",
                   help="simulation engine (numba, the default)")
    s.add_argument("--no-variation", action="store_true",
                   help="no trial variation: the scenario's own disturbance and sensor noise")
    s.add_argument("--quiet", action="store_true", help="no progress bar")


def _cmd_cohort(args) -> int:
    from nmes.cohort.study import run_study
    from nmes.experiments.registry import get_scenario

    name = get_scenario(args.scenario, args.set).name  # a safe name (no path tricks)
    out = Path(args.out) if args.out else Path("runs") / (
        f"cohort-{name}-n{args.subjects}-seed{args.seed}-"
        f"{time.strftime('%Y%m%d-%H%M%S')}")
    summary, _ = run_study(
        args.scenario, subjects=args.subjects, seed=args.seed, overrides=args.set,
        backend=args.backend, scheduler=args.scheduler, chunk=args.chunk,
        traces_every_ms=args.traces or 0.0, out=out, variation=not args.no_variation,
        progress=not args.quiet, engine=args.engine, unique_out=not args.out,
    )
    out = summary["out"]
    legs = f", {summary['legs']} legs" if "legs" in summary else ""
    print(f"{summary['scenario']}: {summary['subjects']} subjects{legs}, "
          f"{summary['completed']} completed, {summary['aborted']} aborted "
          f"({summary['backend']} backend)")
    for k, v in summary["metrics"].items():
        if v["mean"] is not None:
            sd = f"{v['std']:.3f}" if v["std"] is not None else "-"
            print(f"  {k:<30} {v['mean']:9.3f} +- {sd}")
    print(f"  wall time {summary['wall_time_s']:.1f} s, "
          f"{summary['subject_seconds_per_s']:,.0f} subject-seconds per second")
    print(f"results in {out}/")
    return 0 if summary["aborted"] == 0 else 3


def _cmd_tune(args) -> int:
    from nmes.cohort.tune import run_tune
    from nmes.io.outputs import OutputClaim, write_json

    claim = None

    def claim_out():  # called by run_tune once the inputs are checked, before searching
        nonlocal claim
        if args.out:
            claim = OutputClaim(Path(args.out))

    try:
        r = run_tune(
            args.scenario, params=args.param, subjects=args.subjects,
            objective=args.objective, constraints=args.constraint, overrides=args.set,
            seed=args.seed, holdout_subjects=args.holdout, backend=args.backend,
            scheduler=args.scheduler, chunk=args.chunk, maxiter=args.maxiter,
            popsize=args.popsize, progress=not args.quiet, engine=args.engine,
            checked=claim_out, variation=not args.no_variation, subject=args.subject,
        )
    except BaseException:
        if claim is not None:
            claim.abandon()
        raise
    h = r["holdout"]
    if r.get("subject"):
        print(f"for the fitted subject {r['subject']} (cohort drawn around it)")
    print(f"{r['scenario']}: objective mean {r['objective']} over {args.subjects} subjects "
          f"({r['search']['evaluations']} cohort evaluations)")
    print("  gains        " + "  ".join(f"{k}: {r['default_gains'][k]:g} -> {v:.4g}"
                                        for k, v in r["best_gains"].items()))
    print(f"  held-out cohort ({h['subjects']} subjects, seed {h['seed']}):   best   defaults")
    for k, v in h["metrics"].items():
        if v["best"] is not None and v["defaults"] is not None:
            print(f"    {k:<30} {v['best']:8.3f} {v['defaults']:8.3f}")
    for k, v in h["constraints"].items():
        print(f"    {k:<30} {v['best']:8.3f} {v['defaults']:8.3f}")
    if h["paired_t_less"]:
        print(f"  paired one-tailed t-test (best < defaults): t = "
              f"{h['paired_t_less']['statistic']:.2f}, p = {h['paired_t_less']['p_value']:.2g}")
    if claim is not None:
        from nmes.io.provenance import provenance

        r["provenance"] = provenance(seeds={"seed": args.seed, "holdout_seed": h["seed"]})
        with claim:
            write_json(claim.tmp / "tune.json", r)
        print(f"results in {claim.out}/")
    else:
        print(json.dumps({"best_gains": r["best_gains"]}))
    return 0


def register(subparsers) -> None:
    s = subparsers.add_parser("cohort", help="run a scenario over a virtual cohort")
    _common(s)
    s.add_argument("--traces", type=pos_float("ms"), metavar="EVERY_MS",
                   help="also stream traces every EVERY_MS to DIR/traces.parquet")
    s.add_argument("--out", metavar="DIR", help="output directory (default runs/cohort-...)")
    s.set_defaults(func=_cmd_cohort)

    s = subparsers.add_parser("tune", help="search controller gains over a virtual cohort")
    _common(s)
    s.add_argument("--param", action="append", default=[], required=True,
                   metavar="controller.NAME=LO:HI[:log]", help="a gain and its range")
    s.add_argument("--objective", default="rms_error_deg", help="metric to minimise (mean)")
    s.add_argument("--constraint", action="append", default=[],
                   metavar="[AGG(]METRIC[)]<=VALUE",
                   help="e.g. max(max_input)<=50; AGG is mean (default), max, p95, median")
    s.add_argument("--holdout", type=pos_int, help="held-out subjects (default --subjects)")
    s.add_argument("--maxiter", type=int_range(1, 1000), default=8, help="generations (8)")
    s.add_argument("--popsize", type=int_range(1, 100), default=6,
                   help="population per gain (6; at most 100)")
    s.add_argument("--out", metavar="DIR", help="write DIR/tune.json")
    s.add_argument("--subject", metavar="DIR/subject.toml",
                   help="tune for a fitted person (nmes fit): the cohort is drawn around "
                        "their knee model")
    s.set_defaults(func=_cmd_tune)
