"""A property-based fuzzer of the command line (issue 14).

Hypothesis builds argument lists for ``run``, ``cohort``, ``tune``, ``reproduce``,
``show`` and ``hw run`` from valid, out-of-range, non-finite, mistyped and hostile
values, and malformed scenario TOML files (wrong types, non-finite numbers, unicode,
deep ``extends`` chains, long names, path tricks, invalid bytes). Every case must exit
0, 2 or 3, print no traceback, give a one-line error on exit 2, and leave nothing that
looks complete unless it completed (and no hidden partial folder or lock).

The commands run in this process (``nmes.cli.main``) with simulated trials of at most
0.3 s, so the normal profile (about 330 examples) takes a few minutes on the 2-core
machine. ``NMES_FUZZ_PROFILE=slow`` runs ten times as many examples.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import pytest
from cli_harness import check_contract, complete_folders, run_inprocess
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

SLOW = os.environ.get("NMES_FUZZ_PROFILE", "") == "slow"
SCALE = 10 if SLOW else 1


def _settings(n: int):
    return settings(max_examples=n * SCALE, deadline=None, derandomize=not SLOW,
                    database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.filter_too_much])


@pytest.fixture(scope="module", autouse=True)
def _quick_limits():
    """Anything estimated above 20 s is refused (the estimate is conservative), so a
    generated sim.dt_s = 1e-7 is an exit 2 here, not an hour of simulation."""
    old = os.environ.get("NMES_TIME_LIMIT_S")
    os.environ["NMES_TIME_LIMIT_S"] = "20"
    yield
    if old is None:
        os.environ.pop("NMES_TIME_LIMIT_S", None)
    else:
        os.environ["NMES_TIME_LIMIT_S"] = old


# ------------------------------------------------------------------------------ values

HOSTILE_TEXT = st.sampled_from([
    "", " ", "../../evil", "/etc/passwd", "..", ".", "a/b", "x" * 300, "\u00e9\u00e8\u2603",
    "\U0001f600", "nan", "inf", "-inf", "1e309", "-0", "0x10", "true", '"20"', "[]", "[1,",
    "{a=1}", "emd", "rest", "\t", "$(rm -rf /)", "; ls", "C:\\x", "a" * 5000,
])
NUMBER_TEXT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-10**20, max_value=10**20).map(str),
    st.sampled_from(["0", "-1", "1e-12", "1e12", "0.0705", "0.07", "86400", "1e6", "nan",
                     "inf", "true", "false", '"20"', "[-1]", "[]", "[1, 2]", "[500, 500]",
                     "[[1, 0], [0, 1]]", "[[1, 2], [3]]", "[[1, 0, 0], [0, 1, 0], [0, 0, 1]]"]),
)
VALUE_TEXT = st.one_of(NUMBER_TEXT, HOSTILE_TEXT,
                       st.text(max_size=30).filter(lambda s: "\x00" not in s))

KEYS = [
    "sim.duration_s", "sim.dt_s", "sim.integration_step_s", "sim.input_delay_s",
    "sim.settle_s", "sim.input_limit", "sim.limit_policy", "controller.ks", "controller.beta",
    "controller.alpha1", "controller.kind", "controller.kp", "controller.B", "controller.k_b",
    "controller.delay_s", "plant.load_mass", "plant.m",
    "plant.kind", "plant.calcium", "plant.fatigue", "reference.kind", "reference.joints",
    "reference.amplitudes_deg", "reference.offset_deg", "reference.periods_s",
    "reference.start", "sensor.kind", "sensor.noise_deg", "disturbance.kind",
    "disturbance.rms_nm", "stimulation.frequency_hz", "stimulation.upper", "name", "title",
    "mirrors", "chapter", "nosuch.key", "sim", "a..b", ".x", "sim.", "extends",
]
GOOD_SCENARIOS = st.sampled_from([
    "rise-dual-period", "knee-pd-comp-2s", "hybrid-rise-dual-period", "robot-pd-comp-100ms",
    "dcal-tau3", "nn-rise-dual-period", "open-loop-dual-period", "rise-steps-load",
    "knee-pd-2s", "rise-trial-15s",
])
SCENARIOS = st.one_of(GOOD_SCENARIOS, GOOD_SCENARIOS, GOOD_SCENARIOS, st.sampled_from([
    "no-such-scenario", "missing.toml", "../x.toml", "/", "scenario.txt", "",
]))
# Values a user would plausibly give (so that many cases run to completion).
PLAUSIBLE = st.one_of(
    st.floats(1, 40).map(lambda v: f"controller.ks={v!r}"),
    st.floats(0, 5).map(lambda v: f"controller.beta={v!r}"),
    st.floats(0, 0.1).map(lambda v: f"sim.settle_s={v!r}"),
    st.floats(0, 20).map(lambda v: f"plant.load_mass={v!r}"),
    st.integers(0, 50).map(lambda k: f"sim.input_delay_s={k / 1000!r}"),
    st.floats(10, 40).map(lambda v: f"reference.offset_deg={v!r}"),
    st.floats(50, 100).map(lambda v: f"stimulation.upper={v!r}"),
    st.sampled_from(["sensor.kind=\"encoder\"", "disturbance.kind=\"none\"",
                     "sim.limit_policy=\"saturate\"", "plant.calcium=true",
                     "sensor.kind=encoder", "title=\"a sweep\"", "name=my-run",
                     "sim.dt_s=0.002", "sim.integration_step_s=0.0005"]),
)
SHORT = st.sampled_from(["0.1", "0.2", "0.3"])  # simulated seconds: keep every case quick


@st.composite
def overrides(draw, max_size=4):
    out = []
    for _ in range(draw(st.integers(0, max_size))):
        kind = draw(st.integers(0, 9))
        if kind == 0:
            out.append(draw(HOSTILE_TEXT))  # not even KEY=VALUE
        elif kind <= 5:
            out.append(draw(PLAUSIBLE))
        else:
            out.append(f"{draw(st.sampled_from(KEYS))}={draw(VALUE_TEXT)}")
    return out


def _sets(items):
    return [a for it in items for a in ("--set", it)]


OUT = st.one_of(st.none(), st.none(), st.just("o"), st.sampled_from(
    ["o", "runs/o", "x" * 250, "/proc/x", ".", "", "o/../o2", "f/sub", "f"]))


def _with_out(argv, out):
    return argv if out is None else [*argv, "--out", out]


# ---------------------------------------------------------------------------- running


def _check(argv, setup=None):
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        (root / "f").write_text("a file where a folder is expected")
        if setup is not None:
            setup(root)
        before = set(complete_folders(root))
        o = run_inprocess([str(a) for a in argv], root)
        check_contract(o, root, argv, before=before)
        return o


# ------------------------------------------------------------------------------ tests


@_settings(100)
@given(SCENARIOS, overrides(6))
def test_show(scenario, sets):
    _check(["show", scenario, *_sets(sets)])


@_settings(70)
@given(SCENARIOS, overrides(3), SHORT, OUT,
       st.one_of(st.none(), st.none(), st.sampled_from(["0", "3", "-1", "x", "1e3",
                                                        "99999999999999"])))
def test_run(scenario, sets, dur, out, seed):
    argv = ["run", scenario, *_sets(sets), "--set", f"sim.duration_s={dur}", "--quiet"]
    if seed is not None:
        argv += ["--seed", seed]
    _check(_with_out(argv, out))


SUBJECTS = st.sampled_from(["1", "2", "0", "-3", "x", "1000000000000", "1e3"])


@_settings(25)
@given(st.sampled_from(["rise-dual-period", "knee-pd-comp-2s", "knee-pd-2s", "dcal-tau3",
                        "missing.toml"]),
       overrides(2), SHORT, st.one_of(st.just("1"), st.just("2"), SUBJECTS), OUT,
       st.lists(st.sampled_from([["--backend", "dask", "--scheduler", "notaurl"],
                                 ["--scheduler", "tcp://127.0.0.1:1"],
                                 ["--chunk", "0"], ["--chunk", "1"], ["--traces", "nan"],
                                 ["--traces", "0.5"], ["--traces", "1"], ["--no-variation"],
                                 ["--engine", "cuda"], ["--seed", "-1"]]), max_size=1))
def test_cohort(scenario, sets, dur, subjects, out, extra):
    argv = ["cohort", scenario, "--subjects", subjects, *_sets(sets),
            "--set", f"sim.duration_s={dur}", "--quiet", *[a for e in extra for a in e]]
    _check(_with_out(argv, out))


PARAMS = st.sampled_from([
    "controller.ks=1:20", "controller.ks=-10:-1", "controller.ks=5:1", "controller.ks=1:nan",
    "controller.ks=0.1:100:log", "controller.ks=-1:1:log", "controller.kss=1:2",
    "controller.kind=1:2", "controller.beta=0:inf", "ks=1:2", "controller.kp=1:20",
    "controller.alpha1=1e-3:1e3:log", "",
])


GOOD_PARAMS = st.sampled_from(["controller.ks=1:20", "controller.beta=0.1:10",
                               "controller.alpha1=0.5:20:log"])


@_settings(15)
@given(st.sampled_from(["rise-dual-period", "rise-dual-period", "knee-pd-2s",
                        "knee-pd-comp-2s"]),
       st.one_of(st.lists(GOOD_PARAMS, min_size=1, max_size=2, unique=True),
                 st.lists(PARAMS, min_size=0, max_size=2)), SHORT,
       st.sampled_from(["1", "1", "0", "x"]), OUT,
       st.lists(st.sampled_from([["--objective", "nosuch"], ["--objective", "rms_input"],
                                 ["--constraint", "rms_input<=nan"],
                                 ["--constraint", "foo<=1"], ["--constraint", "max(rms_input)<=50"],
                                 ["--constraint", "bad"], ["--popsize", "1000000"],
                                 ["--maxiter", "0"], ["--holdout", "1"]]), max_size=1))
def test_tune(scenario, params, dur, subjects, out, extra):
    argv = ["tune", scenario, "--subjects", subjects, "--set", f"sim.duration_s={dur}",
            "--maxiter", "1", "--popsize", "1", "--quiet", *[a for e in extra for a in e]]
    for p in params:
        argv += ["--param", p]
    _check(_with_out(argv, out))


@_settings(30)
@given(st.lists(st.one_of(HOSTILE_TEXT, st.sampled_from(["table-9-9", "ALL", "fig 3-6"])),
                max_size=3),
       st.lists(st.sampled_from([["--jobs", "0"], ["--jobs", "65"], ["--jobs", "x"],
                                 ["--jobs", "2"], ["--quiet"], ["--out", "/proc/x"],
                                 ["--out", "f/sub"], ["--bogus"]]), max_size=2))
def test_reproduce(names, extra):
    # Study names that do not exist (a real study runs for seconds to minutes; those are
    # covered by tests/studies and the signal tests): refused before any work.
    names = [n for n in names if n not in ("all", "")] or ["table-9-9"]
    _check(["reproduce", *names, *[a for e in extra for a in e]])


@_settings(10)
@given(st.sampled_from(["rise-dual-period", "knee-pd-2s", "robot-pd-comp-100ms",
                        "missing.toml"]),
       overrides(2),
       st.lists(st.sampled_from([["--seed", "-1"], ["--duration", "nan"],
                                 ["--duration", "-1"], ["--duration", "1e9"],
                                 ["--inject", "nosuch@0.1"], ["--inject", "sensor-stuck@9"],
                                 ["--inject", "sensor-nan@0.1"],
                                 ["--encoder", "os:getcwd"], ["--device", "rehastim2"],
                                 ["--device", "rehastim2:/dev/nonexistent"],
                                 ["--config", "missing.toml"]]), max_size=1), OUT)
def test_hw_run(scenario, sets, extra, out):
    extra = [a for e in extra for a in e]
    device = [] if "--device" in extra else ["--device", "emulator"]
    duration = [] if "--duration" in extra else ["--duration", "0.2"]
    argv = ["hw", "run", scenario, *device, *duration, *_sets(sets), *extra]
    _check(_with_out(argv, out))


# ------------------------------------------------------------------- scenario files

SCALARS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**30, 10**30),
    st.booleans(), st.text(max_size=40), HOSTILE_TEXT,
)
TOML_VALUES = st.one_of(SCALARS, st.lists(SCALARS, max_size=4))
SECTION_KEYS = {
    "sim": ["dt_s", "duration_s", "input_delay_s", "settle_s", "input_limit",
            "integration_step_s", "limit_policy", "bogus"],
    "plant": ["kind", "load_mass", "m", "calcium", "fatigue", "stop_extension", "tau_s"],
    "controller": ["kind", "ks", "beta", "alpha1", "alpha2", "kp", "kd", "extension"],
    "reference": ["kind", "offset_deg", "amplitudes_deg", "periods_s", "joints", "start"],
    "sensor": ["kind", "noise_deg", "counts_per_rev"],
    "disturbance": ["kind", "rms_nm", "components"],
    "stimulation": ["frequency_hz", "lower", "upper", "variable"],
}


PLAUSIBLE_TOML = {
    "ks": st.floats(1, 40), "beta": st.floats(0, 5), "load_mass": st.floats(0, 20),
    "settle_s": st.floats(0, 0.1), "offset_deg": st.floats(10, 40),
    "input_delay_s": st.sampled_from([0.0, 0.01, 0.05]), "kind": st.sampled_from(
        ["knee", "rise", "sines", "encoder", "none", "ideal", "pd"]),
}


def _toml_str(s: str) -> str:
    return '"' + "".join(
        c if c.isprintable() and c not in '"\\' else f"\\u{ord(c):04x}" for c in s) + '"'


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_str(v)
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


@st.composite
def scenario_files(draw):
    """(files {name: bytes}, the file to load). A chain of files extending each other
    (sometimes in a subfolder, relative to the extending file), ending in a built-in."""
    depth = draw(st.integers(0, 11))
    files = {}
    names = [f"s{i}.toml" if i % 3 else f"sub/s{i}.toml" for i in range(depth + 1)]
    for i, fname in enumerate(names):
        lines = []
        if draw(st.booleans()):
            lines.append(f"name = {_toml_str(draw(st.one_of(HOSTILE_TEXT, st.just(f'c{i}'))))}")
        if i < depth:
            nxt = names[i + 1]
            here = Path(fname).parent
            rel = os.path.relpath(nxt, here) if str(here) != "." else nxt
            lines.append(f"extends = {_toml_str(draw(st.sampled_from([rel, rel, 'gone.toml'])))}")
        else:
            base = draw(st.sampled_from(["rise-dual-period", "rise-dual-period",
                                         "knee-pd-comp-2s", "nope", "s0.toml",
                                         "../../etc/passwd.toml", None]))
            if base is not None:
                lines.append(f"extends = {_toml_str(base)}")
        for sec in draw(st.lists(st.sampled_from(list(SECTION_KEYS)), max_size=3,
                                 unique=True)):
            lines.append(f"[{sec}]")
            if sec == "sim":
                lines.append("duration_s = 0.2")
            for key in draw(st.lists(st.sampled_from(SECTION_KEYS[sec]), max_size=3,
                                     unique=True)):
                if not (sec == "sim" and key == "duration_s"):
                    value = draw(st.one_of(TOML_VALUES, PLAUSIBLE_TOML.get(key, TOML_VALUES)))
                    lines.append(f"{key} = {_toml_value(value)}")
        text = "\n".join(lines) + "\n"
        data = text.encode("utf-8")
        mangle = draw(st.integers(0, 19))
        if mangle == 0:
            data = b"\xff\xfe" + data  # not UTF-8
        elif mangle == 1:
            data = data + b"[broken\n"  # not TOML
        files[fname] = data
    return files, names[0]


@_settings(80)
@given(scenario_files(), st.sampled_from(["show", "run"]))
def test_scenario_files(spec, command):
    files, first = spec

    def setup(root):
        for name, data in files.items():
            p = root / name
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(data)

    argv = [command, first]
    if command == "run":
        argv += ["--set", "sim.duration_s=0.2", "--quiet", "--out", "o"]
    _check(argv, setup)
