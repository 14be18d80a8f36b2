"""The dissertation's tables and figures (ch. 3-6) as runnable studies on virtual subjects.

    from nmes.experiments.studies import list_studies, get_study
    list_studies()            # [{"name", "mirrors", "title", "chapter"}, ...]

``nmes reproduce [STUDY ... | all]`` runs them (:mod:`nmes.experiments.reproduce_cli`).
"""

from __future__ import annotations

import functools
import tomllib
from collections.abc import Callable
from pathlib import Path

from nmes.errors import ConfigError
from nmes.experiments.studies.base import Claim, Row, Study, StudyOutput, Trial

__all__ = ["Claim", "Row", "Study", "StudyOutput", "Trial", "get_study", "list_studies",
           "register", "all_studies"]

_REGISTRY: dict[str, Study] = {}


CATALOG = Path(__file__).with_name("catalog.toml")


@functools.cache
def catalog() -> dict[str, dict]:
    """The studies' catalogue (catalog.toml): name -> chapter, mirrors, title and
    description, in the dissertation's order."""
    return tomllib.loads(CATALOG.read_text("utf-8"))


def register(name: str, trials: Callable[[], list[Trial]],
             analyze: Callable[[dict[str, dict]], StudyOutput]) -> Study:
    """Register the code that runs study ``name``; what it mirrors, its title and its
    description come from the catalogue."""
    if name in _REGISTRY:
        raise ValueError(f"study {name!r} registered twice")
    if name not in catalog():
        raise ValueError(f"study {name!r} is not in {CATALOG.name}")
    study = Study(name=name, trials=trials, analyze=analyze, **catalog()[name])
    _REGISTRY[name] = study
    return study


def _load():
    """Register the studies. Explicit imports (as dm_control's suite does): a chapter
    that fails to import is an error, never silently absent. The chapters import this
    package (``register``), hence the import here rather than at the top."""
    from nmes.experiments.studies import ch3, ch4, ch5, ch6  # noqa: F401


def all_studies() -> list[Study]:
    """Registered studies in the dissertation's order (chapter, then registration)."""
    _load()
    order = {n: i for i, n in enumerate(_REGISTRY)}
    return sorted(_REGISTRY.values(), key=lambda s: (s.chapter, order[s.name]))


def list_studies() -> list[dict]:
    return [{"name": s.name, "mirrors": s.mirrors, "title": s.title, "chapter": s.chapter}
            for s in all_studies()]


def get_study(name: str) -> Study:
    _load()
    if name not in _REGISTRY:
        raise ConfigError("study", f"unknown study {name!r}; allowed: all, "
                          f"{', '.join(s.name for s in all_studies())}")
    return _REGISTRY[name]
