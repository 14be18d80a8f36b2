"""A/B of controller-law sources in one process: ``python benchmarks/ab_law.py SCENARIO
MODULE.LAW A.py B.py ...``.

Each file is a variant of the module that holds the law (a copy of, say,
``src/nmes/controllers/rise.py`` with one change). Every variant's law is compiled into
the scenario's batch kernel in place of the registered one, and the variants are then
run in turn, round after round, on the same cohort chunk on one core: this machine's
speed changes in phases of about a minute, which alternating rounds share and separate
runs do not. Printed per variant: the minimum and median ns per leg and tick, and
whether its states and metrics are bit-identical to the first variant's.

    python benchmarks/ab_law.py nn-rise-dual-period nn_rise_law /tmp/old.py /tmp/new.py

Options: ``--rounds`` (default 8), ``--subjects`` (of the cohort chunk, default 32; a
knee subject has two legs), ``--duration`` (s, default 3), ``--set KEY=VALUE`` (scenario
overrides, repeatable). Each variant module gets its own name, so its kernel has its own
name and cache entry.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np


def _load(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"ab_law: {path} is not a Python file")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # the engine compiles a law with its module's globals
    spec.loader.exec_module(mod)
    return mod


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario")
    ap.add_argument("law", help="the law's name in each variant file, e.g. rise_law")
    ap.add_argument("files", nargs="+", type=Path, help="variant modules (two or more)")
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--subjects", type=int, default=32)
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)
    if len(a.files) < 2 or a.rounds < 1 or a.subjects < 1 or not a.duration > 0:
        ap.error("give two or more files, --rounds >= 1, --subjects >= 1, --duration > 0")
    for f in a.files:
        if not f.is_file():
            ap.error(f"no such file: {f}")

    from nmes.cohort.runner import ChunkTask, chunk_spec
    from nmes.engine import build as engine
    from nmes.errors import NmesError

    laws = []
    for i, f in enumerate(a.files):
        mod = _load(f, f"ab_law_variant{i}")
        if not callable(getattr(mod, a.law, None)):
            ap.error(f"{f} has no function {a.law!r}")
        laws.append(getattr(mod, a.law))

    current = [None]
    spec_of = engine.kernel_spec

    def kernel_spec(*args, **kw):  # the registered law, replaced by the current variant's
        s = spec_of(*args, **kw)
        return s[:3] + (current[0],) + s[4:]

    engine.kernel_spec = kernel_spec
    try:
        trial, _ = chunk_spec(ChunkTask(scenario=a.scenario, n=a.subjects, threads=False,
                                        overrides=(f"sim.duration_s={a.duration}", *a.set)))
    except NmesError as exc:
        print(f"ab_law: {exc}", file=sys.stderr)
        return 2
    per_tick = trial.batch * trial.T
    outs, times = [], [[] for _ in laws]
    for law in laws:  # compile (or load) every variant, and keep its numbers
        current[0] = law
        r = engine.run(trial, threads=False)
        outs.append((r.x_final, r.metrics))
    for _ in range(a.rounds):
        for i, law in enumerate(laws):
            current[0] = law
            t0 = time.perf_counter()
            engine.run(trial, threads=False)
            times[i].append((time.perf_counter() - t0) / per_tick * 1e9)
    x0, m0 = outs[0]
    print(f"{a.scenario}, {trial.batch} legs x {a.duration:g} s, one core, {a.rounds} rounds")
    for f, (x, m), t in zip(a.files, outs, times):
        same = np.array_equal(x, x0) and all(np.array_equal(m[k], m0[k], equal_nan=True)
                                             for k in m0)
        print(f"  {f}: min {min(t):.1f}, median {np.median(t):.1f} ns per leg and tick; "
              f"{'same bits' if same else 'OTHER BITS'} as the first")
    return 0


if __name__ == "__main__":
    sys.exit(main())
