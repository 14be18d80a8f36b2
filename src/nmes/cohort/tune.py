"""Gain search over a virtual cohort, checked on a held-out cohort.

The objective is the cohort mean of one per-leg metric (e.g. ``rms_error_deg``);
constraints bound an aggregate of a metric (``max(max_abs_input)<=50``; a bare name
means the cohort mean). Search is scipy's differential evolution (bounded, derivative
free: the cohort metrics are not smooth in the gains because of sgn(e2) in RISE and the
encoder's quantisation), with each generation's candidates evaluated together, so a
Dask cluster runs them in parallel; the scenario's gains are a member of the initial
population. Constraint violations are penalised. The best gains
and the scenario's defaults are then run on a held-out cohort (other subjects: a
different seed) and compared with a paired t-test.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from nmes.batch import METRIC_NAMES
from nmes.cohort.runner import ChunkTask, chunks, map_chunks
from nmes.engine.build import metric_names
from nmes.errors import ConfigError

ALIASES = {"max_input": "max_abs_input"}
AGGREGATES = ("mean", "max", "p95", "median")
PENALTY = 1e3


@dataclass(frozen=True, slots=True)
class Param:
    name: str  # controller field
    lo: float
    hi: float
    log: bool


@dataclass(frozen=True, slots=True)
class Constraint:
    metric: str
    agg: str
    op: str
    value: float

    def violation(self, v: float) -> float:
        if not np.isfinite(v):
            return PENALTY
        return max(0.0, v - self.value) if self.op == "<=" else max(0.0, self.value - v)


def parse_param(text: str) -> Param:
    """``controller.NAME=LO:HI[:log]``; ``controller.NAME[i]=...`` tunes element i of a
    per-joint gain (e.g. ``controller.kp[1]`` for link 2 of the robot)."""
    m = re.fullmatch(r"\s*controller\.(\w+(?:\[\d\])?)\s*=\s*([^:]+):([^:]+)(:log)?\s*", text)
    if not m:
        raise ConfigError("--param", f"expected controller.NAME=LO:HI[:log] or "
                                     f"controller.NAME[i]=LO:HI[:log], got {text!r}")
    try:
        lo, hi = float(m.group(2)), float(m.group(3))
    except ValueError:
        raise ConfigError("--param", f"bounds must be numbers in {text!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ConfigError("--param", f"need finite LO < HI in {text!r}")
    log = bool(m.group(4))
    if log and lo <= 0:
        raise ConfigError("--param", f"a :log range must be positive in {text!r}")
    return Param(m.group(1), lo, hi, log)


def split_name(name: str) -> tuple[str, int | None]:
    """``"kp[1]"`` -> ("kp", 1); ``"ks"`` -> ("ks", None)."""
    m = re.fullmatch(r"(\w+)(?:\[(\d)\])?", name)
    return m.group(1), (None if m.group(2) is None else int(m.group(2)))


def set_value(controller, name: str, value: float):
    """The config value of the gain ``name`` (a field or an element of one) set to
    ``value``, as a ``--set`` override string."""
    field, i = split_name(name)
    if i is None:
        return f"controller.{field}={value!r}"
    v = [float(x) for x in getattr(controller, field)]
    v[i] = float(value)
    return f"controller.{field}={v!r}"


def gain_value(controller, name: str) -> float:
    field, i = split_name(name)
    v = getattr(controller, field)
    return float(v if i is None else v[i])


def parse_metric(name: str, option: str = "--objective") -> str:
    """A metric name, with a joint suffix ``_j1``/``_j2`` for multi-joint plants."""
    name = name.strip()
    base, sfx = re.fullmatch(r"(.*?)((?:_j[1-9])?)", name).groups()
    base = ALIASES.get(base, base)
    if base not in METRIC_NAMES:
        raise ConfigError(option, f"unknown metric {name!r}; allowed: "
                                  f"{', '.join(METRIC_NAMES)} (or max_input), with _j1, _j2 "
                                  f"for a joint of the two-link robot")
    return base + sfx


def parse_constraint(text: str) -> Constraint:
    m = re.fullmatch(r"\s*(?:(\w+)\((\w+)\)|(\w+))\s*(<=|>=)\s*(\S+)\s*", text)
    if not m:
        raise ConfigError("--constraint", f"expected METRIC<=VALUE or AGG(METRIC)<=VALUE, "
                                          f"got {text!r}")
    agg = m.group(1) or "mean"
    if agg not in AGGREGATES:
        raise ConfigError("--constraint", f"aggregate must be one of {AGGREGATES}")
    try:
        value = float(m.group(5))
    except ValueError:
        raise ConfigError("--constraint", f"value must be a number in {text!r}") from None
    if not np.isfinite(value):
        raise ConfigError("--constraint", f"value must be a finite number in {text!r}")
    return Constraint(parse_metric(m.group(2) or m.group(3), "--constraint"), agg, m.group(4),
                      value)


def subject_overrides(path: str) -> list[str]:
    """``--set`` items that put the fitted knee of ``subject.toml`` (``nmes fit``) into the
    scenario: its [plant] values and its [sim] input_delay_s. The cohort is then drawn
    around that person (docs/identification.md)."""
    import tomllib
    from pathlib import Path

    from nmes.io.inputs import read_small

    p = Path(path)
    try:
        raw = tomllib.loads(read_small(p, "--subject").decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError("--subject", f"{p} is not valid TOML ({exc})") from None
    plant = raw.get("plant")
    if not isinstance(plant, dict) or plant.get("kind") != "knee":
        raise ConfigError("--subject", f"{p} has no knee [plant] (write it with nmes fit)")
    out = [f"plant.{k}={v!r}".replace("True", "true").replace("False", "false")
           for k, v in plant.items() if k != "kind"]
    delay = (raw.get("sim") or {}).get("input_delay_s")
    if delay is not None:
        out.append(f"sim.input_delay_s={delay!r}")
    return out


def check_params(scenario: str, overrides, ps: list[Param], controller) -> None:
    """Each --param names a scalar gain once, and both ends of its range pass the same
    schema as ``--set controller.NAME=VALUE`` (a range cannot reach what --set refuses)."""
    from nmes.experiments.registry import get_scenario

    seen = set()
    for p in ps:
        if p.name in seen:
            raise ConfigError("--param", f"controller.{p.name} is given twice")
        seen.add(p.name)
        field, i = split_name(p.name)
        if field == "kind" or field not in type(controller).model_fields:
            raise ConfigError("--param", f"controller {controller.kind!r} has no gain {field!r}")
        v = getattr(controller, field)
        if i is None and (isinstance(v, bool) or not isinstance(v, int | float)):
            raise ConfigError("--param", f"controller.{field} is not a single number "
                                         f"(it is {v!r}); tune one element with "
                                         f"controller.{field}[i]" if isinstance(v, list)
                              else f"controller.{field} is not a number (it is {v!r})")
        if i is None and isinstance(v, int) and not isinstance(v, bool):
            raise ConfigError("--param", f"controller.{field} is a whole number (it is {v}); "
                                         "--param searches real-valued gains (try values of "
                                         f"it with --set controller.{field}=N)")
        if i is not None and not (isinstance(v, list) and i < len(v)):
            raise ConfigError("--param", f"controller.{field} has no element {i} (it is {v!r})")
        for end in (p.lo, p.hi):
            try:
                get_scenario(scenario, [*overrides, set_value(controller, p.name, end)])
            except ConfigError as exc:
                raise ConfigError("--param", f"controller.{p.name}={p.lo:g}:{p.hi:g} reaches "
                                             f"{end:g}, which the scenario refuses ({exc})"
                                  ) from None


def _sd(v) -> float | None:
    """Sample standard deviation of the finite values (None for fewer than two)."""
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    return float(np.std(v, ddof=1)) if v.size > 1 else None


def aggregate(v: np.ndarray, agg: str) -> float:
    v = np.asarray(v, float)
    if v.size == 0 or not np.all(np.isfinite(v)):
        return float("nan")
    return float({"mean": np.mean, "max": np.max, "median": np.median,
                  "p95": lambda a: np.percentile(a, 95)}[agg](v))


def evaluate(scenario, overrides, gain_sets: list[dict], *, subjects, seed, chunk, backend,
             scheduler=None, client=None, engine="auto", variation=True) -> list[dict]:
    """Per-leg metric columns for each gain set (dicts of controller field -> value)."""
    from nmes.experiments.registry import get_scenario

    ctrl = get_scenario(scenario, list(overrides)).controller
    tasks = []
    for gi, gains in enumerate(gain_sets):
        # a gain set is scenario overrides: the controller is built from its config
        # (units and derived fields as for `--set`), the same for every member
        ov = tuple(overrides) + tuple(set_value(ctrl, k, v) for k, v in sorted(gains.items()))
        for a, n in chunks(subjects, chunk):
            tasks.append(ChunkTask(scenario=scenario, overrides=ov, seed=seed, first=a, n=n,
                                   engine=engine, tag=gi, variation=variation))
    results: dict[tuple[int, int], dict] = {}

    def on_result(r):
        results[(r["tag"], r["first"])] = r["table"]

    map_chunks(tasks, backend=backend, scheduler=scheduler, on_result=on_result, client=client)
    out = []
    for gi in range(len(gain_sets)):
        parts = [results[(gi, a)] for a, _ in chunks(subjects, chunk)]
        out.append({k: np.concatenate([p[k] for p in parts]) for k in parts[0]})
    return out


def run_tune(scenario: str, *, params: list[str], subjects: int, objective: str,
             constraints: list[str] = (), overrides: list[str] = (), seed: int = 0,
             holdout_subjects: int | None = None, holdout_seed: int | None = None,
             backend: str = "local", scheduler: str | None = None, chunk: int = 500,
             maxiter: int = 8, popsize: int = 6, progress: bool = True, engine="auto",
             checked=None, variation: bool = True, subject: str | None = None) -> dict:
    """Search the gains; return the best, its cohort metrics and the held-out comparison.

    Every input is checked before the search: the ranges against the schema, the metrics,
    what the cohort engine supports, and the memory and time the search needs; then
    ``checked()`` is called (the CLI claims its output folder there)."""
    from scipy import optimize, stats
    from tqdm import tqdm

    from nmes.cohort.runner import check_scheduler, preflight
    from nmes.experiments.registry import get_scenario
    from nmes.io import budget

    overrides = (subject_overrides(subject) if subject else []) + list(overrides)
    sc = get_scenario(scenario, overrides)
    check_scheduler(scheduler, backend)
    ps = [parse_param(p) for p in params]
    if not ps:
        raise ConfigError("--param", "give at least one controller.NAME=LO:HI")
    check_params(scenario, overrides, ps, sc.controller)
    obj = parse_metric(objective)
    cons = [parse_constraint(c) for c in constraints]
    defaults = {p.name: gain_value(sc.controller, p.name) for p in ps}
    hs = seed + 1_000_003 if holdout_seed is None else holdout_seed
    hn = subjects if holdout_subjects is None else holdout_subjects
    npop = popsize * len(ps)
    npop = 1 << (npop - 1).bit_length()  # scipy rounds a Sobol population up to 2^m
    b, sec = budget.cohort(subjects, sc.sim, chunk, runs=npop)
    sec = sec * (maxiter + 1) + budget.cohort(hn, sc.sim, chunk, runs=2)[1]
    budget.check("--popsize", f"{(maxiter + 1) * npop} cohorts of {subjects:,} subjects x "
                              f"{sc.sim.duration_s:g} s (and 2 held-out ones)",
                 bytes_=b, seconds=sec)
    spec = preflight(ChunkTask(scenario=scenario, overrides=tuple(overrides), seed=seed,
                               engine=engine, variation=variation))
    names = metric_names(spec.plant.n_q)
    for m in (obj, *(c.metric for c in cons)):
        if m not in names:
            raise ConfigError("--objective" if m == obj else "--constraint",
                              f"{m!r} is not a metric of this plant; it has "
                              f"{', '.join(names)}")
    if checked is not None:
        checked()

    def to_gains(z):
        return {p.name: float(10 ** zi if p.log else zi) for p, zi in zip(ps, z)}

    def score(table) -> float:
        v = aggregate(table[obj], "mean")
        if not np.isfinite(v) or np.any(table["status"] != "completed"):
            return PENALTY
        return v + PENALTY * sum(c.violation(aggregate(table[c.metric], c.agg)) for c in cons)

    client = cluster = None
    if backend == "dask":
        from nmes.cohort.runner import dask_client

        client, cluster = dask_client(scheduler)
    failure: list[BaseException] = []
    bar = tqdm(total=(maxiter + 1) * npop, unit="candidate", desc="tune",
               disable=not progress, leave=False)
    history = []

    def f(Z):
        Z = np.atleast_2d(Z.T).T if Z.ndim == 1 else Z
        gs = [to_gains(Z[:, j]) for j in range(Z.shape[1])]
        try:
            tabs = evaluate(scenario, overrides, gs, subjects=subjects, seed=seed, chunk=chunk,
                            backend=backend, client=client, engine=engine,
                            variation=variation)
        except BaseException as exc:  # scipy would wrap it in RuntimeError: keep it
            failure.append(exc)
            raise
        out = np.array([score(t) for t in tabs])
        history.extend({"gains": g, "score": float(s)} for g, s in zip(gs, out))
        bar.update(len(gs))
        return out

    bounds = [(np.log10(p.lo), np.log10(p.hi)) if p.log else (p.lo, p.hi) for p in ps]
    # The defaults join the initial population (when inside the bounds), so the search
    # result is never worse than the defaults on the search cohort.
    z0 = np.array([np.log10(defaults[p.name]) if p.log and defaults[p.name] > 0
                   else defaults[p.name] for p in ps])
    inside = all(lo <= z <= hi for z, (lo, hi) in zip(z0, bounds))
    stopped = True
    try:
        try:
            res = optimize.differential_evolution(
                f, bounds, vectorized=True, updating="deferred", maxiter=maxiter,
                popsize=popsize, polish=False, seed=seed, tol=1e-3, init="sobol",
                x0=z0 if inside else None,
            )
        except RuntimeError:
            if failure:
                raise failure[0] from None
            raise
        best = to_gains(res.x)
        tabs = evaluate(scenario, overrides, [best, defaults], subjects=hn, seed=hs,
                        chunk=chunk, backend=backend, client=client, engine=engine,
                        variation=variation)
        stopped = False
    finally:
        bar.close()
        if client is not None:
            from nmes.cohort.runner import close_dask

            close_dask(client, cluster, interrupted=stopped)
    tb, td = tabs
    a, b = np.asarray(tb[obj], float), np.asarray(td[obj], float)
    ok = np.isfinite(a) & np.isfinite(b)
    t = stats.ttest_rel(a[ok], b[ok], alternative="less") if ok.sum() > 1 else None
    summary = {k: {"best": aggregate(tb[k], "mean"), "defaults": aggregate(td[k], "mean"),
                   "best_sd": _sd(tb[k]), "defaults_sd": _sd(td[k])} for k in names}
    return {
        "scenario": sc.name, "objective": obj, "subject": subject,
        "constraints": [f"{c.agg}({c.metric}){c.op}{c.value:g}" for c in cons],
        "search": {"subjects": subjects, "seed": seed, "evaluations": len(history),
                   "best_score": float(res.fun), "params": list(params),
                   "trial_variation": variation},
        "best_gains": best, "default_gains": defaults,
        "holdout": {"subjects": hn, "seed": hs, "metrics": summary,
                    "constraints": {f"{c.agg}({c.metric}){c.op}{c.value:g}": {
                        "best": aggregate(tb[c.metric], c.agg),
                        "defaults": aggregate(td[c.metric], c.agg)} for c in cons},
                    "paired_t_less": None if t is None else
                    {"statistic": float(t.statistic), "p_value": float(t.pvalue)},
                    "completed": {"best": int(np.sum(tb["status"] == "completed")),
                                  "defaults": int(np.sum(td["status"] == "completed"))}},
        "history": history,
    }
