"""The ladder from the thesis's settings to ours: `enact experiment docking-ladder`.

Rung 0 is the `thesis` preset's entry for the scenario; rung k adds the k-th group of keys of
experiments/docking/ladder.toml, with the `enact` preset's values, to rung k - 1; the last rung is
the `enact` preset. Every rung runs `enact experiment docking` on the held-out start set of
`test_seed`, once per learner seed, into <out>/<scenario>-r<k>-s<seed>/.

A run whose JSON is already in its folder with the same settings and protocol is reused, not run
again, so the ladder resumes after an interruption and can take in runs made with the same flags
by hand (`enact experiment docking --preset thesis --scenario S --seed K --test-seed N ...`). A
folder with another run in it is run again.

Writes <out>/docking-ladder-<scenario>-heldout<N>.json and .md (the table of docs/results.md).
"""

from __future__ import annotations

import json
import tomllib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from experiments.docking.run import DockingProtocol
from services.settings_models import resolve
from services.tasks.docking.settings import DockingSettings

LADDER_FILE = Path(__file__).resolve().parent / "ladder.toml"


class LadderProtocol(BaseModel):
    """`enact experiment docking-ladder`."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    scenario: Literal["simple", "complex"] = Field("complex", description="the preset entry climbed")
    test_seed: int = Field(..., ge=0, le=2**31 - 1, description="seeds the held-out test starts of every run")
    seeds: int = Field(3, ge=1, le=100, description="learner seeds 0 .. seeds - 1 per rung")
    train_trials: int | None = Field(None, ge=0, le=10**7, description="caps every rung's training trials "
                                     "(smoke runs; the rungs' own counts otherwise)")
    test_trials: int | None = Field(None, ge=1, le=10**6, description="test starts per run (default the "
                                    "scenario's: simple 200, complex 725)")
    jobs: int = Field(1, ge=1, le=64, description="runs at a time, each in its own process")
    out: Path = Field(Path("results/docking-ladder"), description="output directory")


@dataclass(frozen=True)
class Rung:
    index: int
    added: dict[str, Any]  # the keys this rung adds, with the enact preset's values
    settings: DockingSettings
    protocol: dict[str, Any]  # the preset layers of DockingProtocol, before seed and output folder

    def label(self) -> str:
        if not self.added:
            return "thesis's settings (`--preset thesis`)"
        return ", ".join(f"`{key}` {_value(value)}" for key, value in self.added.items())


def _value(value: Any) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def load_ladder(path: Path = LADDER_FILE) -> dict[str, list[list[str]]]:
    return tomllib.loads(path.read_text())


def rungs(scenario: str, test_seed: int | None, ladder: dict[str, list[list[str]]] | None = None) -> list[Rung]:
    """The rungs of `scenario`, thesis first; ValueError if the ladder file and the presets disagree."""
    from services.tasks import get_kind
    from services.tasks.presets import preset_entry

    kind = get_kind("docking")
    thesis = preset_entry(kind, "thesis", {"scenario": scenario})
    enact = preset_entry(kind, "enact", {"scenario": scenario})
    groups = (ladder or load_ladder())[scenario]
    named = [key for group in groups for key in group]
    deviations = {k for k, v in enact["settings"].items() if thesis["settings"].get(k) != v}
    deviations |= {k for k, v in enact["protocol"].items() if thesis["protocol"].get(k, _protocol_default(k, scenario)) != v}
    if len(named) != len(set(named)) or set(named) != deviations:
        raise ValueError(f"ladder {scenario!r} names {sorted(named)}, but the enact preset deviates from the "
                         f"thesis's in {sorted(deviations)}: each deviation must be named exactly once")
    fixed = {"scenario": scenario, "test_seed": test_seed}
    settings, protocol = dict(thesis["settings"]), dict(thesis["protocol"])
    result = [Rung(0, {}, resolve(DockingSettings, settings, fixed), dict(protocol))]
    for index, group in enumerate(groups, start=1):
        added = {}
        for key in group:
            source = enact["settings"] if key in DockingSettings.model_fields else enact["protocol"]
            added[key] = source[key]
            (settings if key in DockingSettings.model_fields else protocol)[key] = source[key]
        result.append(Rung(index, added, resolve(DockingSettings, settings, fixed), dict(protocol)))
    return result


def _protocol_default(key: str, scenario: str) -> Any:
    if key == "train_trials":
        return DockingProtocol().trials(scenario)[0]
    return DockingProtocol.model_fields[key].default


def run_protocol(rung: Rung, seed: int, ladder: LadderProtocol) -> DockingProtocol:
    protocol = dict(rung.protocol)
    train = protocol.get("train_trials") or DockingProtocol().trials(ladder.scenario)[0]
    if ladder.train_trials is not None:
        protocol["train_trials"] = min(train, ladder.train_trials)
    if ladder.test_trials is not None:
        protocol["test_trials"] = ladder.test_trials
    return resolve(DockingProtocol, protocol, {"seed": seed, "out": run_folder(ladder, rung.index, seed)})


def run_folder(ladder: LadderProtocol, index: int, seed: int) -> Path:
    return Path(ladder.out) / f"{ladder.scenario}-r{index}-s{seed}"


def recorded_run(settings: DockingSettings, protocol: DockingProtocol) -> dict[str, Any] | None:
    """The JSON of this very run in its folder, or None. Fields added to the models since the run
    was written count as equal when they hold their defaults (a new field never changes the old
    behaviour at its default)."""
    from experiments.docking.run import tag

    path = Path(protocol.out) / f"{tag(settings)}.json"
    if not path.exists():
        return None
    try:
        recorded = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    recorded_protocol = dict(recorded.get("protocol") or {})
    try:  # None trial counts mean the scenario's: compare the counts the runs really had
        recorded_counts = DockingProtocol.model_validate({**recorded_protocol, "out": "."}).trials(settings.scenario)
    except ValueError:
        return None
    if recorded_counts != protocol.trials(settings.scenario):
        return None
    for model, want in ((DockingSettings, settings), (DockingProtocol, protocol)):
        have = (recorded.get("settings") or {}) if model is DockingSettings else recorded_protocol
        for key, value in want.model_dump(mode="json").items():
            if key in ("out", "train_trials", "test_trials"):
                continue
            if key in have:
                if have[key] != value:
                    return None
            elif value != _json_default(model, key):
                return None
    return recorded


def _json_default(model: type[BaseModel], key: str) -> Any:
    """A field's default as model_dump(mode="json") writes it (a nested model's as a dict, a tuple as a list)."""
    from pydantic_core import to_jsonable_python

    return to_jsonable_python(model.model_fields[key].get_default(call_default_factory=True))


def _run_one(settings: DockingSettings, protocol: DockingProtocol, preset: dict[str, Any]) -> dict[str, Any]:
    from experiments.docking.run import run_docking

    return run_docking(settings, protocol, preset)


def run_ladder(ladder: LadderProtocol, echo=print) -> dict[str, Any]:
    """Run (or reuse) every rung x seed; write and return the ladder's JSON."""
    steps = rungs(ladder.scenario, ladder.test_seed)
    plan = [(rung, seed) for seed in range(ladder.seeds) for rung in steps]  # seed 0 of every rung first
    results: dict[tuple[int, int], dict[str, Any]] = {}
    pending = []
    for rung, seed in plan:
        protocol = run_protocol(rung, seed, ladder)
        recorded = recorded_run(rung.settings, protocol)
        if recorded is not None:
            results[rung.index, seed] = recorded
            echo(f"rung {rung.index} seed {seed}: reused {protocol.out}")
        else:
            preset = {"name": "ladder", "entry": f"{ladder.scenario}-r{rung.index}", "figure": "",
                      "command": command_line(steps, rung.index, seed, ladder)}
            pending.append((rung, seed, protocol, preset))
    if ladder.jobs == 1:
        done = ((rung, seed, _run_one(rung.settings, protocol, preset)) for rung, seed, protocol, preset in pending)
        for rung, seed, result in done:
            results[rung.index, seed] = result
            echo(f"rung {rung.index} seed {seed}: {result['test_successes']}/{result['test_trials']}")
    elif pending:
        context = get_context("spawn")  # PyBullet and torch threads do not survive a fork
        with ProcessPoolExecutor(ladder.jobs, mp_context=context, max_tasks_per_child=1) as pool:
            futures = {pool.submit(_run_one, rung.settings, protocol, preset): (rung, seed)
                       for rung, seed, protocol, preset in pending}
            for future, (rung, seed) in futures.items():
                result = future.result()
                results[rung.index, seed] = result
                echo(f"rung {rung.index} seed {seed}: {result['test_successes']}/{result['test_trials']}")
    summary = summarize(ladder, steps, results)
    out = Path(ladder.out)
    out.mkdir(parents=True, exist_ok=True)
    name = f"docking-ladder-{ladder.scenario}-heldout{ladder.test_seed}"
    (out / f"{name}.json").write_text(json.dumps(summary, indent=2))
    (out / f"{name}.md").write_text(summary["table"])
    summary["json"] = str(out / f"{name}.json")
    return summary


def command_line(steps: list[Rung], index: int, seed: int | str, ladder: LadderProtocol) -> str:
    """The `enact experiment docking` command of one run of the ladder."""
    flags = [f"--scenario {ladder.scenario}", "--preset thesis", f"--seed {seed}", f"--test-seed {ladder.test_seed}"]
    added = {key: value for step in steps[1: index + 1] for key, value in step.added.items()}
    if ladder.train_trials is not None:
        train = added.get("train_trials") or steps[index].protocol.get("train_trials") or DockingProtocol().trials(ladder.scenario)[0]
        added["train_trials"] = min(train, ladder.train_trials)
    if ladder.test_trials is not None:
        added["test_trials"] = ladder.test_trials
    for key, value in added.items():
        flag = "--" + key.replace("_", "-")
        flags.append(flag if value is True else f"--no-{flag[2:]}" if value is False else f"{flag} {value}")
    return "enact experiment docking " + " ".join(flags)


def summarize(ladder: LadderProtocol, steps: list[Rung], results: dict[tuple[int, int], dict[str, Any]]) -> dict[str, Any]:
    rows = []
    for rung in steps:
        runs = [results[rung.index, seed] for seed in range(ladder.seeds)]
        successes = [r["test_successes"] for r in runs]
        trials = [r["test_trials"] for r in runs]
        rows.append({"rung": rung.index, "added": rung.added, "label": rung.label(), "successes": successes,
                     "trials": trials, "rates": [s / t for s, t in zip(successes, trials)],
                     "pooled_rate": sum(successes) / sum(trials), "min_rate": min(s / t for s, t in zip(successes, trials)),
                     "train_trials": [r["train_trials"] for r in runs],
                     "command": command_line(steps, rung.index, "S", ladder)})
    header = (f"| rung | adds (the `enact` value) | " + " | ".join(f"seed {s}" for s in range(ladder.seeds))
              + " | pooled |\n|---|---|" + "---|" * ladder.seeds + "---|\n")
    body = "".join(f"| {row['rung']} | {row['label']} | "
                   + " | ".join(f"{s}/{t}" for s, t in zip(row["successes"], row["trials"]))
                   + f" | {100 * row['pooled_rate']:.1f} % |\n" for row in rows)
    return {"experiment": "docking-ladder", "scenario": ladder.scenario, "test_set": "heldout",
            "test_seed": ladder.test_seed, "seeds": list(range(ladder.seeds)),
            "protocol": ladder.model_dump(mode="json"), "rungs": rows, "table": header + body}
