"""Run a scenario over a virtual cohort, chunk by chunk, locally or on a Dask cluster.

A chunk is a contiguous range of subjects (both legs each). Everything a chunk needs
is rebuilt from ``(scenario, overrides, seed, first, n)``: the subjects from their own
seeds (:mod:`nmes.population`), the scenario's components, the trial variation. So a
chunk computes the same numbers wherever it runs, and the Dask backend gives the same
table as the local one. The reference trajectory is built once from the nominal plant
(it does not depend on the chunk), each leg starts at its own rest angle.
"""

from __future__ import annotations

import dataclasses
import re
import signal
import threading
import time
from dataclasses import dataclass

import numpy as np

from nmes import batch as engine
from nmes.batch import from_built
from nmes.errors import ConfigError
from nmes.population import generate, trial_variation
from nmes.units import DEG_PER_RAD, RAD_PER_DEG

VARIATION_NOISE_DEG = 0.05  # encoder noise when the scenario has none (as rise-trial-15s)
BACKENDS = ("local", "dask")


@dataclass(frozen=True, slots=True, kw_only=True)
class ChunkTask:
    """A picklable description of one chunk."""

    scenario: str
    overrides: tuple = ()
    seed: int = 0
    first: int = 0
    n: int = 1
    trial: int = 0
    variation: bool = True
    trace_every: int = 0  # ticks; 0 = no traces
    threads: bool = True
    engine: str = "auto"
    tag: int = 0  # returned with the result (which gain set a chunk belongs to)


def _scenario(task: ChunkTask):
    from nmes.experiments.registry import get_scenario

    return get_scenario(task.scenario, list(task.overrides))


def chunk_spec(task: ChunkTask):
    """The engine :class:`~nmes.engine.build.Trial` of a chunk, and its cohort."""
    from nmes.experiments.components import KneeConfig

    sc = _scenario(task)
    if isinstance(sc.plant, KneeConfig):
        return _knee_chunk(task, sc)
    return _plant_chunk(task, sc)


def _knee_chunk(task: ChunkTask, sc):
    """Subjects with two legs (:mod:`nmes.population.subjects`)."""
    from nmes.experiments.components import knee_from_config
    from nmes.experiments.registry import build

    if sc.sim.input_delay_s == "emd":
        raise ConfigError("sim.input_delay_s", "'emd' draws a delay per single run; a cohort "
                                               "draws each subject's delay from the population "
                                               "(docs/population.md): give a number in s")
    nominal = knee_from_config(sc.plant)
    cohort = generate(task.n, seed=task.seed, first=task.first, nominal_knee=nominal.params,
                      nominal_muscle=nominal.muscle, nominal_delay_s=sc.sim.input_delay_s)
    B = cohort.size
    plant = knee_from_config(sc.plant, cohort.overrides())
    ref_built = build(sc, batch=1, seed=task.seed)
    built = build(sc, batch=B, seed=task.seed, plant=plant)
    sensor = built.sensor
    dist = built.disturbance
    seeds = "scenario"
    if task.variation:
        tv = trial_variation(cohort, trial=task.trial)
        dist = tv.disturbance
        if hasattr(sensor, "noise_rad"):
            if sensor.noise_rad == 0.0:
                sensor = dataclasses.replace(sensor, noise_rad=VARIATION_NOISE_DEG * RAD_PER_DEG)
            seeds = tv.noise_seeds
    built = dataclasses.replace(built, reference=ref_built.reference, sensor=sensor,
                                disturbance=dist)
    return from_built(built, input_delay_s=cohort.delay_s, noise_seeds=seeds), cohort


def _plant_chunk(task: ChunkTask, sc):
    """Robots and state-delayed plants, one member each (:mod:`nmes.population.plants`):
    the plant's parameters vary, the scenario's delay, reference and sensor do not."""
    from nmes.experiments.registry import build
    from nmes.population.plants import generate_members, population_for

    nominal = build(sc, batch=1, seed=task.seed)
    pop = population_for(nominal.plant)
    if pop is None:
        raise ConfigError("plant.kind", f"{sc.plant.kind!r} has no population (knee, two_link "
                                        "and state_delayed have: docs/population.md)")
    table, kind, get, put = pop
    delay = float(nominal.input_delay_s)
    members = generate_members(task.n, seed=task.seed, first=task.first,
                               nominal=get(nominal.plant), table=table, delay_s=delay, kind=kind)
    B = members.size
    plant = put(nominal.plant, dataclasses.replace(get(nominal.plant), **members.overrides()))
    # The controller is built on the nominal plant: what it knows of the plant (the
    # compensator's inverse inertia, DCAL's regressors) is the model, not each member.
    built = build(sc, batch=B, seed=task.seed)
    built = dataclasses.replace(built, plant=plant, reference=nominal.reference)
    return from_built(built, input_delay_s=members.delay_s, noise_seeds="scenario"), members


def preflight(task: ChunkTask):
    """Everything a chunk checks, on one subject, without simulating: an unsupported
    scenario is refused here, before a cluster starts or an output folder is claimed."""
    from nmes.engine.build import check_trial

    spec, _ = chunk_spec(dataclasses.replace(task, first=0, n=1))
    check_trial(spec)
    return spec


def run_chunk(task: ChunkTask) -> dict:
    """Simulate one chunk: ``{"table": columns, "traces": columns or None, ...}``."""
    if not task.threads:
        try:
            import numba

            numba.set_num_threads(1)
        except ImportError:  # pragma: no cover
            pass
    t0 = time.perf_counter()
    spec, cohort = chunk_spec(task)
    parts = []

    def sink(k, t, q_des, tr):
        parts.append((t, q_des, tr.copy()))

    res = engine.run(spec, backend=task.engine, trace_every=task.trace_every,
                     trace_sink=sink if task.trace_every else None, threads=task.threads)
    table = dict(cohort.columns())
    table["status"] = np.array(res.status)
    for k, v in res.metrics.items():
        table[k] = v
    traces = None
    if parts:
        traces = trace_columns(cohort, parts, spec.controller.unit)
    return {"first": task.first, "n": task.n, "tag": task.tag, "table": table, "traces": traces,
            "seconds": time.perf_counter() - t0, "legs": cohort.size,
            "simulated_s": cohort.size * spec.T * spec.dt}


def trace_columns(cohort, parts, unit: str) -> dict:
    """Long-format trace columns (one row per leg and traced tick), units in names."""
    from nmes.batch import TR_DQ, TR_Q, TR_QM, TR_UA, TR_UCMD

    t = np.concatenate([p[0] for p in parts])
    qd = np.concatenate([p[1] for p in parts])
    tr = np.concatenate([p[2] for p in parts], axis=1)  # (N_TRACE, n_t, B)
    B, nt = cohort.size, t.size
    out = {"subject": np.repeat(cohort.subject, nt)}
    if hasattr(cohort, "leg"):
        out["leg"] = np.repeat(np.array([("left", "right")[v] for v in cohort.leg]), nt)
    out.update({
        "time_s": np.tile(t, B),
        "q_des_deg": np.tile(qd, B) * DEG_PER_RAD,
        "q_deg": tr[TR_Q].T.reshape(-1) * DEG_PER_RAD,
        "dq_deg_s": tr[TR_DQ].T.reshape(-1) * DEG_PER_RAD,
        "q_meas_deg": tr[TR_QM].T.reshape(-1) * DEG_PER_RAD,
        f"u_cmd_{unit}": tr[TR_UCMD].T.reshape(-1),
        f"u_applied_{unit}": tr[TR_UA].T.reshape(-1),
    })
    return out


def chunks(subjects: int, chunk: int) -> list[tuple[int, int]]:
    if subjects < 1:
        raise ConfigError("--subjects", f"must be >= 1 (got {subjects})")
    if chunk < 1:
        raise ConfigError("--chunk", f"must be >= 1 (got {chunk})")
    return [(a, min(chunk, subjects - a)) for a in range(0, subjects, chunk)]


_SCHEDULER = re.compile(r"^(?:(tcp|tls|ws|wss|ucx)://)?(\[[0-9A-Fa-f:]+\]|[A-Za-z0-9._-]+):"
                        r"(\d{1,5})$")


def check_scheduler(scheduler: str | None, backend: str) -> None:
    """``--scheduler`` is a dask address and only means something with ``--backend dask``."""
    if scheduler is None:
        return
    if backend != "dask":
        raise ConfigError("--scheduler", "is only used with --backend dask (the local "
                                         "backend runs in this process)")
    m = _SCHEDULER.match(scheduler)
    if not m or not 0 < int(m.group(3)) < 65536:
        raise ConfigError("--scheduler", f"must be an address like tcp://HOST:PORT "
                                         f"(got {scheduler!r})")


def dask_client(scheduler: str | None, workers: int | None = None):
    """A client of the scheduler at ``scheduler``, or of a new LocalCluster on loopback.

    The LocalCluster's workers ignore SIGINT once started (:mod:`nmes.cohort.dask_worker`;
    Ctrl-C reaches the whole process group and this process stops them, so a Ctrl-C
    prints one line, not one traceback per worker); its logging is silenced."""
    import logging

    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise ConfigError("--backend", "dask is not installed (pip install nmes[dask])") from None
    if scheduler:
        check_scheduler(scheduler, "dask")
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            msg = " ".join(str(exc).split())[:200]
            raise ConfigError("--scheduler", f"cannot connect to {scheduler} ({msg})") from None
        except MemoryError:
            # something that is not a dask scheduler answered: its first bytes, read as a
            # frame length, asked for exabytes (the CLI then blamed our memory estimate)
            raise ConfigError("--scheduler", f"{scheduler} did not answer as a dask scheduler "
                                             "(its reply is not dask's protocol)") from None
    import os

    from nmes.io.processes import quiet_resource_tracker

    n = workers or max(1, min(os.cpu_count() or 1, 4))
    quiet_resource_tracker()
    # Worker processes are started from the cluster's event-loop thread, created now:
    # with SIGINT blocked in this thread, that thread and every worker inherit the
    # block, so a Ctrl-C while they start cannot reach them. This process still gets
    # it (Python runs its handler in the main thread whichever thread receives it).
    block = threading.current_thread() is threading.main_thread()
    if block:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=":0",
                               silence_logs=logging.CRITICAL,
                               preload=["nmes.cohort.dask_worker"])
    except BaseException:  # e.g. SIGTERM while the workers start: stop them quietly
        _silence_dask()
        from nmes.io.processes import kill_children

        kill_children()
        raise
    finally:
        if block:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    return Client(cluster), cluster


def _silence_dask() -> None:
    """Nothing more from dask or asyncio's leftover tasks once we are stopping."""
    import logging

    for name in ("distributed", "asyncio", "tornado"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def close_dask(client, cluster, *, interrupted: bool) -> None:
    """Close a client and its LocalCluster. After a signal (or an error) the worker
    processes are killed first and the graceful close is given at most 0.5 s: it once
    took 15 s, and a stop must take under 2."""

    from nmes.io.processes import kill_children

    def close():
        try:
            client.close()
        finally:
            if cluster is not None:
                cluster.close()

    if not interrupted:
        close()
        return
    _silence_dask()
    if cluster is not None:
        kill_children()

    def quietly():
        try:
            close()
        except Exception:  # noqa: BLE001 - stopping anyway; the workers are gone
            pass

    t = threading.Thread(target=quietly, daemon=True)
    t.start()
    t.join(0.5)


def map_chunks(tasks: list[ChunkTask], *, backend: str = "local", scheduler: str | None = None,
               workers: int | None = None, on_result=None, client=None):
    """Run ``tasks``; call ``on_result(result)`` as each finishes (any order for dask)."""
    if backend not in BACKENDS:
        raise ConfigError("--backend", f"must be one of {', '.join(BACKENDS)} (got {backend!r})")
    if backend == "local":
        for task in tasks:
            on_result(run_chunk(task))
        return
    own = client is None
    cluster = None
    if own:
        client, cluster = dask_client(scheduler, workers)
    stopped = True
    try:
        from dask.distributed import as_completed

        nworkers = max(1, len(client.scheduler_info().get("workers", {})))
        limit = 2 * nworkers  # in flight: bounded, so results do not pile up in memory
        it = iter(tasks)
        pending = as_completed()
        for task in list(_take(it, limit)):
            pending.add(client.submit(run_chunk, dataclasses.replace(task, threads=False),
                                      pure=False))
        for fut in pending:
            on_result(fut.result())
            fut.release()
            for task in _take(it, 1):
                pending.add(client.submit(run_chunk, dataclasses.replace(task, threads=False),
                                          pure=False))
        stopped = False
    finally:
        if own:
            close_dask(client, cluster, interrupted=stopped)


def _take(it, n):
    for _ in range(n):
        try:
            yield next(it)
        except StopIteration:
            return
