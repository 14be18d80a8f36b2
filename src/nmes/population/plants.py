"""Populations of the chapter 5 and 6 plants: robots and state-delayed plants that
differ from their nominal model as built and identified instances do.

A member is one plant (there are no legs): member i of a population with seed s draws
every parameter from ``SeedSequence(s, spawn_key=(i,))``, one standard normal per
parameter in the order of the table, so ``generate_members(1, seed=s, first=i)`` is
member i alone and a cohort split into chunks is the same cohort (as for the knee,
:mod:`nmes.population.subjects`).

Each table entry is ``field: (law, spread, unit, source)``: ``lognormal`` multiplies the
nominal value by exp(N(0, sigma)) with sigma from the coefficient of variation
``spread``; ``normal`` adds N(0, spread) in the field's unit. Status words as in
docs/parameters.md. The input delay of the robot experiments is the experiment's
(an imposed communication delay, ch. 5.4), and the state delay tau of (6-43) fixes the
length of the history the engine keeps, so neither varies between members: the
population tests the controller against the plant, at the scenario's delay.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from nmes.errors import ConfigError

Table = dict[str, tuple[str, float, str, str]]

# Two-link direct-drive robot of (5-1) (TwoLinkParams). The dissertation gives one
# robot; these spreads stand for what identification of such a robot leaves uncertain.
ROBOT: Table = {
    "p1": ("lognormal", 0.10, "kg_m2",
           "link-1 inertia term of M(q): identified values of direct-drive arms differ "
           "about 10 % from CAD (payload, cabling) [guess]"),
    "p2": ("lognormal", 0.10, "kg_m2", "link-2 inertia term [guess]"),
    "p3": ("lognormal", 0.10, "kg_m2", "coupling inertia term [guess]"),
    "fd1": ("lognormal", 0.30, "N_m_s", "viscous friction, link 1: varies with temperature "
                                        "and wear [guess]"),
    "fd2": ("lognormal", 0.30, "N_m_s", "viscous friction, link 2 [guess]"),
    "fs1": ("lognormal", 0.30, "N_m", "static (tanh) friction, link 1 [guess]"),
    "fs2": ("lognormal", 0.30, "N_m", "static (tanh) friction, link 2 [guess]"),
}

# The state-delayed example (6-43) (Example643). RISE + DCAL is built for unknown
# parameters: the population varies them around the printed values, keeping the sign
# of the input gain b (the control direction the design assumes known).
PLANT_643: Table = {
    "a_f": ("normal", 0.10, "1", "coefficient of f = a_f sin x1, printed 0.5 [guess]"),
    "a_g1": ("normal", 0.05, "1", "coefficient of x1(t - tau)^2 in g, printed 0.2 [guess]"),
    "a_g2": ("normal", 0.05, "1", "coefficient of cos x2 in g, printed 0.1 [guess]"),
    "d_amp": ("lognormal", 0.30, "1", "amplitude of d = 0.1 sin t [guess]"),
    "b": ("lognormal", 0.20, "1", "input gain, printed 1, kept positive [guess]"),
}


def _sigma(cv: float) -> float:
    return float(np.sqrt(np.log1p(cv * cv)))


@dataclass(frozen=True, slots=True, kw_only=True)
class Members:
    """Members ``first .. first + n - 1`` as structure-of-arrays, shape (n,).

    ``params`` holds a (n,) array per varied field (plug into the plant's parameter
    dataclass with :meth:`overrides`), ``delay_s`` the input delay of each member
    (the scenario's), ``units`` the unit of each field for the table columns.
    """

    seed: int
    subject: np.ndarray  # (n,) member index
    params: dict
    units: dict
    delay_s: np.ndarray
    kind: str  # what a member is, for messages and the summary ("robot", "plant")

    @property
    def size(self) -> int:
        return int(self.subject.size)

    def overrides(self) -> dict:
        return dict(self.params)

    def columns(self) -> dict:
        out = {"subject": self.subject}
        for k, v in self.params.items():
            out[f"{k}_{self.units[k]}"] = v
        out["delay_s"] = self.delay_s
        return out


def generate_members(n: int, *, seed: int, first: int = 0, nominal, table: Table,
                     delay_s: float = 0.0, kind: str = "plant") -> Members:
    """Members ``first .. first + n - 1`` of the population with this seed, drawn around
    the dataclass ``nominal`` with the spreads of ``table``."""
    if n < 1:
        raise ConfigError("--subjects", f"must be >= 1 (got {n})")
    if first < 0:
        raise ConfigError("first", f"must be >= 0 (got {first})")
    names = tuple(table)
    z = np.empty((n, len(names)))
    for j, i in enumerate(range(first, first + n)):
        z[j] = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(i),))
                                     ).standard_normal(len(names))
    params = {}
    for c, name in enumerate(names):
        law, spread, _, _ = table[name]
        x0 = float(getattr(nominal, name))
        if law == "lognormal":
            params[name] = x0 * np.exp(_sigma(spread) * z[:, c])
        elif law == "normal":
            params[name] = x0 + spread * z[:, c]
        else:  # pragma: no cover - a table entry names a law we do not draw
            raise ValueError(f"unknown law {law!r} for {name}")
    return Members(seed=seed, subject=np.arange(first, first + n), params=params,
                   units={k: table[k][2] for k in names},
                   delay_s=np.full(n, float(delay_s)), kind=kind)


def replace_params(obj, members: Members):
    """``obj`` (a parameter dataclass) with the members' (n,) arrays in its fields."""
    return dataclasses.replace(obj, **members.overrides())


def population_for(plant):
    """``(table, kind, get, put)`` for a plant whose members this module draws:
    ``get(plant)`` the nominal parameter dataclass, ``put(plant, params)`` the plant
    with them; None for a plant without a population here (the knee has its own)."""
    from nmes.plants.delayed import Example643, StateDelayedPlant
    from nmes.plants.two_link import TwoLinkPlant

    if isinstance(plant, TwoLinkPlant):
        return (ROBOT, "robot", lambda p: p.params,
                lambda p, v: dataclasses.replace(p, params=v))
    if isinstance(plant, StateDelayedPlant) and isinstance(plant.dynamics, Example643):
        return (PLANT_643, "plant", lambda p: p.dynamics,
                lambda p, v: dataclasses.replace(p, dynamics=v))
    return None
