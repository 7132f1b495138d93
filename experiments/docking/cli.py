"""CLI of the docking experiments: `enact experiment docking`, `docking-ladder`, `docking-bounds`,
`docking-world` and `docking-aliasing`.

Every flag is generated from a settings model (services/settings_models.py): the task's
`DockingSettings` and the experiment's `DockingProtocol`. A preset (`--preset`, default `enact`;
services/tasks/presets/docking.toml) fills both first, and every flag given on the command line wins.
"""

from __future__ import annotations

import inspect
import json
from pathlib import Path
from typing import Any, Optional

import typer
from pydantic import BaseModel, ConfigDict, Field

from experiments.docking.ladder import LadderProtocol
from experiments.docking.run import DockingProtocol
from services.settings_models import model_command, resolve
from services.tasks.docking.settings import DockingSettings
from services.tasks.presets import DEFAULT_PRESET, PRESET_NAMES

TASK_ONLY = ("starts", "train_episodes")  # the experiment's protocol sets these itself

PRESET_OPTION = inspect.Parameter(
    "preset", inspect.Parameter.KEYWORD_ONLY, annotation=Optional[str],
    default=typer.Option(None, help=f"named settings and protocol: {' or '.join(PRESET_NAMES)} (default "
                                    f"{DEFAULT_PRESET}; services/tasks/presets/docking.toml)"))


class BoundsProtocol(BaseModel):
    """`enact experiment docking-bounds`."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    seed: int = Field(0, ge=0, description="seeds the tabular SARSA runs and their training starts")
    test_trials: int = Field(725, ge=1, description="test starts (those of `experiment docking`, complex)")
    out: Path = Field(Path("results"), description="output directory")


def resolve_run(given: dict[str, Any]) -> tuple[DockingSettings, DockingProtocol, dict[str, Any]]:
    """(settings, protocol, preset entry) from the given flags: the preset's values, then the flags."""
    from services.tasks import get_kind
    from services.tasks.presets import preset_entry

    given = dict(given)
    preset = given.pop("preset", None) or DEFAULT_PRESET
    settings_given = {k: v for k, v in given.items() if k in DockingSettings.model_fields}
    protocol_given = {k: v for k, v in given.items() if k not in settings_given}
    entry = preset_entry(get_kind("docking"), preset, settings_given)
    settings = resolve(DockingSettings, entry["settings"], settings_given)
    protocol = resolve(DockingProtocol, entry["protocol"], protocol_given)
    return settings, protocol, {k: entry[k] for k in ("name", "entry", "figure", "command")}


def run_command(given: dict[str, Any]) -> dict[str, Any]:
    settings, protocol, preset = resolve_run(given)
    if protocol.through_services:
        from experiments.docking.through_services import run_through_services

        result = run_through_services(settings, protocol, preset)
    else:
        from experiments.docking.run import run_docking

        result = run_docking(settings, protocol, preset)
    typer.echo(
        f"{result['tag']}: {result['test_successes']}/{result['test_trials']} test trials succeeded "
        f"({100 * result['test_success_rate']:.1f} %) after {result['train_trials']} training trials, "
        f"preset {preset['name']}/{preset['entry']}, seed {protocol.seed}; {result['wall_seconds']:.0f} s wall")
    for path in result.get("files") or [result["json"], *result.get("figures", {}).values()]:
        typer.echo(f"  wrote {path}")
    return result


def register(groups) -> None:
    def bounds(given: dict[str, Any]) -> None:
        from experiments.docking.bounds import run_bounds

        protocol = resolve(BoundsProtocol, given)
        typer.echo(json.dumps(run_bounds(protocol.seed, protocol.test_trials, protocol.out), indent=2))

    def world(given: dict[str, Any]) -> None:
        from experiments.docking.world_facts import WorldFactsProtocol, run_world_facts
        from sim.docking_config import DockingWorldConfig

        config = resolve(DockingWorldConfig, {k: v for k, v in given.items() if k in DockingWorldConfig.model_fields})
        protocol = resolve(WorldFactsProtocol, {k: v for k, v in given.items() if k not in DockingWorldConfig.model_fields})
        typer.echo(json.dumps(run_world_facts(config, protocol), indent=2))

    from experiments.docking.world_facts import WorldFactsProtocol
    from sim.docking_config import DockingWorldConfig

    model_command(groups.experiment, "docking-world", [WorldFactsProtocol, DockingWorldConfig], world,
                  "What a docking world (variant) offers without the learner: random-walk and oracle success, "
                  "what the input shows of the landmark by distance.")
    model_command(groups.experiment, "docking-bounds", [BoundsProtocol], bounds,
                  "Upper bounds without the vision learner: a true-pose oracle and tabular SARSA on pose bins.")
    def ladder(given: dict[str, Any]) -> None:
        from experiments.docking.ladder import run_ladder

        summary = run_ladder(resolve(LadderProtocol, given), echo=typer.echo)
        typer.echo(summary["table"])
        typer.echo(f"  wrote {summary['json']}")

    model_command(groups.experiment, "docking-ladder", [LadderProtocol], ladder,
                  "From the thesis's settings to the enact preset, one deviation a rung "
                  "(experiments/docking/ladder.toml), each rung on held-out starts over several seeds.")
    def aliasing(given: dict[str, Any]) -> None:
        from experiments.docking.aliasing import AliasingProtocol, run_aliasing

        try:
            report = run_aliasing(resolve(AliasingProtocol, given))
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from None
        replay = {k: v for k, v in (report["test_replay"] or {}).items() if k != "failed_traces"} or None
        typer.echo(json.dumps({"summary": report["summary"], "test_replay": replay,
                               "aliased_probe": report["aliased_probe"]}, indent=2))
        typer.echo(f"  wrote {report['json']}")

    from experiments.docking.aliasing import AliasingProtocol

    model_command(groups.experiment, "docking-aliasing", [AliasingProtocol], aliasing,
                  "What a finished docking run's network makes of the aliasing pose: each failure's view beside "
                  "its on-line twin's, and greedy episodes from aliased starts.")
    model_command(groups.experiment, "docking", [DockingProtocol, DockingSettings], run_command,
                  "Docking by vision (thesis Ch. 3): train, test on the fixed test starts, write JSON and figures.",
                  extra=[PRESET_OPTION], exclude=TASK_ONLY)
