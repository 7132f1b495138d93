"""`enact experiment ...` and `enact dataset ...` commands.

Each module here defines `register(groups: CommandGroups) -> None`, which adds its Typer commands.
Modules keep heavy imports (torch, pybullet) inside the command functions so that `enact --help`
stays fast.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

import typer

MODULES = ("docking_cli", "docking_service", "reaching", "rnnpb", "categorize")


@dataclass
class CommandGroups:
    experiment: typer.Typer
    dataset: typer.Typer


def register_all(groups: CommandGroups) -> None:
    for name in MODULES:
        qualified = f"{__name__}.{name}"
        try:
            module = importlib.import_module(qualified)
        except ModuleNotFoundError as exc:
            if exc.name == qualified:  # that experiment has not landed yet
                continue
            raise
        module.register(groups)
