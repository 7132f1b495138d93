"""The `docking` task kind: the Nao walks to the red landmark by camera (thesis Ch. 3).

The robot publishes its top-camera frame on stream `camera` every step and gets `{"action": a}`
back (contract.py). The agent half (agent.py) preprocesses the frame exactly as the in-process
experiment does and holds the docking network; the robot half (robot.py) runs the PyBullet room.
Settings: settings.py; presets: services/tasks/presets/docking.toml, one entry per scenario
(`simple`, `complex`) and for the complex scenario with turn actions (`complex-turns`).
"""

from __future__ import annotations

from typing import Any, Mapping

from services.tasks.docking.contract import CONTRACT
from services.tasks.docking.settings import DockingSettings
from services.tasks.kind import TaskKind


def make_agent(settings: DockingSettings, seed: int):
    from services.tasks.docking.agent import make_agent as build

    return build(settings, seed)


def make_robot(settings: DockingSettings, seed: int, offsets: dict[str, int] | None = None):
    from services.tasks.docking.robot import make_robot as build  # PyBullet: the robot side only

    return build(settings, seed, offsets)


def preset_entry(params: Mapping[str, Any]) -> tuple[str, ...]:
    scenario = params.get("scenario") or "simple"
    return (f"{scenario}-turns", scenario) if params.get("turn_actions") else (scenario,)


def warm_up() -> None:
    from agent.docking import warm_up_compiled as compile_kernels  # numba: only where an agent runs
    from sim.preprocess import warm_up as prepare_preprocessing

    compile_kernels()
    prepare_preprocessing()


KIND = TaskKind(name="docking", contract=CONTRACT, settings=DockingSettings, make_agent=make_agent,
                make_robot=make_robot, preset_entry=preset_entry, description=CONTRACT.description,
                warm_up=warm_up)
