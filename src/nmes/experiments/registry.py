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

import importlib
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from nmes.errors import ConfigError

SECTIONS = ("plant", "controller", "reference", "sensor", "disturbance")
_COMPONENTS: dict[str, dict[str, tuple[type[BaseModel], Callable]]] = {s: {} for s in SECTIONS}


class Strict(BaseModel):
    """Base for configuration models: unknown keys are errors, values are finite."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def register_component(section: str, kind: str, model: type[BaseModel], factory: Callable):
    """Register ``kind`` for ``section``: ``model`` validates, ``factory(cfg, ctx)`` builds."""
    if section not in _COMPONENTS:
        raise KeyError(f"unknown section {section!r}; sections are {SECTIONS}")
    _COMPONENTS[section][kind] = (model, factory)


def component_kinds(section: str) -> list[str]:
    _load_catalogs()
    return sorted(_COMPONENTS[section])


class SimConfig(Strict):
    dt_s: float = Field(gt=0, le=1.0, description="control sample period, s")
    duration_s: float = Field(gt=0, le=86400, description="trial length, s")
    integration_step_s: float | None = Field(default=None, gt=0, description="RK4 step, s")
    input_delay_s: float | Literal["emd"] = Field(
        default=0.0, description="physical input delay, s; 'emd' draws one per subject "
        "from the frequency-dependent electromechanical-delay model of ch. 5.5")
    settle_s: float = Field(default=4.0, ge=0, description="start of steady state, s")
    input_limit: list[float] | None = Field(default=None, description="|u| bounds per input")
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
        if self.duration_s < self.dt_s:
            raise ValueError("duration_s must be at least one sample period dt_s")
        return self


class StimulationConfig(Strict):
    frequency_hz: float = Field(default=30.0, gt=0, le=1000)
    pulse_width_us: float = Field(default=100.0, gt=0, le=1000)
    amplitude_v: float = Field(default=0.0, ge=0, le=500)
    variable: Literal["amplitude", "pulse_width"] = "amplitude"
    lower: float = Field(default=10.0, ge=0, description="lower limit while stimulating")
    upper: float = Field(default=90.0, gt=0, le=1000, description="upper cap")

    @model_validator(mode="after")
    def _order(self):
        if self.lower > self.upper:
            raise ValueError(f"lower ({self.lower}) must not exceed upper ({self.upper})")
        return self


class MetricsConfig(Strict):
    settle_s: float | None = Field(default=None, ge=0)


class Scenario(Strict):
    """A fully validated scenario; sections hold their kind's validated model."""

    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True)
    name: str
    title: str = ""
    mirrors: str = ""
    chapter: int = Field(default=0, ge=0, le=7)
    description: str = ""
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

_CATALOGS = ("nmes.experiments.components", "nmes.experiments.catalog_ch3_6",
             "nmes.experiments.catalog_hybrid")
_loaded = False


def _load_catalogs():
    global _loaded
    if _loaded:
        return
    for mod in _CATALOGS:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise
    _loaded = True


def scenario_dir():
    return resources.files("nmes.experiments") / "scenarios"


def list_scenarios() -> list[dict]:
    """Built-in scenarios: name, mirrors, title, chapter (sorted by chapter, name)."""
    out = []
    for f in scenario_dir().iterdir():
        if f.name.endswith(".toml"):
            raw = tomllib.loads(f.read_text())
            if "extends" in raw:
                raw = load_raw(raw["name"])
            out.append(
                {
                    "name": raw.get("name", f.name[:-5]),
                    "mirrors": raw.get("mirrors", ""),
                    "title": raw.get("title", ""),
                    "chapter": raw.get("chapter", 0),
                }
            )
    return sorted(out, key=lambda r: (r["chapter"], r["name"]))


def _merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for k, v in top.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict) and v.get("kind", out[k].get(
                "kind")) == out[k].get("kind"):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def load_raw(name_or_path: str, _depth: int = 0) -> dict:
    """Raw scenario data from a built-in name or a TOML file path.

    A scenario may say ``extends = "other-name"``: it is then the other scenario with
    this file's values laid over it (a section with a different ``kind`` replaces the
    base section whole).
    """
    raw = _load_raw_file(name_or_path)
    base = raw.pop("extends", None)
    if base is None:
        return raw
    if _depth > 8 or not isinstance(base, str):
        raise ConfigError("extends", "must name a scenario (and not form a cycle)")
    return _merge(load_raw(base, _depth + 1), raw)


def _load_raw_file(name_or_path: str) -> dict:
    p = Path(name_or_path)
    if p.suffix == ".toml" and p.exists():
        try:
            return tomllib.loads(p.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError("scenario", f"{p} is not valid TOML ({exc})") from None
    names = {}
    for f in scenario_dir().iterdir():
        if f.name.endswith(".toml"):
            names[tomllib.loads(f.read_text()).get("name", f.name[:-5])] = f
    if name_or_path not in names:
        raise ConfigError(
            "scenario",
            f"unknown scenario {name_or_path!r}; built-in ones are: {', '.join(sorted(names))}"
            " (or give a path to a .toml file)",
        )
    return tomllib.loads(names[name_or_path].read_text())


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
        if "=" not in item:
            raise ConfigError("--set", f"expected KEY=VALUE, got {item!r}")
        key, text = item.split("=", 1)
        parts = key.strip().split(".")
        if not all(parts):
            raise ConfigError("--set", f"malformed key {key!r}")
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
    if kind not in kinds:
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
        if kind not in kinds:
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
    return validate_scenario(apply_overrides(load_raw(name_or_path), overrides))


# ----------------------------------------------------------------------------- building


@dataclass(frozen=True, slots=True, kw_only=True)
class BuildContext:
    batch: int
    seed: int
    rngs: list  # one numpy Generator per subject (SeedSequence children)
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
        from nmes.sim.loop import simulate

        return simulate(
            self.plant,
            self.controller,
            self.reference,
            dt=self.dt,
            duration_s=self.duration_s,
            integration_step_s=self.integration_step_s,
            input_delay_s=self.input_delay_s,
            stimulation=self.stimulation,
            sensor=self.sensor,
            disturbance=self.disturbance,
            x0=self.x0,
            batch=self.batch,
            seed=self.seed,
            input_limit=self.input_limit,
            limit_policy=self.limit_policy,
            progress=progress,
        )


def build(scenario: Scenario, *, batch: int = 1, seed: int = 0, plant=None) -> Built:
    """Instantiate a scenario's components. ``plant`` overrides the scenario's (cohorts)."""
    from nmes.sim.loop import subject_rngs
    from nmes.stimulation import Stimulation

    _load_catalogs()
    sim = scenario.sim
    # Separate streams for the build (disturbance draws) and the run (sensor noise).
    build_seed = int(np.random.SeedSequence([seed, 1]).generate_state(1)[0])
    ctx = BuildContext(batch=batch, seed=seed, rngs=subject_rngs(build_seed, batch), dt=sim.dt_s,
                       scenario=scenario)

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


def _asdict(ctx: BuildContext) -> dict:
    return {k: getattr(ctx, k) for k in BuildContext.__slots__}
