"""`enact experiment docking-aliasing`: what a trained docking network makes of the aliasing pose.

The turn-action failures end off the line with the heading against the offset, turned towards the
landmark, so one frame shows it nearly centred (docs/notes/2026-12-25-turns-units.md). This command
reads a finished `enact experiment docking` run (its JSON and `<tag>-checks.npz`; the tested weights
are the selected check's) and measures, without training anything:

* `twins`: for every failed test trial, its end pose beside its on-line twin: the pose on the line at
  the same distance whose heading puts the landmark at the same image column (within a fifth of an
  input column: the camera sits ahead of the torso). The two
  views differ only by what being off the line changes, chiefly the two signs' parallax. Per pair:
  the cosine of the two network inputs at the task's 32 columns and at `fine_columns` (does a finer
  input separate them more?), whether the same feature unit wins (beta_s softmax, Eq. 3.2), and the
  greedy action at each;
* `test_replay`: the run's test again, with the tested weights through the same in-process path
  (`replayed_successes`, beside the run's own `test_successes`), and which actions the network took
  in the failed and in the docked test episodes (each step's action read off its pose change), with
  the mean |heading| they ended with: does it turn, and where does the heading error come from?
  Every failed episode's poses and actions are in `failed_traces`;
* `aliased_probe`: greedy episodes (the beta_a -> infinity limit of the test policy) from
  `probe_trials` aliased starts (DockingEnv start "aliased": 0.04-0.12 m off the line, 0.35-0.90 m
  out, turned towards the landmark), and from the same positions with heading 0 (`straight`): how
  often the network docks from the pose it fails in, against the same offsets seen straight on.

Writes <out>/<run tag>-aliasing.json.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field


class AliasingProtocol(BaseModel):
    """`enact experiment docking-aliasing`."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    run: Path = Field(..., description="a finished `experiment docking` run: its JSON, or the directory holding "
                      "exactly one (with its -checks.npz, written with --select-best)")
    fine_columns: int = Field(64, ge=8, le=160, description="columns of the finer input the twins are also compared at")
    replay_test: bool = Field(True, description="replay the run's test starts with the tested weights (~1 min)")
    probe_trials: int = Field(60, ge=0, le=10**4, description="aliased starts of the greedy probe (0: none)")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="seeds the probe's starts and step noise")
    out: Path | None = Field(None, description="output directory (default: the run's)")


def run_json(path: Path) -> Path:
    path = Path(path)
    if path.is_dir():
        found = [p for p in sorted(path.glob("docking-*.json")) if not p.name.endswith("-aliasing.json")]
        if len(found) != 1:
            raise ValueError(f"{path} holds {len(found)} docking run JSON files; name one")
        return found[0]
    if not path.is_file():
        raise ValueError(f"no run at {path}")
    return path


def tested_weights(result: dict[str, Any], checks_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """W and Q of the check the run tested (its `selected_trial`)."""
    if not checks_path.is_file():
        raise ValueError(f"{checks_path} is missing: the run needs --select-best, which stores every check's weights")
    with np.load(checks_path) as checks:
        trials = [int(t) for t in checks["trial"]]
        if result.get("selected_trial") not in trials:
            raise ValueError(f"the run's selected trial {result.get('selected_trial')} is not among its checks {trials}")
        k = trials.index(result["selected_trial"])
        return checks[f"W{k}"].astype(np.float64), checks[f"Q{k}"].astype(np.float64)


def twin_pose(x: float, y: float, yaw: float) -> tuple[float, float, float]:
    """On the line at the same distance, with the landmark (at the origin) at the same bearing in the image."""
    relative = math.atan2(-y, -x) - yaw  # the landmark's bearing from the heading
    return x, 0.0, -relative


def network_input(frame: np.ndarray, roi, grey: str, bands, columns: int) -> np.ndarray:
    """The task's preprocessing (sim.preprocess.docking_input) at `columns` columns."""
    from sim.preprocess import docking_input

    return docking_input(frame, roi, grey, bands=bands, columns=columns).astype(np.float64)


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    norms = float(np.linalg.norm(a) * np.linalg.norm(b))
    return float(a @ b / norms) if norms > 0 else 0.0


def step_action(before, after, forward_step: float, side_step: float) -> str:
    """The action a step took, read off the pose change (x, y, yaw): a forward or backward step moves
    `forward_step` along the heading, a sidestep `side_step` across it, a turn neither (the step noise
    is 0.01 m; a turn's sign is the heading change's, which the 0.02-rad noise can flip)."""
    from sim.docking_config import ACTION_NAMES

    dx, dy, dyaw = after[0] - before[0], after[1] - before[1], math.remainder(after[2] - before[2], math.tau)
    cos, sin = math.cos(before[2]), math.sin(before[2])
    along, across = cos * dx + sin * dy, -sin * dx + cos * dy
    if abs(along) > forward_step / 2:
        return ACTION_NAMES[0 if along > 0 else 1]
    if abs(across) > side_step / 2:
        return ACTION_NAMES[2 if across > 0 else 3]
    return ACTION_NAMES[4 if dyaw > 0 else 5]


def replay_test(result: dict[str, Any], settings, W: np.ndarray, Q: np.ndarray, progress=None) -> dict[str, Any]:
    """The run's test with weights W, Q through the in-process path; actions of failed and docked episodes."""
    from experiments.docking.run import test_starts
    from experiments.driver import InProcessRobot, evaluate
    from services.tasks import get_kind
    from services.tasks.agent_runtime import Task
    from services.tasks.robot_runtime import RobotWorld
    from sim.docking_config import ACTION_NAMES

    kind, seed = get_kind("docking"), int(result["seed"])
    robot = InProcessRobot(RobotWorld("test", kind.make_robot(settings.model_copy(update=test_starts(settings)), seed)))
    task = Task("aliasing", kind, "test", settings, seed, kind.make_agent(settings, seed),
                preset={"name": "replay", "entry": None, "figure": None, "command": None})
    learner = task.learner
    learner.warmup_left, learner.W, learner.Q = 0, W.copy(), Q.copy()
    try:
        episodes = evaluate(robot, task, int(result["test_trials"]), progress=progress)
    finally:
        robot.close()
    out: dict[str, Any] = {"replayed_successes": sum(e.success for e in episodes),
                           "run_test_successes": result.get("test_successes")}
    traces = []
    for name, chosen in (("failed", [(k, e) for k, e in enumerate(episodes) if not e.success]),
                         ("docked", [(k, e) for k, e in enumerate(episodes) if e.success])):
        counts = dict.fromkeys(ACTION_NAMES[: learner.n_actions], 0)
        for trial, episode in chosen:
            poses = [info["pose"] for info in episode.infos]
            actions = [step_action(before, after, settings.forward_step, settings.side_step)
                       for before, after in zip(poses, poses[1:])]
            for action in actions:
                counts[action] += 1
            if name == "failed":
                traces.append({"trial": trial, "poses": poses, "actions": actions})
        total = max(sum(counts.values()), 1)
        out[name] = {"episodes": len(chosen), "action_shares": {a: n / total for a, n in counts.items()},
                     "mean_abs_end_heading": float(np.mean([abs(e.infos[-1]["pose"][2]) for _, e in chosen])) if chosen else None}
    out["failed_traces"] = traces  # every failed episode: its poses (x, y, yaw) and the actions between them
    return out


def run_aliasing(protocol: AliasingProtocol) -> dict[str, Any]:
    """Writes <out>/<run tag>-aliasing.json. Progress (stderr): the failures' twins, the replayed test
    trials and the probe's episodes (success: docked)."""
    from services.progress import Progress
    from services.tasks.docking.settings import DockingSettings

    path = run_json(protocol.run)
    result = json.loads(path.read_text())
    if result.get("experiment") != "docking":
        raise ValueError(f"{path} is not an `experiment docking` result")
    settings = DockingSettings(**result["settings"])
    W, Q = tested_weights(result, path.with_name(f"{result['tag']}-checks.npz"))
    bands = settings.target_color.opencv_bands()
    replayed = int(result["test_trials"]) if protocol.replay_test else 0
    shown = Progress(f"docking-aliasing {result['tag']}: twins, aliased probe, test replay",
                     len(result["test_failures"]) + 2 * protocol.probe_trials + replayed, unit="episodes").start()
    try:
        twins, probe = _twins_and_probe(protocol, result, settings, W, Q, bands, shown)
        shown.update(note="test replay")
        replay = replay_test(result, settings, W, Q, progress=shown) if protocol.replay_test else None
        summary = {
            "failures": len(twins),
            "mean_cosine": float(np.mean([t["cosine"] for t in twins])) if twins else None,
            "mean_cosine_fine": float(np.mean([t["cosine_fine"] for t in twins])) if twins else None,
            "same_winner": sum(t["same_winner"] for t in twins),
            "same_greedy_action": sum(t["greedy_action"] == t["twin_greedy_action"] for t in twins),
        }
        out_dir = Path(protocol.out) if protocol.out is not None else path.parent
        out_dir.mkdir(parents=True, exist_ok=True)
        report = {"experiment": "docking-aliasing", "run": str(path), "selected_trial": result["selected_trial"],
                  "test_set": result.get("test_set"), "test_seed": result.get("test_seed"),
                  "fine_columns": protocol.fine_columns, "summary": summary, "test_replay": replay,
                  "aliased_probe": probe, "twins": twins, "json": str(out_dir / f"{result['tag']}-aliasing.json")}
        Path(report["json"]).write_text(json.dumps(report, indent=2))
        shown.wrote(report["json"])
    finally:
        shown.close()
    return report


def _twins_and_probe(protocol: AliasingProtocol, result: dict[str, Any], settings, W: np.ndarray, Q: np.ndarray,
                     bands, shown) -> tuple[list[dict[str, Any]], dict[str, int]]:
    from agent.docking import features
    from services.tasks import get_kind
    from sim.docking import DockingEnv
    from sim.docking_config import ACTION_NAMES, DockingWorldConfig
    from sim.preprocess import INPUT_WIDTH

    env = DockingEnv(settings.part(DockingWorldConfig))

    def view(pose, columns: int = INPUT_WIDTH) -> np.ndarray:
        env._set_pose(*pose)
        return network_input(env._observe(), env.roi, settings.input_grey, bands, columns)

    learner = get_kind("docking").make_agent(settings, protocol.seed).learner  # the task's own learner
    learner.W, learner.Q = W.copy(), Q.copy()

    def decide(I: np.ndarray) -> tuple[int, int]:
        """The winning feature unit (Eq. 3.2) and the greedy action, on the input as the learner takes it."""
        return int(np.argmax(features(learner.W, learner._check_obs(I), settings.beta_s))), learner.greedy_action(I)

    try:
        env.reset(seed=protocol.seed)
        shown.update(note="twins")
        twins = []
        for failure in result["test_failures"]:
            end = tuple(float(v) for v in failure["end"])
            twin = twin_pose(*end)
            coarse, coarse_twin = view(end), view(twin)
            fine, fine_twin = view(end, protocol.fine_columns), view(twin, protocol.fine_columns)
            (winner, action), (twin_winner, twin_action) = decide(coarse), decide(coarse_twin)
            twins.append({"trial": failure["trial"], "end": list(end), "twin": list(twin),
                          "cosine": cosine(coarse, coarse_twin), "cosine_fine": cosine(fine, fine_twin),
                          "same_winner": winner == twin_winner,
                          "greedy_action": ACTION_NAMES[action], "twin_greedy_action": ACTION_NAMES[twin_action]})
            shown.advance()
        shown.update(note="aliased probe")
        probe = {"trials": protocol.probe_trials, "aliased_successes": 0, "straight_successes": 0}
        options = {"start": "aliased", **({"difficulty": 1.0} if settings.scenario == "complex" else {})}
        for k in range(protocol.probe_trials):
            for straight in (False, True):  # the same start (the same seed), turned or facing straight
                env.reset(seed=protocol.seed + k, options=options)
                if straight:
                    env._set_pose(env._pose[0], env._pose[1], 0.0)
                obs = env._observe()
                for _ in range(settings.max_steps):
                    I = network_input(obs, env.roi, settings.input_grey, bands, INPUT_WIDTH)
                    obs, reward, terminated, truncated, _ = env.step(decide(I)[1])
                    if terminated or truncated:
                        break
                docked = bool(terminated and reward > 0)
                probe["straight_successes" if straight else "aliased_successes"] += int(docked)
                shown.advance(success=docked)
    finally:
        env.close()
    return twins, probe
