"""The ``nmes`` command line.

    nmes list                               built-in scenarios and what they mirror
    nmes show SCENARIO [--set K=V ...]      the fully resolved scenario (TOML-like JSON)
    nmes run SCENARIO [--set K=V ...] [--seed N] [--out DIR]
    nmes compile [SCENARIO ...] [--jobs N]  compile the engine's kernels ahead of use

Further command groups (``hw``, ``reproduce``, ``cohort``, ``tune``, ``fit``, ``export``,
``import``) are added by their modules' ``register(subparsers)``. Exit status: 0
success, 2 bad input or an output that cannot be written (one line on stderr, no
traceback), 3 a trial that ended early (aborted) but was recorded, 130 Ctrl-C, 143
SIGTERM (nothing half-written is left).
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import time
from pathlib import Path

from nmes.argtypes import int_range, nonneg_int
from nmes.errors import ConfigError, NmesError, Terminated, warn
from nmes.interrupts import OnceSignals

EXIT_OK, EXIT_BAD_INPUT, EXIT_ABORTED = 0, 2, 3
EXIT_SIGINT, EXIT_SIGTERM, EXIT_INTERNAL = 130, 143, 1

# Modules that add command groups: module -> (commands, optional extra they need).
PLUGINS = {
    "nmes.hardware.cli": (("hw",), "hardware"),
    "nmes.experiments.reproduce_cli": (("reproduce",), None),
    "nmes.cohort.cli": (("cohort", "tune"), "dask"),
    "nmes.interop.cli": (("export", "import"), None),
    "nmes.identification.cli": (("fit", "threshold"), None),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage + error otherwise)
        sys.stderr.write(f"nmes: error: {message} (see '{self.prog} --help')\n")
        raise SystemExit(EXIT_BAD_INPUT)

    def parse_known_args(self, args=None, namespace=None):
        # argparse drops a value of "--" (--out=-- gave out = [], and the default folder
        # was used without a word): refused here, before it is lost.
        for a in sys.argv[1:] if args is None else args:
            if a == "--":
                break
            if isinstance(a, str) and a.startswith("-") and a.endswith("=--"):
                self.error(f"argument {a[:-3]}: '--' is not a value")
        return super().parse_known_args(args, namespace)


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
    from nmes.experiments.studies import list_studies

    return list_studies()


def _cmd_show(args) -> int:
    import json

    from nmes.experiments.registry import get_scenario

    print(json.dumps(get_scenario(args.scenario, args.set).to_dict(), indent=2))
    return EXIT_OK


def _joint_suffixes(m: dict) -> list[tuple[str, str]]:
    """("", "") for one joint; ("_j1", "joint 1: "), ... for multi-joint metrics."""
    n = 0
    while f"rms_error_deg_j{n + 1}" in m:
        n += 1
    return [("", "")] if n == 0 else [(f"_j{j}", f"joint {j}: ") for j in range(1, n + 1)]


def format_metrics(m: dict, unit: str) -> str:
    """The run's metrics, per joint for multi-joint plants, then the warnings: a
    sustained error oscillation and every gain condition that does not hold."""
    rows: list[tuple[str, object, str]] = [("status", m["status"], "")]
    joints = _joint_suffixes(m)
    for sfx, lead in joints:
        rows += [
            (f"{lead}RMS error", m.get(f"rms_error_deg{sfx}"), "deg"),
            (f"{lead}max steady-state error (t >= {m.get(f'settle_s{sfx}', 0):g} s)",
             m.get(f"max_steady_state_error_deg{sfx}"), "deg"),
            (f"{lead}RMS error, extension phase", m.get(f"rms_error_extension_deg{sfx}"), "deg"),
            (f"{lead}RMS error, flexion phase", m.get(f"rms_error_flexion_deg{sfx}"), "deg"),
            (f"{lead}RMS input", m.get(f"rms_input{sfx}"), unit),
            (f"{lead}max steady-state input", m.get(f"max_steady_state_input{sfx}"), unit),
            (f"{lead}error oscillation after settling",
             m.get(f"oscillation_amplitude_deg{sfx}"), "deg"),
            ("  at", m.get(f"oscillation_hz{sfx}"), "Hz"),
        ]
    w = max(len(r[0]) for r in rows)
    out = []
    for name, val, u in rows:
        if val is None:
            continue
        sval = f"{val:8.3f}" if isinstance(val, float) else str(val)
        out.append(f"  {name:<{w}}  {sval} {u}".rstrip())
    for sfx, lead in joints:
        if m.get(f"oscillating{sfx}"):
            out.append(f"  warning: {lead}the error oscillates after settling (a limit cycle, "
                       "not tracking lag); see docs/experiments.md")
    checks = m.get("gain_conditions") or []
    failed = [c for c in checks if not c.get("holds")]
    for c in failed:
        note = f"; {c['note']}" if c.get("note") else ""
        out.append(f"  warning: gain condition {c['equation']} does not hold: "
                   f"{c['condition']} (margin {c['margin']:.3g}{note})")
    if checks and not failed:
        out.append(f"  gain conditions: all {len(checks)} hold ("
                   + ", ".join(sorted({c["equation"] for c in checks})) + ")")
    return "\n".join(out)


def _cmd_compile(args) -> int:
    from nmes.experiments.precompile import compile_scenarios, write_bytecode
    from nmes.experiments.registry import get_scenario, list_scenarios

    names = args.scenarios or [s["name"] for s in list_scenarios()]
    for name in names:  # unknown names fail here, before any compiling
        get_scenario(name)
    wall, procs = compile_scenarios(names, jobs=args.jobs,
                                    report=(lambda line: None) if args.quiet else print)
    write_bytecode()
    print(f"kernels of {len(names)} scenario{'s' if len(names) != 1 else ''} compiled or "
          f"loaded in {wall:.1f} s ({procs} process{'es' if procs > 1 else ''})")
    return EXIT_OK


def _cmd_run(args) -> int:
    from nmes.report.figure_worker import FigureProcess

    # started first: it imports matplotlib while this process imports numba, simulates
    with FigureProcess() as figure:
        return _run_with(args, figure)


def _run_with(args, figure) -> int:
    from nmes.experiments.registry import build, get_scenario, settle_note
    from nmes.experiments.run import run_scenario, seed_note
    from nmes.io import budget
    from nmes.io.outputs import OutputClaim

    scenario = get_scenario(args.scenario, args.set)
    built = build(scenario, seed=args.seed)
    budget.check_single_run(built)
    note = settle_note(scenario)
    if note:
        warn(note)
    # A default folder is made unique (parallel runs of a sweep start in the same
    # second); a folder given with --out is claimed or refused, before simulating.
    out = Path(args.out) if args.out else Path("runs") / (
        f"{scenario.name}-seed{args.seed}-{time.strftime('%Y%m%d-%H%M%S')}"
    )
    claim = OutputClaim(out, unique=not args.out)
    metrics = run_scenario(built, claim, progress=not args.quiet, overrides=args.set or (),
                           figure_process=figure)
    # the status stands before the report is printed: a reader that goes away (| head)
    # does not turn an aborted trial into exit 0 (see main)
    args.status = EXIT_OK if metrics["status"] == "completed" else EXIT_ABORTED
    print(f"{scenario.name} ({scenario.mirrors or 'custom scenario'}), seed {args.seed} "
          f"({seed_note(scenario)}), {scenario.sim.duration_s:g} s")
    print(format_metrics(metrics, metrics["input_unit"]))
    print(f"results in {claim.out}/")
    return args.status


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
    # everything is written and closed when it returns: the interpreter's teardown (0.4 s
    # of module-finalising collections over numba's objects, measured) is skipped
    s.set_defaults(func=_cmd_run, exit_now=True)

    s = sub.add_parser("compile", help="compile the engine's kernels ahead of use",
                       description="Compile (or load from numba's cache) the kernels of "
                       "the given scenarios, each distinct kernel once, and write the "
                       "package's Python bytecode.")
    s.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                   help="built-in names or .toml files (default: every built-in scenario)")
    s.add_argument("--jobs", type=int_range(1, 64), default=min(os.cpu_count() or 1, 8),
                   help="parallel processes (default: the number of CPUs, at most 8)")
    s.add_argument("--quiet", action="store_true", help="only the summary line")
    s.set_defaults(func=_cmd_compile)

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


def _signals() -> OnceSignals:
    """SIGTERM is treated like Ctrl-C: :class:`Terminated` (a KeyboardInterrupt) is raised
    in the main thread, so every ``finally`` runs (pools and clusters are shut down,
    temporary output removed); a second signal while stopping is ignored."""
    return OnceSignals(lambda s: Terminated("SIGTERM") if s == signal.SIGTERM
                       else KeyboardInterrupt())


def _stopped(signum: int) -> int:
    """Say that a stop signal ended the command; its exit status."""
    if signum == signal.SIGTERM:
        sys.stderr.write("nmes: terminated (SIGTERM); no partial result was left\n")
        return EXIT_SIGTERM
    sys.stderr.write("nmes: interrupted; no partial result was left\n")
    return EXIT_SIGINT


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _os_error(exc: OSError) -> str:
    why = exc.strerror or _one_line(exc)
    if getattr(exc, "filename", None):
        return f"cannot write or read {exc.filename}: {why}"
    return f"a file could not be written or read: {why}"


class _OneLineWarnings:
    """Warnings raised inside the library (an unstable explicit sum, numpy's overflow on
    a trial that is aborting) reach the user as one ``nmes: warning:`` line each, as the
    command's own do, not as Python's two lines with a source path. Python's filters
    still decide which are shown (each once per place, by default)."""

    def __enter__(self):
        import warnings

        self._old = warnings.showwarning
        warnings.showwarning = self._show
        return self

    @staticmethod
    def _show(message, category, filename, lineno, file=None, line=None):
        warn(_one_line(message) if isinstance(message, Warning)
             else " ".join(str(message).split()))

    def __exit__(self, *exc):
        import warnings

        warnings.showwarning = self._old


def _standard_streams() -> None:
    """Closed standard streams (``>&-``, ``2>&-``) become the null device. Python leaves
    ``sys.stdout`` / ``sys.stderr`` None for them (a warning or the error line then
    raised AttributeError, and the run failed), and the next file opened would take the
    free descriptor, so that anything writing to descriptor 2 would write into it. An
    output descriptor open for reading only (a launcher script that ``2>&-`` left on
    descriptor 2) is replaced the same way: every write to it failed."""
    import fcntl

    for fd in (0, 1, 2):
        try:
            mode = fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_ACCMODE
        except OSError:  # closed
            mode = None
        if mode is not None and (fd == 0 or mode != os.O_RDONLY):
            continue
        nul = os.open(os.devnull, os.O_RDWR)  # the lowest free descriptor: fd, if closed
        if nul != fd:
            os.dup2(nul, fd)
            os.close(nul)
    if sys.stdout is None:
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - for the process's lifetime
    if sys.stderr is None:
        sys.stderr = open(os.devnull, "w")  # noqa: SIM115


class _StdoutLost(Exception):
    """Standard output could not be written (``> file`` on a full disk): the command's
    own files are not concerned, so this is not said as one of theirs."""


class _GuardedStdout:
    """``sys.stdout`` whose write errors are told apart from the command's file errors
    (a closed pipe stays BrokenPipeError)."""

    def __init__(self, stream):
        self._stream = stream

    def _guard(self, op, *a):
        try:
            return op(*a)
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise _StdoutLost(exc.strerror or _one_line(exc)) from None

    def write(self, text):
        return self._guard(self._stream.write, text)

    def flush(self):
        return self._guard(self._stream.flush)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns the exit status (errors are one line on stderr)."""
    _standard_streams()
    stdout = sys.stdout
    sys.stdout = _GuardedStdout(stdout)
    try:
        code, args = _main(argv)
    finally:
        sys.stdout = stdout
    if argv is None and (code in (EXIT_SIGINT, EXIT_SIGTERM) or _wants_exit_now(args)):
        from nmes.io.processes import exit_now

        exit_now(code)
    return code


def _main(argv):
    from nmes.io.provenance import invocation

    code = EXIT_INTERNAL
    args = None
    prog = ("nmes", *(sys.argv[1:] if argv is None else argv))
    with _signals() as stop, _OneLineWarnings(), invocation(prog):
        try:
            try:
                parser = make_parser()
                args = parser.parse_args(argv)
                if getattr(args, "out", None) == "":  # an unset variable in a script
                    raise ConfigError("--out", "is empty; give a folder's name")
                code = int(args.func(args) or 0)
            except SystemExit:  # argparse: --help, --version, usage errors (one line, 2)
                raise
            except Terminated:
                code = _stopped(signal.SIGTERM)
            except KeyboardInterrupt:
                code = _stopped(signal.SIGINT)
            except (BrokenPipeError, _StdoutLost):
                raise
            except Exception as exc:
                if stop.fired is not None:
                    # the stop, turned into another exception by the library it interrupted
                    # (pydantic's schema build wraps it in a SchemaError: SIGTERM while
                    # the scenario models were built was an "internal error", exit 1)
                    code = _stopped(stop.fired)
                elif isinstance(exc, NmesError):
                    sys.stderr.write(f"nmes: error: {_one_line(exc)}\n")
                    code = EXIT_BAD_INPUT
                elif isinstance(exc, MemoryError):
                    sys.stderr.write("nmes: error: out of memory (the estimate was too low; "
                                     "lower sim.duration_s, --subjects or --chunk)\n")
                    code = EXIT_BAD_INPUT
                elif isinstance(exc, OSError):  # a full disk, a read-only or vanished folder
                    sys.stderr.write(f"nmes: error: {_os_error(exc)}\n")
                    code = EXIT_BAD_INPUT
                elif os.environ.get("NMES_TRACEBACK"):
                    raise
                else:
                    sys.stderr.write(f"nmes: internal error: {type(exc).__name__}: "
                                     f"{_one_line(exc)[:300]} (please report it; "
                                     "NMES_TRACEBACK=1 shows where)\n")
                    code = EXIT_INTERNAL
            sys.stdout.flush()
        except BrokenPipeError:
            # the reader went away (nmes list | head -1): not an error of ours
            _stdout_to_null()
            # the status the command had formed when the pipe broke (a run's trial
            # aborted: 3), else 0
            code = getattr(args, "status", EXIT_OK) if code == EXIT_INTERNAL else code
        except _StdoutLost as exc:
            _stdout_to_null()
            if getattr(args, "status", None) is not None:  # its files are complete
                sys.stderr.write(f"nmes: warning: the report could not be written to "
                                 f"standard output ({exc}); the results are complete\n")
                code = args.status
            else:  # the output was what the command makes
                sys.stderr.write(f"nmes: error: standard output could not be written "
                                 f"({exc})\n")
                code = EXIT_BAD_INPUT
    return code, args


def _stdout_to_null() -> None:
    """Descriptor 1 onto the null device: what is still buffered for it (flushed at
    exit) goes nowhere instead of failing again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def _wants_exit_now(args) -> bool:
    """A command that sets ``args.exit_now`` (a hardware trial: R11's 1 s exit; ``run``)
    ends the program without the interpreter's teardown (see
    ``nmes.io.processes.exit_now``)."""
    return bool(getattr(args, "exit_now", False))


if __name__ == "__main__":
    sys.exit(main())
