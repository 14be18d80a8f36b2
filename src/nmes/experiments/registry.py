"""Scenarios are data: named, validated, overridable from the command line.

A scenario is a TOML file in ``scenarios/`` (or any path) with the sections

    name, title, mirrors, chapter, description    (top level)
    [sim]          dt_s, duration_s, integration_step_s, input_delay_s, settle_s, ...
    [plant]        kind = "knee" | ...            (+ that kind's parameters)
    [controller]   kind = "rise" | ...
    [reference]    kind = "sines" | "steps"
    [stimulation]  frequency_hz, pulse_width_us, lower, upper   (optional)
    [sensor]       kind = "ideal" | "encoder"
    [disturbance]  kind = "none" | "spasticity"

Each section's ``kind`` selects a pydantic model registered with
:func:`register_component`; unknown keys, wrong types and out-of-range values are
refused with a one-line :class:`nmes.errors.ConfigError` naming the field.
``--set section.key=value`` overrides are applied to the raw data before validation,
so they are checked exactly like the file.
"""

from __future__ import annotations

import dataclasses
import functools
import re
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, model_validator

from nmes.errors import ConfigError
from nmes.io.inputs import read_small
from nmes.stimulation import Stimulation

SECTIONS = ("plant", "controller", "reference", "sensor", "disturbance")
_COMPONENTS: dict[str, dict[str, tuple[type[BaseModel], Callable]]] = {s: {} for s in SECTIONS}


class Strict(BaseModel):
    """Base for configuration models: unknown keys are errors, values are finite, and
    types are strict: ``true`` is not the number 1.0, the string ``"20"`` is not 20
    (an integer is accepted where a float is expected)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


def dataclass_fields(cls, spec: dict[str, dict]) -> dict:
    """Pydantic field definitions for the fields of dataclass ``cls`` named in ``spec``:
    the type and default come from the dataclass (so defaults live in one place), the
    bounds and description from ``spec`` (``type`` there overrides the type)."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    out = {}
    for name, kw in spec.items():
        f, kw = fields[name], dict(kw)
        typ = kw.pop("type", None)
        if f.default is not dataclasses.MISSING:
            out[name] = (typ or type(f.default), Field(default=f.default, **kw))
        else:
            out[name] = (typ or float, Field(**kw))
    return out


def register_component(section: str, kind: str, model: type[BaseModel], factory: Callable):
    """Register ``kind`` for ``section``: ``model`` validates, ``factory(cfg, ctx)`` builds."""
    if section not in _COMPONENTS:
        raise KeyError(f"unknown section {section!r}; sections are {SECTIONS}")
    _COMPONENTS[section][kind] = (model, factory)


def component_kinds(section: str) -> list[str]:
    _load_catalogs()
    return sorted(_COMPONENTS[section])


MAX_SUBSTEPS = 100_000  # RK4 steps per control sample


class SimConfig(Strict):
    dt_s: float = Field(ge=1e-6, le=1.0, description="control sample period, s")
    duration_s: float = Field(gt=0, le=86400, description="trial length, s")
    integration_step_s: float | None = Field(default=None, gt=0, description="RK4 step, s")
    input_delay_s: float | Literal["emd"] = Field(
        default=0.0, description="physical input delay, s; 'emd' draws one per subject "
        "from the frequency-dependent electromechanical-delay model of ch. 5.5")
    settle_s: float = Field(default=4.0, ge=0, description="start of steady state, s")
    input_limit: list[Annotated[float, Field(gt=0)]] | None = Field(
        default=None, min_length=1, max_length=16, description="|u| bounds per input (> 0)")
    limit_policy: Literal["abort", "saturate"] = "abort"

    @model_validator(mode="after")
    def _multiple(self):
        if self.input_delay_s != "emd" and not 0 <= self.input_delay_s <= 5.0:
            raise ValueError(
                f"input_delay_s must be in [0, 5] s or 'emd' (got {self.input_delay_s})"
            )
        h = self.integration_step_s or self.dt_s
        k = self.dt_s / h
        if abs(k - round(k)) > 1e-9 * max(1.0, k) or round(k) < 1:
            raise ValueError(
                "dt_s must be an integer multiple of integration_step_s "
                f"(got dt_s={self.dt_s}, integration_step_s={h})"
            )
        if k > MAX_SUBSTEPS:  # (a 1e-300 s step: more substeps than an int64 counts)
            raise ValueError(f"integration_step_s must be at least dt_s / {MAX_SUBSTEPS:,} "
                             f"(got {h:g} s: {k:.3g} RK4 steps per sample)")
        if self.duration_s < self.dt_s:
            raise ValueError("duration_s must be at least one sample period dt_s")
        if self.input_delay_s != "emd":
            # The delay line holds whole samples: a delay between two would be rounded
            # while the manifest kept the number the user gave.
            n = self.input_delay_s / self.dt_s
            if abs(n - round(n)) > 1e-6:
                raise ValueError(
                    f"input_delay_s must be a multiple of dt_s = {self.dt_s:g} s (got "
                    f"{self.input_delay_s:g} s = {n:.4g} samples)")
            if self.input_delay_s >= self.duration_s:
                raise ValueError(f"input_delay_s ({self.input_delay_s:g} s) must be shorter "
                                 f"than the trial (duration_s = {self.duration_s:g} s)")
        return self


class StimulationConfig(create_model("_StimulationBase", __base__=Strict, **dataclass_fields(
        Stimulation, {
            "frequency_hz": {"gt": 0, "le": 1000, "description": "Hz"},
            "pulse_width_us": {"gt": 0, "le": 1000, "description": "us"},
            "amplitude_v": {"ge": 0, "le": 500, "description": "V"},
            "variable": {"type": Literal["amplitude", "pulse_width"]},
            "lower": {"ge": 0, "description": "lower limit while stimulating"},
            "upper": {"gt": 0, "le": 1000, "description": "upper cap"},
        }))):
    """The stimulation section; defaults are :class:`nmes.stimulation.Stimulation`'s."""

    @model_validator(mode="after")
    def _order(self):
        if self.lower > self.upper:
            raise ValueError(f"lower ({self.lower}) must not exceed upper ({self.upper})")
        return self


class MetricsConfig(Strict):
    settle_s: float | None = Field(default=None, ge=0)


class Scenario(Strict):
    """A fully validated scenario; sections hold their kind's validated model."""

    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True,
                              strict=True)
    # The name becomes part of folder names: no path separators, no leading dot.
    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9._+-]*$", max_length=100)
    title: str = Field(default="", max_length=500)
    mirrors: str = Field(default="", max_length=200)
    chapter: int = Field(default=0, ge=0, le=7)
    description: str = Field(default="", max_length=10_000)
    sim: SimConfig
    plant: Any
    controller: Any
    reference: Any
    stimulation: StimulationConfig | None = None
    sensor: Any = None
    disturbance: Any = None

    def to_dict(self) -> dict:
        out = {}
        for k in type(self).model_fields:
            v = getattr(self, k)
            out[k] = v.model_dump() if isinstance(v, BaseModel) else v
        return out


# ----------------------------------------------------------------------------- loading


def _load_catalogs():
    """Register the built-in components. Explicit imports (as dm_control's suite does):
    a catalog that fails to import is an error, never silently absent. They import this
    module, hence the import here rather than at the top."""
    from nmes.experiments import catalog_ch3_6, catalog_hybrid, components  # noqa: F401


def scenario_dir():
    return resources.files("nmes.experiments") / "scenarios"


def list_scenarios() -> list[dict]:
    """Built-in scenarios: name, mirrors, title, chapter (sorted by chapter, name)."""
    out = []
    for name in _builtin_files():
        raw = load_raw(name)
        out.append({"name": raw["name"], "mirrors": raw.get("mirrors", ""),
                    "title": raw.get("title", ""), "chapter": raw.get("chapter", 0)})
    return sorted(out, key=lambda r: (r["chapter"], r["name"]))


@functools.cache
def _builtin_files() -> dict:
    """Built-in scenario name -> its file (read once per process)."""
    names = {}
    for f in scenario_dir().iterdir():
        if f.name.endswith(".toml"):
            names[tomllib.loads(f.read_text()).get("name", f.name[:-5])] = f
    return names


def _merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for k, v in top.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict) and v.get("kind", out[k].get(
                "kind")) == out[k].get("kind"):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


# What a scenario says about itself is never inherited: a file that extends
# rise-dual-period with another load is not "Table 3-2".
METADATA = ("name", "title", "mirrors", "chapter", "description")
MAX_EXTENDS = 8


def load_raw(name_or_path: str, _depth: int = 0, _base: Path | None = None,
             _by: str | None = None) -> dict:
    """Raw scenario data from a built-in name or a TOML file path.

    A scenario may say ``extends = "other"`` (a built-in name, or a .toml path relative to
    the extending file's folder): it is then the other scenario with this file's values
    laid over it (a section with a different ``kind`` replaces the base section whole).
    Name, title, mirrors, chapter and description come from this file only; a file
    without ``name`` is named after the file.
    """
    raw, where = _load_raw_file(name_or_path, _base, _by)
    base = raw.pop("extends", None)
    if base is None:
        return raw
    if not isinstance(base, str) or not base:
        raise ConfigError("extends", f"must name a scenario or a .toml file (in {where})")
    if _depth >= MAX_EXTENDS:
        raise ConfigError("extends", f"more than {MAX_EXTENDS} levels of extends (a cycle?) "
                                     f"at {where}")
    here = Path(where).parent if isinstance(where, Path) else None
    merged = _merge(load_raw(base, _depth + 1, here, str(where)), raw)
    for k in METADATA:
        if k in raw:
            merged[k] = raw[k]
        else:
            merged.pop(k, None)
    if "name" not in merged:
        merged["name"] = Path(where).stem if isinstance(where, Path) else str(where)
    return merged


def _looks_like_path(text: str) -> bool:
    # Built-in names have no dots or slashes; anything with a file suffix is a file. A
    # bare name is never looked up on disk: a results folder named after a scenario
    # (``--out rise-dual-period``) would otherwise hide the built-in of that name.
    return ("/" in text or "\\" in text or text.startswith(".")
            or re.search(r"\.[A-Za-z0-9]{1,8}$", text) is not None)


def _exists(p: Path) -> bool:
    try:
        return p.exists()
    except OSError:  # a name too long for the file system, say
        return False


def _load_raw_file(name_or_path: str, base: Path | None, by: str | None) -> tuple[dict, object]:
    """(raw data, where it came from): a Path for files, the name for built-ins."""
    if not isinstance(name_or_path, str) or "\x00" in name_or_path:
        raise ConfigError("scenario", f"not a scenario name or path: {name_or_path!r}")
    via = f" (extended by {by})" if by else ""
    if _looks_like_path(name_or_path):
        p = Path(name_or_path)
        if base is not None and not p.is_absolute():
            p = base / p
        try:
            if not p.exists():
                raise ConfigError("scenario", f"file not found: {p}{via}")
            if p.is_dir():
                raise ConfigError("scenario", f"{p} is a directory, not a .toml file{via}")
            if p.suffix != ".toml":
                raise ConfigError("scenario", f"{p}: a scenario file must end in .toml{via}")
        except OSError as exc:
            raise ConfigError("scenario", f"cannot read {p} ({exc.strerror}){via}") from None
        data = read_small(p, "scenario", via)
        try:
            raw = tomllib.loads(data.decode("utf-8"))
        except UnicodeDecodeError:
            raise ConfigError("scenario", f"{p} is not UTF-8 text{via}") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError("scenario", f"{p} is not valid TOML ({exc}){via}") from None
        if "name" not in raw:
            raw["name"] = p.stem
        return raw, p
    names = _builtin_files()
    if name_or_path not in names:
        here = (base or Path()) / name_or_path
        hint = (f" ({here} is not read as one: a scenario file's name ends in .toml)"
                if _exists(here) else " (or give a path to a .toml file)")
        raise ConfigError(
            "scenario",
            f"unknown scenario {name_or_path!r}{via}; built-in ones are: "
            f"{', '.join(sorted(names))}{hint}",
        )
    return tomllib.loads(names[name_or_path].read_text()), name_or_path


OPTIONAL_SECTIONS = {"sensor": {"kind": "ideal"}, "disturbance": {"kind": "none"},
                     "stimulation": {}}


def parse_value(text: str):
    """A --set value: TOML syntax (numbers, booleans, [lists], "strings"), else a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(raw: dict, overrides: list[str] | None) -> dict:
    """Apply ``section.key=value`` overrides to a copy of ``raw``."""
    import copy

    out = copy.deepcopy(raw)
    for item in overrides or []:
        if not isinstance(item, str):
            raise ConfigError("--set", f"expected KEY=VALUE, got {item!r}")
        if "=" not in item:
            raise ConfigError("--set", f"expected KEY=VALUE, got {item!r}")
        key, text = item.split("=", 1)
        parts = key.strip().split(".")
        if not all(parts):
            raise ConfigError("--set", f"malformed key {key!r}")
        if parts[0] in OPTIONAL_SECTIONS and parts[0] not in out and len(parts) > 1:
            # `nmes show` prints these sections with their defaults: they are settable.
            out[parts[0]] = dict(OPTIONAL_SECTIONS[parts[0]])
        node = out
        for p in parts[:-1]:
            if p not in node or not isinstance(node[p], dict):
                if p in node:
                    raise ConfigError(key, f"{p!r} is not a section")
                top = [k for k, v in out.items() if isinstance(v, dict)]
                raise ConfigError(key, f"unknown section {p!r}; sections are {', '.join(top)}")
            node = node[p]
        node[parts[-1]] = parse_value(text.strip())
    return out


def _fmt_validation(prefix: str, exc: ValidationError) -> ConfigError:
    err = exc.errors()[0]
    # Drop the branch names pydantic adds for union types ("float", "literal['emd']").
    parts = [str(x) for x in err.get("loc", ())]
    parts = [x for x in parts if x not in ("float", "int", "str", "bool") and "[" not in x]
    loc = ".".join(parts)
    field = ".".join(x for x in (prefix, loc) if x)
    msg = err.get("msg", "invalid").removeprefix("Value error, ")
    if err.get("type") == "extra_forbidden":
        msg = "unknown key"
        model = getattr(exc, "_allowed", None)
        if model:
            msg += f"; allowed keys are: {', '.join(model)}"
    elif "input" in err and not isinstance(err["input"], dict):
        msg += f" (got {err['input']!r})"
    return ConfigError(field, msg)


def _validate(model: type[BaseModel], data: Any, prefix: str):
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        exc._allowed = list(model.model_fields)  # type: ignore[attr-defined]
        raise _fmt_validation(prefix, exc) from None


def validate_component(section: str, data: Any, prefix: str, *, exclude=()):
    """Validate one component table (a ``kind`` and its fields), e.g. a controller nested
    in another's configuration; raises ConfigError naming ``prefix``."""
    _load_catalogs()
    if not isinstance(data, dict):
        raise ConfigError(prefix, "must be a table with a 'kind'")
    kinds = {k: v for k, v in _COMPONENTS[section].items() if k not in exclude}
    kind = data.get("kind")
    if not isinstance(kind, str) or kind not in kinds:
        raise ConfigError(".".join(x for x in (prefix, "kind") if x),
                          f"unknown kind {kind!r}; allowed: {', '.join(sorted(kinds))}")
    return _validate(kinds[kind][0], data, prefix)


def build_component(section: str, cfg, ctx):
    """Build a validated component configuration (see :func:`validate_component`)."""
    return _COMPONENTS[section][cfg.kind][1](cfg, ctx)


def validate_scenario(raw: dict) -> Scenario:
    """Validate raw scenario data section by section; raise ConfigError on the first fault."""
    _load_catalogs()
    if not isinstance(raw, dict):
        raise ConfigError("scenario", "must be a table of sections")
    data = dict(raw)
    for section in SECTIONS:
        val = data.get(section)
        if val is None:
            if section in ("plant", "controller", "reference"):
                raise ConfigError(section, "missing section")
            val = {"kind": "ideal" if section == "sensor" else "none"}
        if not isinstance(val, dict):
            raise ConfigError(section, "must be a table with a 'kind'")
        kind = val.get("kind")
        kinds = _COMPONENTS[section]
        if not isinstance(kind, str) or kind not in kinds:
            raise ConfigError(
                f"{section}.kind", f"unknown kind {kind!r}; allowed: {', '.join(sorted(kinds))}"
            )
        data[section] = _validate(kinds[kind][0], val, section)
    for section, model in (("sim", SimConfig), ("stimulation", StimulationConfig)):
        if data.get(section) is not None:
            data[section] = _validate(model, data[section], section)
    if "sim" not in data:
        raise ConfigError("sim", "missing section (dt_s and duration_s are required)")
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        exc._allowed = list(Scenario.model_fields)  # type: ignore[attr-defined]
        raise _fmt_validation("scenario", exc) from None


def get_scenario(name_or_path: str, overrides: list[str] | None = None) -> Scenario:
    """Load, override and validate a scenario."""
    sc = validate_scenario(apply_overrides(load_raw(name_or_path), overrides))
    if sc.sim.settle_s >= sc.sim.duration_s:
        msg = (f"steady state starts at {sc.sim.settle_s:g} s, not inside the "
               f"{sc.sim.duration_s:g} s trial")
        if any(str(o).split("=", 1)[0].strip() == "sim.settle_s" for o in overrides or ()):
            raise ConfigError("sim.settle_s", msg + "; give a value below sim.duration_s")
    return sc


def settle_note(sc: Scenario) -> str | None:
    """Why the steady-state metrics of ``sc`` are empty, or None when they are not."""
    if sc.sim.settle_s >= sc.sim.duration_s:
        return (f"sim.settle_s = {sc.sim.settle_s:g} s is not inside the {sc.sim.duration_s:g}"
                " s trial: no steady-state metrics (set sim.settle_s to get them)")
    return None


def random_elements(sc: Scenario) -> list[str]:
    """The parts of ``sc`` that draw from the seed (empty: every seed gives the same
    numbers)."""
    out = []
    if sc.sim.input_delay_s == "emd":
        out.append("sim.input_delay_s = 'emd'")
    if getattr(sc.disturbance, "kind", "none") != "none":
        out.append(f"disturbance ({sc.disturbance.kind})")
    if getattr(sc.sensor, "noise_deg", 0.0):
        out.append("sensor noise")
    return out


# ----------------------------------------------------------------------------- building


@dataclass(frozen=True, slots=True, kw_only=True)
class BuildContext:
    batch: int
    seed: int
    rngs: Sequence  # one numpy Generator per subject (SeedSequence children), made on use
    dt: float
    plant: Any = None
    reference: Any = None
    scenario: Any = None


@dataclass(frozen=True, slots=True, kw_only=True)
class Built:
    """Everything :func:`nmes.sim.loop.simulate` needs, built from a scenario."""

    scenario: Scenario
    plant: Any
    controller: Any
    reference: Any
    stimulation: Any
    sensor: Any
    disturbance: Any
    dt: float
    duration_s: float
    integration_step_s: float
    input_delay_s: float | np.ndarray  # s, scalar or (B,) per subject
    settle_s: float
    input_limit: Any
    limit_policy: str
    x0: np.ndarray | None
    batch: int
    seed: int

    def simulate(self, progress=None):
        """The scenario's trial; ``extras["metrics"]`` take its steady state from
        ``settle_s`` (a cohort of the scenario does the same)."""
        from nmes.sim.loop import simulate

        kw = {k: getattr(self, k) for k in _SIMULATE_KEYWORDS}
        return simulate(self.plant, self.controller, self.reference, progress=progress, **kw)


# The fields of Built that simulate() takes by keyword, under the same names.
_SIMULATE_KEYWORDS = ("dt", "duration_s", "integration_step_s", "input_delay_s",
                      "stimulation", "sensor", "disturbance", "x0", "batch", "seed",
                      "input_limit", "limit_policy", "settle_s")


def build(scenario: Scenario, *, batch: int = 1, seed: int = 0, plant=None) -> Built:
    """Instantiate a scenario's components. ``plant`` overrides the scenario's (cohorts)."""
    from nmes.sim.loop import LazySubjectRngs

    _load_catalogs()
    sim = scenario.sim
    # Separate streams for the build (disturbance draws) and the run (sensor noise).
    build_seed = int(np.random.SeedSequence([seed, 1]).generate_state(1)[0])
    ctx = BuildContext(batch=batch, seed=seed, rngs=LazySubjectRngs(build_seed, batch),
                       dt=sim.dt_s, scenario=scenario)

    def make(section, ctx):
        cfg = getattr(scenario, section)
        try:
            return _COMPONENTS[section][cfg.kind][1](cfg, ctx)
        except ValueError as exc:
            msg = str(exc)
            named = ":" in msg.split(" ")[0]
            raise ConfigError("", msg if named else f"{section}: {msg}") from None

    # The reference is designed a priori for the scenario's nominal subject: a cohort's
    # plant (with per-subject parameters) shares it, so each subject's run is the same
    # whether it runs alone or in a batch.
    nominal = make("plant", ctx)
    plant = nominal if plant is None else plant
    reference = make("reference", BuildContext(**{**_asdict(ctx), "plant": nominal}))
    ctx = BuildContext(**{**_asdict(ctx), "plant": plant, "reference": reference})
    _check_reference(scenario, nominal, reference)
    if sim.input_limit is not None and len(sim.input_limit) not in (1, nominal.n_u):
        raise ConfigError("sim.input_limit", f"needs 1 or {nominal.n_u} bounds for this plant "
                                             f"(got {len(sim.input_limit)})")
    controller = make("controller", ctx)
    sensor = make("sensor", ctx)
    disturbance = make("disturbance", ctx)
    stim = None
    if scenario.stimulation is not None:
        stim = Stimulation(**scenario.stimulation.model_dump())
    delay = sim.input_delay_s
    if delay == "emd":
        from nmes.plants.emd import EmdParams, subject_delays_s

        freq = stim.frequency_hz if stim is not None else 30.0
        delay = subject_delays_s(EmdParams(), freq, batch=batch, seed=build_seed)
    return Built(
        scenario=scenario,
        plant=plant,
        controller=controller,
        reference=reference,
        stimulation=stim,
        sensor=sensor,
        disturbance=disturbance,
        dt=sim.dt_s,
        duration_s=sim.duration_s,
        integration_step_s=sim.integration_step_s or sim.dt_s,
        input_delay_s=delay,
        settle_s=sim.settle_s,
        input_limit=sim.input_limit,
        limit_policy=sim.limit_policy,
        x0=None,
        batch=batch,
        seed=seed,
    )


# Grid on which a reference is checked: fine enough for the fastest built-in motion.
_CHECK_POINTS = 20_001


def _check_reference(scenario: Scenario, plant, reference) -> None:
    """The reference has the plant's joints and, for the knee, stays between its
    mechanical stops (a physiological range: flexion stop to hyperextension stop)."""
    n = getattr(reference, "n", plant.n_q)
    if n != plant.n_q:
        raise ConfigError("reference.joints", f"must be {plant.n_q} for the {scenario.plant.kind}"
                                              f" plant (got {n})")
    if scenario.plant.kind != "knee":
        return
    t = np.linspace(0.0, scenario.sim.duration_s, _CHECK_POINTS)
    q = reference.sample_many(t)[:, 0, :]
    lo, hi = float(np.min(q)), float(np.max(q))
    stop_lo, stop_hi = float(scenario.plant.stop_flexion), float(scenario.plant.stop_extension)
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo < stop_lo - 1e-9 or hi > stop_hi + 1e-9:
        raise ConfigError("reference", (
            f"the desired knee angle spans {np.rad2deg(lo):.1f} to {np.rad2deg(hi):.1f} deg; "
            f"the knee moves between plant.stop_flexion = {np.rad2deg(stop_lo):.1f} and "
            f"plant.stop_extension = {np.rad2deg(stop_hi):.1f} deg"))


def _asdict(ctx: BuildContext) -> dict:
    return {k: getattr(ctx, k) for k in BuildContext.__slots__}
