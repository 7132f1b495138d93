"""`enact experiment docking`: the thesis's docking-by-vision experiments (Ch. 3, Sec. 3.4).

A docking task run in-process under a fixed evaluation protocol. The task is the services' own
(services/tasks/docking/): its settings (`DockingSettings`: preset, then the command line), its
robot half (the PyBullet room, its episodes scheduled and started by the curriculum) and its agent
half (preprocessing and the docking network), driven through the agent-side `Task`
(experiments/driver.py). The protocol (`DockingProtocol`) adds what only an experiment does:

* train for `train_trials` training episodes (the task's own evaluation blocks and warm-up looks
  come on top and change nothing in training: they are seeded apart and act from their own random
  stream);
* simple scenario (Sec. 3.4.1): after every rewarded training trial, until it first passes, probe
  the frozen network on the fixed `probe` starts; `rewards_until_perfect` counts the rewards until
  then (the thesis: about 25); training stops there with `stop_when_perfect`;
* beyond the thesis, `select_best`: every `select_every` trials once the start region is full size,
  try the frozen network on the fixed `validation` starts and test the weights of the best check
  (selection.py);
* test the frozen network on a fixed set of test starts, the same for every learner seed and both
  paths: the `dev` set (seeds 2,000,000 + k, the starts every setting was tuned on) or, with
  `--test-seed N` (the settings' `test_seed`), the `heldout` set drawn from N, for figures
  measured once the settings are fixed.

With `--through-services` the same task runs through the embedded stack instead
(through_services.py): the same settings and seeds give the same training starts.

Writes <out>/docking-<scenario>[-turns][-local].json (figures, settings, protocol) and three PNGs:
receptive fields (Fig. 3.4 / 3.5), test trajectories (Fig. 3.6) and the learning curve (plots.py).
`enact experiment docking-bounds` (bounds.py) measures what the world allows without vision.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from services.progress import Progress
from services.tasks.docking.settings import DockingSettings


class DockingProtocol(BaseModel):
    """The in-process evaluation protocol of `enact experiment docking`."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    seed: int = Field(0, ge=0, le=2**31 - 1, description="seeds the network, the training starts and the step noise")
    train_trials: int | None = Field(None, ge=0, le=10**7, description="training episodes (the thesis: simple "
                                     "300, stopping at the first perfect probe; complex 2000)")
    test_trials: int | None = Field(None, ge=1, le=10**6, description="test episodes on the fixed test starts "
                                    "(the thesis: simple 200, complex 725)")
    probe_trials: int = Field(40, ge=1, le=10**5, description="simple scenario: fixed probe starts for "
                              "rewards_until_perfect")
    stop_when_perfect: bool = Field(True, description="simple scenario: stop training at the first perfect probe")
    select_best: int = Field(0, ge=0, le=10**5, description="beyond the thesis: validation starts per check; the "
                             "best check's weights are tested (0: the final weights)")
    select_every: int = Field(100, ge=1, le=10**6, description="training trials between validation checks")
    select_tolerance: float = Field(0.0, ge=0, le=10, description="the latest check within this many standard "
                                    "errors of the best one wins (0: the best)")
    n_trajectories: int = Field(40, ge=0, le=10**4, description="test trajectories drawn in the figure")
    through_services: bool = Field(False, description="run the task through the embedded stack (HTTP + Zenoh) "
                                   "instead of in-process, then test a restored copy")
    out: Path = Field(Path("results"), description="output directory")

    def trials(self, scenario: str) -> tuple[int, int]:
        """(train_trials, test_trials), the thesis's for the scenario where not given."""
        train = self.train_trials if self.train_trials is not None else (300 if scenario == "simple" else 2000)
        test = self.test_trials if self.test_trials is not None else (200 if scenario == "simple" else 725)
        return train, test


def test_starts(settings: DockingSettings) -> dict[str, Any]:
    """The schedule settings of the test robot: the held-out set of the settings' `test_seed` where one
    is given (`--test-seed N`), else the dev set."""
    return {"starts": "dev"} if settings.test_seed is None else {"starts": "heldout"}


def test_set(settings: DockingSettings) -> str:
    return "dev" if settings.test_seed is None else "heldout"


def tag(settings: DockingSettings) -> str:
    return (f"docking-{settings.scenario}" + ("-turns" if settings.turn_actions else "")
            + ("-local" if settings.rule == "local" else "")
            + ("" if settings.test_seed is None else f"-heldout{settings.test_seed}"))


def full_size_trial(settings: DockingSettings) -> int:
    """The training trial from which the start region is full size."""
    return settings.curriculum_trials if settings.scenario == "complex" else 0


def run_docking(settings: DockingSettings, protocol: DockingProtocol, preset: dict[str, Any]) -> dict[str, Any]:
    """Train, test, write JSON and figures; returns the JSON's content."""
    import numpy as np

    from experiments.docking.plots import plot_learning, plot_receptive_fields, plot_trajectories
    from experiments.docking.selection import BestPolicy
    from experiments.driver import InProcessRobot, evaluate
    from services.tasks import get_kind
    from services.tasks.agent_runtime import Task
    from services.tasks.robot_runtime import RobotWorld

    start = time.perf_counter()
    kind = get_kind("docking")
    seed = protocol.seed
    train_trials, test_trials = protocol.trials(settings.scenario)
    robots = {"train": InProcessRobot(RobotWorld("train", kind.make_robot(settings, seed)))}
    sets = {"probe": {"starts": "probe"}, "validation": {"starts": "validation"}, "test": test_starts(settings)}
    for name, starts in sets.items():  # fixed start sets, each its own world
        robots[name] = InProcessRobot(RobotWorld(name, kind.make_robot(settings.model_copy(update=starts), seed)))
    task = Task("experiment", kind, "train", settings, seed, kind.make_agent(settings, seed), preset=preset)
    learner = task.learner

    train_log: list[dict[str, Any]] = []
    greedy_blocks: list[dict[str, Any]] = []
    probes: list[dict[str, Any]] = []
    rewards, rewards_until_perfect = 0, None
    selector = None
    if protocol.select_best:
        selector = BestPolicy(protocol.select_every, max(full_size_trial(settings), protocol.select_every),
                              train_trials, protocol.select_tolerance)
    validation_trials, warmup_episodes, warmup_views, block = 0, 0, 0, []
    with Progress(f"docking {settings.scenario} seed {seed}: training", train_trials) as training:
        while len(train_log) < train_trials:
            episode = robots["train"].run_episode(task)
            if episode.kind == "warmup":
                warmup_episodes += 1
                warmup_views += episode.steps + 1  # the start's frame and each step's: the agent keeps them all
                training.update(note=f"warm-up episode {warmup_episodes}")
                continue
            if episode.kind == "evaluation":  # the task's own greedy blocks
                block.append(episode.success)
                if len(block) == settings.eval_episodes:
                    greedy_blocks.append({"trial": len(train_log), "success_rate": sum(block) / len(block)})
                    training.update(note=f"greedy {100 * greedy_blocks[-1]['success_rate']:.0f} % of {len(block)}")
                    block = []
                continue
            training.advance(success=episode.success)
            trial = len(train_log) + 1
            rewards += int(episode.reward > 0)
            train_log.append({"success": episode.success, "steps": episode.steps,
                              "difficulty": episode.infos[0].get("difficulty")})
            if settings.scenario == "simple" and episode.reward > 0 and rewards_until_perfect is None:
                probe = evaluate(robots["probe"], task, protocol.probe_trials, stop_at_failure=True)
                passed = sum(e.success for e in probe)
                probes.append({"trial": trial, "rewards": rewards, "passed_before_failure": passed})
                if passed == protocol.probe_trials:
                    rewards_until_perfect = rewards
                    if protocol.stop_when_perfect:
                        break
            if selector is not None and selector.due(trial):
                checked = evaluate(robots["validation"], task, protocol.select_best)
                validation_trials += len(checked)
                selector.offer(trial, sum(e.success for e in checked) / len(checked), learner.W, learner.Q, len(checked))
                selector.checks[-1].update(value_scale=value_scale(learner.Q), train_beta_a=learner.beta_a)
    selected = selector.restore(learner) if selector is not None else None

    with Progress(f"docking {settings.scenario} seed {seed}: test ({test_set(settings)})", test_trials) as testing:
        test = evaluate(robots["test"], task, test_trials, progress=testing)
    successes = int(sum(e.success for e in test))
    failures = [  # start and end pose (x, y, yaw) of every failed test trial
        {"trial": k, "start": e.infos[0].get("pose"), "end": e.infos[-1].get("pose")}
        for k, e in enumerate(test) if not e.success
    ]
    timer = {"env": sum(r.timer.env for r in robots.values()), "agent": sum(r.timer.agent for r in robots.values()),
             "steps": sum(r.timer.steps for r in robots.values())}
    result = {
        "experiment": "docking",
        "scenario": settings.scenario,
        "turn_actions": settings.turn_actions,
        "rule": settings.rule,
        "seed": seed,
        "path": "in-process: robot half -> Task -> agent half",
        "train_trials": len(train_log),
        "train_rewards": rewards,
        "warmup_episodes": warmup_episodes,
        "warmup_views": warmup_views,  # the k-means sets min(n_features, distinct views) units; the rest stay random
        "test_set": test_set(settings),
        "test_seed": settings.test_seed,
        "test_trials": test_trials,
        "test_successes": successes,
        "test_success_rate": successes / test_trials,
        "test_mean_steps_success": float(np.mean([e.steps for e in test if e.success])) if successes else None,
        "rewards_until_perfect": rewards_until_perfect if settings.scenario == "simple" else None,
        "test_starts": [e.infos[0].get("pose") for e in test],
        "test_failures": failures,
        "test_failure_summary": failure_summary(failures, robots["test"].world.env.unwrapped),
        "probes": probes,
        "greedy_blocks": greedy_blocks,
        "validation_trials": validation_trials,
        "validation": selector.checks if selector is not None else [],
        "selected_trial": selected["trial"] if selected else None,
        "best_check_trial": selector.best["trial"] if selector is not None and selector.best else None,
        "train_success_by_block": _blocks([e["success"] for e in train_log], 10 if settings.scenario == "simple" else 100),
        "wall_seconds": time.perf_counter() - start,
        "env_seconds": timer["env"],
        "agent_seconds": timer["agent"],
        "steps": timer["steps"],
        "agent_us_per_step": 1e6 * timer["agent"] / max(timer["steps"], 1),
        "preset": preset,
        "settings": settings.model_dump(mode="json"),
        "protocol": protocol.model_dump(mode="json"),
        "hyperparameters": learner.hyperparameters(),
    }
    out = Path(protocol.out)
    out.mkdir(parents=True, exist_ok=True)
    name = tag(settings)
    figures = {"receptive_fields": str(out / f"{name}-receptive-fields.png"),
               "trajectories": str(out / f"{name}-trajectories.png"),
               "learning": str(out / f"{name}-learning.png")}
    result["figures"] = figures
    result["tag"], result["json"] = name, str(out / f"{name}.json")
    # every title says which run it shows: the file's tag, the preset, the seed and the training
    run = f"{name} (preset {preset['name']}, seed {seed}, {result['train_trials']:,} training trials)"
    plot_receptive_fields(learner, figures["receptive_fields"], run)
    plot_trajectories([{"success": e.success, "poses": [i["pose"] for i in e.infos]} for e in test[: protocol.n_trajectories]],
                      robots["test"].world.env.unwrapped.geometry(1.0 if settings.scenario == "complex" else None),
                      figures["trajectories"], run)
    plot_learning(train_log, probes, protocol.probe_trials, greedy_blocks, figures["learning"], run)
    result["files"] = [result["json"], *figures.values()]
    if selector is not None and selector.checks:
        selector.save(out / f"{name}-checks.npz")
        result["files"].append(str(out / f"{name}-checks.npz"))
    (out / f"{name}.json").write_text(json.dumps(result, indent=2))
    for robot in robots.values():
        robot.close()
    return result


def value_scale(Q) -> float:
    """Mean over the feature units of their best action's weight: the scale of the values that the
    training softmax (beta_a Q s) divides between actions."""
    return float(Q.max(axis=0).mean())


def failure_summary(failures: list[dict[str, Any]], world) -> dict[str, int]:
    """Where the failed test trials ended, against the docking region (the landmark at the origin,
    the approach along -x): closer than the region (walked past it), at its depth (so off the line)
    or short of it; and how many ended with heading and lateral offset of opposite sign, the pose in
    which the landmark looks centred from off the line."""
    ends = [f["end"] for f in failures]
    distance = [-x for x, _, _ in ends]
    return {
        "failures": len(ends),
        "ended_closer_than_region": sum(d < world.dock_near for d in distance),
        "ended_at_region_depth": sum(world.dock_near <= d <= world.dock_far for d in distance),
        "ended_short_of_region": sum(d > world.dock_far for d in distance),
        "heading_against_offset": sum(y * yaw < 0 for _, y, yaw in ends),
        "heading_over_0.1_rad": sum(abs(yaw) > 0.1 for _, _, yaw in ends),
    }


def _blocks(values: list[bool], size: int) -> list[float]:
    return [sum(values[i : i + size]) / len(values[i : i + size]) for i in range(0, len(values), size)]
