"""The dissertation's tables and figures (ch. 3-6) as runnable studies on virtual subjects.

    from nmes.experiments.studies import list_studies, get_study
    list_studies()            # [{"name", "mirrors", "title", "chapter"}, ...]

``nmes reproduce [STUDY ... | all]`` runs them (:mod:`nmes.experiments.reproduce_cli`).
"""

from __future__ import annotations

import importlib

from nmes.errors import ConfigError
from nmes.experiments.studies.base import Claim, Row, Study, StudyOutput, Trial

__all__ = ["Claim", "Row", "Study", "StudyOutput", "Trial", "get_study", "list_studies",
           "register", "all_studies"]

_REGISTRY: dict[str, Study] = {}
_MODULES = ("ch3", "ch4", "ch5", "ch6")
_loaded = False


def register(study: Study) -> Study:
    if study.name in _REGISTRY:
        raise ValueError(f"study {study.name!r} registered twice")
    _REGISTRY[study.name] = study
    return study


def _load():
    global _loaded
    if _loaded:
        return
    _loaded = True
    for m in _MODULES:
        name = f"nmes.experiments.studies.{m}"
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:  # a chapter not written yet is simply absent
            if exc.name != name:
                raise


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
