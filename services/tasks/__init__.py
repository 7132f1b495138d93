"""The registry of task kinds. Each kind lives in its own module and is imported on first use."""

from __future__ import annotations

import importlib

from services.tasks.base import NotLanded, TaskKind

# kind name -> module that defines `KIND: TaskKind`
_MODULES = {
    "docking": "services.tasks.docking",
    "reaching": "services.tasks.reaching",
    "categorization": "services.tasks.categorization",
}
KIND_NAMES = tuple(_MODULES)


class UnknownKind(KeyError):
    pass


def get_kind(name: str) -> TaskKind:
    """The TaskKind for `name`; UnknownKind if no such kind, NotLanded if not implemented yet."""
    if name not in _MODULES:
        raise UnknownKind(name)
    try:
        module = importlib.import_module(_MODULES[name])
    except ModuleNotFoundError as exc:
        if exc.name == _MODULES[name]:
            raise NotLanded(f"the {name!r} task kind has not landed yet") from exc
        raise
    kind = getattr(module, "KIND", None)
    if kind is None:
        raise NotLanded(f"the {name!r} task kind has not landed yet")
    return kind


__all__ = ["KIND_NAMES", "NotLanded", "TaskKind", "UnknownKind", "get_kind"]
