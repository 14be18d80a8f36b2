"""``nmes compile [SCENARIO ...] [--jobs N]``: compile the engine's kernels ahead of use.

Each combination of plant law, sensor law and controller law is one compiled tick
(:func:`nmes.engine.build.kernel`), built the first time a trial of that combination
runs and cached on disk by numba afterwards. A fresh install compiles them one by one
as scenarios are first run (about 4 s each); this command compiles the kernels of the
given scenarios (default: every built-in one) at once, each distinct kernel once, over
``jobs`` processes, so that later runs load them from the cache. It also writes the
package's Python bytecode (:func:`write_bytecode`).
"""

from __future__ import annotations

import time

SHORT_S = 0.5  # s, the trial each kernel is compiled (and checked) with


def kernel_key(built) -> tuple:
    """What decides a scenario's single-run kernel: the engine's own
    :func:`~nmes.engine.build.kernel_spec`, its laws named by module and qualified name
    (builds of one scenario may hold distinct but identical function objects)."""
    from nmes.engine.build import kernel_spec

    spec = kernel_spec(built.plant, built.sensor, built.controller, "one")
    return tuple((f.__module__, f.__qualname__) if callable(f) else f for f in spec)


def plan(names: list[str]) -> list[tuple[str, list[str]]]:
    """One scenario per distinct kernel, with the scenarios that share it."""
    from nmes.experiments.registry import build, get_scenario

    groups: dict[tuple, list[str]] = {}
    for name in names:
        built = build(get_scenario(name, [f"sim.duration_s={SHORT_S}"]))
        groups.setdefault(kernel_key(built), []).append(name)
    return [(members[0], members) for members in groups.values()]


def write_bytecode() -> None:
    """Write the bytecode (.pyc) of every module of the package, as Python does on a
    module's first import, unless told not to (``PYTHONDONTWRITEBYTECODE``, which
    container images often set): otherwise every later command compiles the ~120
    modules it imports from source again (``nmes run``: 0.27 s of CPU and 0.23 s of wall
    time, medians of 6 alternating runs on the 2-core machine of docs/scale.md). Nothing
    where the package's folder is not writable: an installed, read-only package has its
    bytecode from the installer."""
    import compileall
    import os
    from pathlib import Path

    import nmes

    root = Path(nmes.__file__).parent
    if os.access(root, os.W_OK):
        compileall.compile_dir(root, quiet=2)


def compile_one(name: str) -> tuple[str, float]:
    """Run scenario ``name`` for :data:`SHORT_S` and take its metrics from the traces as
    ``nmes run`` does: compiles (or loads) its kernel and the metrics' accumulator."""
    from nmes.analysis.metrics import result_metrics
    from nmes.experiments.registry import build, get_scenario

    t0 = time.perf_counter()
    built = build(get_scenario(name, [f"sim.duration_s={SHORT_S}"]))
    result_metrics(built.simulate(), settle_s=built.settle_s)
    return name, time.perf_counter() - t0


def warm_up() -> None:
    """A worker's imports and numba's compiler set-up, before any kernel is planned."""
    from numba.core.registry import cpu_target

    # the engine's jit before numba's compiler is set up: it sets numba's CPU features
    # (the vector width), which must come first, or this worker's builds would be for
    # other features than every other process's and never load from the cache
    import nmes.engine.jit  # noqa: F401
    import nmes.experiments.registry  # noqa: F401  (what compile_one imports)

    cpu_target.typing_context.refresh()  # numba's typing and lowering registries
    cpu_target.target_context.refresh()


def compile_scenarios(names: list[str], *, jobs: int = 1, report=print) -> tuple[float, int]:
    """Compile the kernels of ``names``; ``report(line)`` per kernel. Returns the wall
    time (s) and the number of processes that compiled."""
    t0 = time.perf_counter()
    procs = 1 if jobs <= 1 or len(names) <= 1 else min(jobs, len(names))
    if procs == 1:
        todo = plan(names)
        for name in _firsts(todo):
            _line(todo, report, *compile_one(name))
        return time.perf_counter() - t0, 1

    from nmes.io.processes import spawn_pool

    # Ctrl-C, SIGTERM or a failure: the pool's workers are killed at once
    with spawn_pool(procs) as ex:
        # the workers start (import numba, set its compiler up) while this process plans:
        # each costs about a second before its first kernel
        warm = [ex.submit(warm_up) for _ in range(procs)]
        todo = plan(names)
        for f in warm:
            f.result()
        firsts = _firsts(todo)
        for name, sec in ex.map(compile_one, firsts, chunksize=1):
            _line(todo, report, name, sec)
    return time.perf_counter() - t0, min(procs, len(firsts))


def _firsts(todo: list[tuple[str, list[str]]]) -> list[str]:
    return [first for first, _ in todo]


def _line(todo, report, name: str, sec: float) -> None:
    others = [m for first, members in todo if first == name for m in members if m != name]
    also = f" (also {', '.join(others)})" if others else ""
    report(f"  {name}: {sec:.1f} s{also}")
