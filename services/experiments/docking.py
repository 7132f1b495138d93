"""`enact experiment docking`: the thesis's docking-by-vision experiments (Ch. 3, Sec. 3.4).

Trains `agent.docking.DockingAgent` on `sim.docking.DockingEnv`, then tests the frozen network
(learning off, beta_a = 100) on fresh trials and writes

    <out>/docking-<scenario>[-turns][-local].json    figures and settings
    <out>/docking-<...>-receptive-fields.png         action and feature units (Fig. 3.4 / 3.5)
    <out>/docking-<...>-trajectories.png             test trajectories, green/red (Fig. 3.6)
    <out>/docking-<...>-learning.png                 training success and curriculum

Simple scenario (Sec. 3.4.1): after every rewarded training trial the frozen network is probed on
a fixed set of start poses; `rewards_until_perfect` is the number of rewards received when the
probe is first 100 % (the thesis: about 25). Training stops there unless --no-stop-when-perfect.
Complex scenario (Sec. 3.4.2): the start region grows with the training trial ("learning from easy
missions"): difficulty d = min(1, trial / (curriculum_fraction * train_trials)), tests at d = 1.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import typer

ACTION_LABELS = ("F", "B", "L", "R", "TL", "TR")  # sim.docking's action order
PROBE_SEED_BASE = 1_000_000  # probe and test episodes are seeded apart from training
TEST_SEED_BASE = 2_000_000
VIEW_SEED_BASE = 3_000_000  # poses of the views that --w-init-views renders


@dataclass
class DockingRun:
    """Settings of one run. None trial counts take the scenario's defaults (thesis values)."""

    scenario: str = "simple"
    seed: int = 0
    turn_actions: bool = False
    rule: str = "nonlocal"
    train_trials: int | None = None  # simple: 300 (stops at perfect probe); complex: 2000
    test_trials: int | None = None  # simple: 200; complex: 725
    probe_trials: int = 40  # simple scenario: size of the fixed probe set
    stop_when_perfect: bool = True
    curriculum_fraction: float = 0.5
    lr_q: float | None = None  # None: DockingConfig's default
    lr_w: float | None = None
    beta_a_train: float | None = None  # None: the thesis's 2
    w_init_spread: float | None = None  # None: DockingConfig's default
    normalize_input: bool | None = None  # None: DockingConfig's default
    w_init_views: int = 0  # > 0: W starts on k-means prototypes of this many rendered views
    n_trajectories: int = 40  # test trajectories drawn in the figure
    out: Path = field(default_factory=lambda: Path("results"))

    def __post_init__(self) -> None:
        if self.scenario not in ("simple", "complex"):
            raise ValueError(f"scenario must be 'simple' or 'complex', got {self.scenario!r}")
        if self.rule not in ("nonlocal", "local"):
            raise ValueError(f"rule must be 'nonlocal' or 'local', got {self.rule!r}")
        if self.train_trials is None:
            self.train_trials = 300 if self.scenario == "simple" else 2000
        if self.test_trials is None:
            self.test_trials = 200 if self.scenario == "simple" else 725
        if self.train_trials < 0 or self.test_trials < 1 or self.probe_trials < 1:
            raise ValueError("train_trials must be >= 0, test_trials and probe_trials >= 1")
        if self.w_init_views < 0:
            raise ValueError(f"w_init_views must be >= 0, got {self.w_init_views}")
        if not 0.0 < self.curriculum_fraction <= 1.0:
            raise ValueError(f"curriculum_fraction must lie in (0, 1], got {self.curriculum_fraction}")
        self.out = Path(self.out)

    @property
    def tag(self) -> str:
        return (
            f"docking-{self.scenario}"
            + ("-turns" if self.turn_actions else "")
            + ("-local" if self.rule == "local" else "")
        )


class _Timer:
    """Accumulates time spent inside the env and inside the learner."""

    def __init__(self) -> None:
        self.env = 0.0
        self.agent = 0.0
        self.steps = 0


def run_episode(env, agent, timer: _Timer, *, seed=None, difficulty=None) -> dict[str, Any]:
    """One trial, driven exactly like the agent service drives a learner."""
    options = None if difficulty is None else {"difficulty": float(difficulty)}
    t0 = time.perf_counter()
    obs, info = env.reset(seed=seed, options=options)
    t1 = time.perf_counter()
    action = agent.begin_episode(obs)
    t2 = time.perf_counter()
    timer.env += t1 - t0
    timer.agent += t2 - t1
    poses = [tuple(float(v) for v in info["pose"])]
    total_reward, success = 0.0, False
    while action is not None:
        t0 = time.perf_counter()
        obs, reward, terminated, truncated, info = env.step(action)
        t1 = time.perf_counter()
        action = agent.step(reward, obs, terminated, truncated)
        t2 = time.perf_counter()
        timer.env += t1 - t0
        timer.agent += t2 - t1
        timer.steps += 1
        poses.append(tuple(float(v) for v in info["pose"]))
        total_reward += float(reward)
        success = bool(info["success"])
    return {"success": success, "reward": total_reward, "steps": len(poses) - 1, "poses": poses}


def evaluate(
    env, agent, timer: _Timer, n: int, seed_base: int, difficulty, stop_at_failure: bool = False
) -> list[dict[str, Any]]:
    """Up to n frozen-network trials (learning off: beta_a_test, no weight change), seeded
    seed_base + k. With stop_at_failure the run ends at the first failed trial (a probe only
    needs to know whether all n succeed, and failures cost the full 25 steps)."""
    agent.learning = False
    episodes: list[dict[str, Any]] = []
    try:
        for k in range(n):
            episodes.append(run_episode(env, agent, timer, seed=seed_base + k, difficulty=difficulty))
            if stop_at_failure and not episodes[-1]["success"]:
                break
    finally:
        agent.learning = True
    return episodes


def run_docking(run: DockingRun) -> dict[str, Any]:
    """Train, test, write JSON and figures; returns the JSON's content."""
    import gymnasium as gym
    import numpy as np

    import sim  # noqa: F401  (registers enact/Docking-v0)
    from agent.docking import DockingAgent, DockingConfig

    start = time.perf_counter()
    make = dict(scenario=run.scenario, turn_actions=run.turn_actions)
    train_env = gym.make("enact/Docking-v0", **make).unwrapped
    eval_env = gym.make("enact/Docking-v0", **make).unwrapped
    overrides = {
        key: value
        for key, value in (("lr_q", run.lr_q), ("lr_w", run.lr_w), ("beta_a_train", run.beta_a_train),
                             ("w_init_spread", run.w_init_spread),
                             ("normalize_input", run.normalize_input))
        if value is not None
    }
    config = DockingConfig(
        n_features=4 if run.scenario == "simple" else 36,
        n_actions=int(train_env.action_space.n),
        n_inputs=int(np.prod(train_env.observation_space.shape)),
        rule=run.rule,
        **overrides,
    )
    agent = DockingAgent(config, seed=run.seed)
    if run.w_init_views:  # views over the full start region (d = 1 for complex), own seed
        views, _ = train_env.sample_views(run.w_init_views, seed=VIEW_SEED_BASE + run.seed)
        agent.init_features_from_views(views)
    curriculum = run.scenario == "complex"
    test_difficulty = 1.0 if curriculum else None
    timer = _Timer()

    train_log: list[dict[str, Any]] = []
    probes: list[dict[str, Any]] = []
    rewards = 0
    rewards_until_perfect = None
    train_env.reset(seed=run.seed)  # seeds the training start poses; later resets continue
    for trial in range(run.train_trials):
        difficulty = min(1.0, trial / (run.curriculum_fraction * run.train_trials)) if curriculum else None
        episode = run_episode(train_env, agent, timer, difficulty=difficulty)
        rewards += int(episode["reward"] > 0)
        train_log.append(
            {"success": episode["success"], "steps": episode["steps"], "difficulty": difficulty}
        )
        if run.scenario == "simple" and episode["reward"] > 0 and rewards_until_perfect is None:
            probe = evaluate(eval_env, agent, timer, run.probe_trials, PROBE_SEED_BASE, None, True)
            passed = sum(e["success"] for e in probe)
            probes.append({"trial": trial + 1, "rewards": rewards, "passed_before_failure": passed})
            if passed == run.probe_trials:
                rewards_until_perfect = rewards
                if run.stop_when_perfect:
                    break
    trained = len(train_log)

    test = evaluate(eval_env, agent, timer, run.test_trials, TEST_SEED_BASE, test_difficulty)
    successes = int(sum(e["success"] for e in test))
    wall = time.perf_counter() - start
    result = {
        "experiment": "docking",
        "scenario": run.scenario,
        "turn_actions": run.turn_actions,
        "rule": run.rule,
        "seed": run.seed,
        "train_trials": trained,
        "train_rewards": rewards,
        "test_trials": run.test_trials,
        "test_successes": successes,
        "test_success_rate": successes / run.test_trials,
        "test_mean_steps_success": float(np.mean([e["steps"] for e in test if e["success"]]))
        if successes
        else None,
        "rewards_until_perfect": rewards_until_perfect if run.scenario == "simple" else None,
        "probes": probes,
        "train_success_by_block": _blocks([e["success"] for e in train_log], 100 if curriculum else 10),
        "wall_seconds": wall,
        "env_seconds": timer.env,
        "agent_seconds": timer.agent,
        "steps": timer.steps,
        "agent_us_per_step": 1e6 * timer.agent / max(timer.steps, 1),
        "config": asdict(config),
        "run": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(run).items()},
    }
    run.out.mkdir(parents=True, exist_ok=True)
    figures = {
        "receptive_fields": str(run.out / f"{run.tag}-receptive-fields.png"),
        "trajectories": str(run.out / f"{run.tag}-trajectories.png"),
        "learning": str(run.out / f"{run.tag}-learning.png"),
    }
    result["figures"] = figures
    plot_receptive_fields(agent, figures["receptive_fields"], run.tag)
    geometry = eval_env.geometry(test_difficulty) if curriculum else eval_env.geometry()
    plot_trajectories(test[: run.n_trajectories], geometry, figures["trajectories"], run.tag)
    plot_learning(train_log, probes, run.probe_trials, figures["learning"], run.tag)
    (run.out / f"{run.tag}.json").write_text(json.dumps(result, indent=2))
    train_env.close()
    eval_env.close()
    return result


def _blocks(values: list[bool], size: int) -> list[float]:
    return [sum(values[i : i + size]) / len(values[i : i + size]) for i in range(0, len(values), size)]


def plot_receptive_fields(agent, path: str, title: str) -> None:
    """Action units (Q W: what input drives each action) on top, feature units (W) below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from sim.preprocess import INPUT_HEIGHT, INPUT_WIDTH

    shape = (INPUT_HEIGHT, INPUT_WIDTH)  # docking_input flattens the 32 x 10 image row by row
    W, Q = agent.W, agent.Q
    n_features, n_actions = W.shape[0], Q.shape[0]
    columns = max(n_actions, min(n_features, 6))
    feature_rows = int(np.ceil(n_features / columns))
    fig, axes = plt.subplots(
        1 + feature_rows, columns, figsize=(1.9 * columns, 0.9 * (1 + feature_rows) + 0.6), squeeze=False
    )
    for ax in axes.flat:
        ax.axis("off")
    action_fields = Q @ W
    for i in range(n_actions):
        ax = axes[0, i]
        ax.imshow(action_fields[i].reshape(shape), cmap="gray_r")
        ax.set_title(f"action {ACTION_LABELS[i]}", fontsize=8)
    strongest = {int(np.argmax(Q[i])): ACTION_LABELS[i] for i in range(n_actions)}
    for j in range(n_features):
        ax = axes[1 + j // columns, j % columns]
        ax.imshow(W[j].reshape(shape), cmap="gray_r")
        label = f"feature {j}" + (f" (->{strongest[j]})" if j in strongest else "")
        ax.set_title(label, fontsize=7, color="red" if j in strongest else "black")
    fig.suptitle(f"{title}: receptive fields (strong weights dark)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_trajectories(episodes: list[dict[str, Any]], geometry: dict, path: str, title: str) -> None:
    """Test trajectories (x, y): greens succeeded, reds failed; docking and start regions.

    `geometry` is DockingEnv.geometry(): (x, y) corner lists under "docking_region",
    "start_region" and "landmark" (the two signs).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(6, 6))
    for name, style in (("start_region", dict(fill=False, ls="--", ec="gray")),
                        ("docking_region", dict(fc="gold", ec="orange", alpha=0.8))):
        if name in geometry:
            corners = [tuple(corner[:2]) for corner in geometry[name]]
            ax.add_patch(plt.Polygon(corners, closed=True, label=name.replace("_", " "), **style))
    greens = plt.cm.Greens(np.linspace(0.45, 0.95, max(len(episodes), 1)))
    reds = plt.cm.Reds(np.linspace(0.45, 0.95, max(len(episodes), 1)))
    for k, episode in enumerate(episodes):
        xy = np.array(episode["poses"])[:, :2]
        color = greens[k] if episode["success"] else reds[k]
        ax.plot(xy[:, 0], xy[:, 1], "-", color=color, lw=1)
        ax.plot(xy[0, 0], xy[0, 1], "o", color=color, ms=3)
    if "landmark" in geometry:
        signs = np.array(geometry["landmark"])[:, :2]
        ax.plot(signs[:, 0], signs[:, 1], "^", color="red", ms=8, label="landmark signs")
    n_ok = sum(e["success"] for e in episodes)
    ax.set_title(f"{title}: {n_ok}/{len(episodes)} test trajectories succeeded", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_learning(
    train_log: list[dict[str, Any]], probes: list[dict[str, Any]], probe_trials: int, path: str, title: str
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(7, 3.5))
    success = np.array([e["success"] for e in train_log], dtype=float)
    if success.size:
        window = max(1, min(50, success.size // 5))
        smooth = np.convolve(success, np.ones(window) / window, mode="valid")
        ax.plot(np.arange(window, success.size + 1), smooth, label=f"training success ({window}-trial mean)")
    difficulty = [e["difficulty"] for e in train_log]
    if any(d is not None for d in difficulty):
        ax.plot(np.arange(1, len(difficulty) + 1), difficulty, "--", color="gray", label="curriculum difficulty")
    if probes:
        ax.plot([p["trial"] for p in probes], [p["passed_before_failure"] / probe_trials for p in probes],
                "o-", ms=3, label="probe: share passed before the first failure")
    ax.set_xlabel("training trial")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def register(groups) -> None:
    @groups.experiment.command("docking")
    def docking(
        scenario: str = typer.Option("simple", help="simple (near starts) or complex (curriculum to 1.5 m)"),
        seed: int = typer.Option(0, help="seeds the network and the training start poses"),
        turn_actions: bool = typer.Option(False, "--turn-actions", help="add turn-left / turn-right"),
        rule: str = typer.Option("nonlocal", help="feature rule: nonlocal (Eq. 3.16) or local"),
        train_trials: int = typer.Option(None, help="default: simple 300 (stops at perfect), complex 2000"),
        test_trials: int = typer.Option(None, help="default: simple 200, complex 725"),
        probe_trials: int = typer.Option(40, help="simple: fixed probe set for rewards_until_perfect"),
        stop_when_perfect: bool = typer.Option(True, help="simple: stop training at the first perfect probe"),
        curriculum_fraction: float = typer.Option(0.5, help="complex: share of training to grow the start region"),
        lr_q: float = typer.Option(None, help="override DockingConfig.lr_q"),
        lr_w: float = typer.Option(None, help="override DockingConfig.lr_w"),
        beta_a_train: float = typer.Option(None, help="override the training action beta (thesis: 2)"),
        w_init_spread: float = typer.Option(None, help="W starts U(1 - spread, 1), row-normalised"),
        normalize_input: bool = typer.Option(
            None, "--normalize-input/--raw-input", help="scale I to length 1 (h = cosine); default: DockingConfig's"
        ),
        w_init_views: int = typer.Option(
            0, help="beyond the thesis: start W on k-means prototypes of N views rendered over the start region"
        ),
        out: Path = typer.Option(Path("results"), help="output directory"),
    ) -> None:
        """Docking by vision (thesis Ch. 3): train, test on fresh trials, write JSON and figures."""
        try:
            run = DockingRun(
                scenario=scenario, seed=seed, turn_actions=turn_actions, rule=rule,
                train_trials=train_trials, test_trials=test_trials, probe_trials=probe_trials,
                stop_when_perfect=stop_when_perfect, curriculum_fraction=curriculum_fraction,
                lr_q=lr_q, lr_w=lr_w, beta_a_train=beta_a_train,
                w_init_spread=w_init_spread, normalize_input=normalize_input,
                w_init_views=w_init_views, out=out,
            )
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from exc
        result = run_docking(run)
        typer.echo(
            f"{run.tag}: {result['test_successes']}/{result['test_trials']} test trials succeeded "
            f"({100 * result['test_success_rate']:.1f} %) after {result['train_trials']} training trials "
            f"({result['train_rewards']} rewards); rewards_until_perfect={result['rewards_until_perfect']}; "
            f"{result['wall_seconds']:.0f} s wall -> {run.out / (run.tag + '.json')}"
        )
