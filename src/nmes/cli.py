"""The ``nmes`` command line.

    nmes list                               built-in scenarios and what they mirror
    nmes show SCENARIO [--set K=V ...]      the fully resolved scenario (TOML-like JSON)
    nmes run SCENARIO [--set K=V ...] [--seed N] [--out DIR]

Further command groups (``hw``, ``reproduce``, ``cohort``, ``tune``) are added by their
modules' ``register(subparsers)``. Exit status: 0 success, 2 bad input (one line on
stderr, no traceback), 3 a trial that ended early (aborted) but was recorded.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

from nmes.argtypes import nonneg_int
from nmes.errors import NmesError

EXIT_OK, EXIT_BAD_INPUT, EXIT_ABORTED = 0, 2, 3

# Modules that add command groups: module -> (commands, optional extra they need).
PLUGINS = {
    "nmes.hardware.cli": (("hw",), "hardware"),
    "nmes.experiments.reproduce_cli": (("reproduce",), None),
    "nmes.cohort.cli": (("cohort", "tune"), "dask"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage + error otherwise)
        sys.stderr.write(f"nmes: error: {message} (see '{self.prog} --help')\n")
        raise SystemExit(EXIT_BAD_INPUT)


def _cmd_list(args) -> int:
    from nmes.experiments.registry import list_scenarios

    rows = list_scenarios()
    w = max(len(r["name"]) for r in rows)
    wm = max(len(r["mirrors"]) for r in rows)
    for r in rows:
        print(f"{r['name']:<{w}}  ch.{r['chapter'] or '-'}  {r['mirrors']:<{wm}}  {r['title']}")
    studies = _studies()
    if studies:
        print("\nstudies (nmes reproduce NAME):")
        ws = max(len(s["name"]) for s in studies)
        for s in studies:
            print(f"{s['name']:<{ws}}  {s['mirrors']}")
    return EXIT_OK


def _studies() -> list[dict]:
    try:
        mod = importlib.import_module("nmes.experiments.studies")
    except ModuleNotFoundError as exc:
        if exc.name != "nmes.experiments.studies":
            raise
        return []
    return mod.list_studies()


def _cmd_show(args) -> int:
    import json

    from nmes.experiments.registry import get_scenario

    print(json.dumps(get_scenario(args.scenario, args.set).to_dict(), indent=2))
    return EXIT_OK


def format_metrics(m: dict, unit: str) -> str:
    rows = [
        ("status", m["status"], ""),
        ("RMS error", m.get("rms_error_deg"), "deg"),
        (f"max steady-state error (t >= {m.get('settle_s', 0):g} s)",
         m.get("max_steady_state_error_deg"), "deg"),
        ("RMS error, extension phase", m.get("rms_error_extension_deg"), "deg"),
        ("RMS error, flexion phase", m.get("rms_error_flexion_deg"), "deg"),
        ("RMS input", m.get("rms_input"), unit),
        ("max steady-state input", m.get("max_steady_state_input"), unit),
        ("error oscillation after settling", m.get("oscillation_amplitude_deg"), "deg"),
        ("  at", m.get("oscillation_hz"), "Hz"),
    ]
    w = max(len(r[0]) for r in rows)
    out = []
    for name, val, u in rows:
        if val is None:
            continue
        sval = f"{val:8.3f}" if isinstance(val, float) else str(val)
        out.append(f"  {name:<{w}}  {sval} {u}".rstrip())
    if m.get("oscillating"):
        out.append("  warning: the error oscillates after settling (a limit cycle, not "
                   "tracking lag); see docs/experiments.md")
    return "\n".join(out)


def _cmd_run(args) -> int:
    from nmes.experiments.registry import build, get_scenario
    from nmes.experiments.run import run_scenario

    scenario = get_scenario(args.scenario, args.set)
    out = Path(args.out) if args.out else Path("runs") / (
        f"{scenario.name}-seed{args.seed}-{time.strftime('%Y%m%d-%H%M%S')}"
    )
    built = build(scenario, seed=args.seed)
    metrics = run_scenario(built, out, progress=not args.quiet)
    print(f"{scenario.name} ({scenario.mirrors}), seed {args.seed}, {scenario.sim.duration_s:g} s")
    print(format_metrics(metrics, metrics["input_unit"]))
    print(f"results in {out}/")
    return EXIT_OK if metrics["status"] == "completed" else EXIT_ABORTED


def make_parser() -> argparse.ArgumentParser:
    from nmes import __version__

    p = _Parser(prog="nmes", description="Closed-loop NMES: simulate, reproduce, run.")
    p.add_argument("--version", action="version", version=f"nmes {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("list", help="list the built-in scenarios")
    s.set_defaults(func=_cmd_list)

    s = sub.add_parser("show", help="print a fully resolved scenario")
    s.add_argument("scenario")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    s.set_defaults(func=_cmd_show)

    s = sub.add_parser("run", help="run a scenario and write its results")
    s.add_argument("scenario", help="a built-in scenario name (nmes list) or a .toml file")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. controller.ks=20 (repeatable)")
    s.add_argument("--seed", type=nonneg_int, default=0, help="random seed (default 0)")
    s.add_argument("--out", help="output directory (default runs/<scenario>-seed<N>-<time>)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_cmd_run)

    for mod, (commands, extra) in PLUGINS.items():
        try:
            m = importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name and mod.startswith(exc.name):
                continue  # that part of the package is not present
            for name in commands:  # present, but a dependency is missing: say which
                s = sub.add_parser(name, help=f"(needs: pip install 'nmes[{extra}]')")
                s.add_argument("rest", nargs=argparse.REMAINDER)
                s.set_defaults(func=_missing(name, extra, exc.name))
            continue
        m.register(sub)
    return p


def _missing(command: str, extra: str | None, module: str | None):
    def func(args):
        hint = f"pip install 'nmes[{extra}]'" if extra else "reinstall nmes"
        raise NmesError(f"{command}: needs the Python package {module!r}; install it with {hint}")

    return func


def main(argv: list[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except NmesError as exc:
        sys.stderr.write(f"nmes: error: {exc}\n")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        sys.stderr.write("nmes: interrupted; no result was written\n")
        return 130


if __name__ == "__main__":
    sys.exit(main())
