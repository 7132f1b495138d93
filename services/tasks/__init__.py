"""The registry of task kinds: one package per kind, `services/tasks/<kind>/`, imported on first use.

A kind is defined once (services/tasks/kind.py): its settings model, its contract, its agent half
and its robot half. The agent service, the simulator service, the control plane and the
experiments all take it from here.
"""

from __future__ import annotations

import importlib

from services.tasks.kind import AgentSide, RobotSide, TaskKind

KIND_NAMES = ("docking", "reaching", "categorization", "gaze")


class UnknownKind(KeyError):
    pass


def get_kind(name: str) -> TaskKind:
    """The TaskKind called `name`; UnknownKind if there is none."""
    if name not in KIND_NAMES:
        raise UnknownKind(name)
    return importlib.import_module(f"services.tasks.{name}").KIND


def all_kinds() -> list[TaskKind]:
    return [get_kind(name) for name in KIND_NAMES]


def warm_up_kinds() -> None:
    """What every kind's agent side runs once before an agent takes robots (TaskKind.warm_up)."""
    for kind in all_kinds():
        if kind.warm_up is not None:
            kind.warm_up()


__all__ = ["KIND_NAMES", "AgentSide", "RobotSide", "TaskKind", "UnknownKind", "all_kinds", "get_kind", "warm_up_kinds"]
