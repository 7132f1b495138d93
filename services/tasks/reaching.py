"""The `reaching` task kind: reach the object in one relative move (thesis Ch. 4).

Wire: the robot publishes stream `cells` (int32 or int64, shape (4,)) = [hand_row, hand_col,
object_row, object_col] every step; the agent answers `{"action": k}`, k indexing the
(2n-1)(2m-1) relative moves of sim/reaching.py (k = (drow + n-1)(2m-1) + dcol + m-1).

Params (POST /tasks): `size` (int 2..8, the grid is size x size), `punishment` (bool or a
number >= 0: the penalty for leaving the grid, default 0.1), `arch` ("unified" | "cubic"),
`w_rate`, `q_rate` (positive numbers), `adaptive`, `local_rule` (bools), `max_steps` (int >= 1
or absent: moves per episode before truncation), `nao` (bool: run the grid on the simulated
Nao's right arm, sim/nao_arm.py, instead of the abstract grid).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Mapping

import numpy as np

from services.tasks.base import StreamSpec, TaskKind, known_params

MAX_SIZE = 8
MAX_ACTIONS = (2 * MAX_SIZE - 1) ** 2
_ALLOWED = ("size", "punishment", "arch", "w_rate", "q_rate", "adaptive", "local_rule", "max_steps", "nao")


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def check_params(params: Mapping[str, Any]) -> dict[str, Any]:
    out = known_params(params, _ALLOWED, "reaching")
    out.setdefault("size", 3)
    out.setdefault("punishment", 0.1)
    out.setdefault("arch", "unified")
    out.setdefault("nao", False)
    if not _is_int(out["size"]) or not 2 <= out["size"] <= MAX_SIZE:
        raise ValueError(f"size must be an integer in 2..{MAX_SIZE}, got {out['size']!r}")
    out["size"] = int(out["size"])
    punishment = out["punishment"]
    if isinstance(punishment, bool):
        out["punishment"] = 0.1 if punishment else 0.0
    elif isinstance(punishment, (int, float)) and np.isfinite(punishment) and punishment >= 0:
        out["punishment"] = float(punishment)
    else:
        raise ValueError(f"punishment must be a boolean or a number >= 0, got {punishment!r}")
    if out["arch"] not in ("unified", "cubic"):
        raise ValueError(f"arch must be 'unified' or 'cubic', got {out['arch']!r}")
    for key in ("w_rate", "q_rate"):
        if key in out:
            value = out[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
                raise ValueError(f"{key} must be a positive number, got {value!r}")
            out[key] = float(value)
    if "q_rate" in out and out["arch"] == "cubic" and out["q_rate"] > 1:
        raise ValueError("q_rate must be at most 1 for the cubic architecture")
    for key in ("adaptive", "local_rule", "nao"):
        if key in out and not isinstance(out[key], bool):
            raise ValueError(f"{key} must be a boolean, got {out[key]!r}")
    if "max_steps" in out and out["max_steps"] is not None:
        if not _is_int(out["max_steps"]) or out["max_steps"] < 1:
            raise ValueError(f"max_steps must be a positive integer, got {out['max_steps']!r}")
    return out


def make_learner(params: Mapping[str, Any], seed: int):
    from agent.reaching.online import ReachingAgent, ReachingAgentConfig

    params = check_params(params)
    config = ReachingAgentConfig(rows=params["size"], cols=params["size"], arch=params["arch"])
    if params["arch"] == "unified":
        keys = {k: params[k] for k in ("w_rate", "q_rate", "adaptive", "local_rule") if k in params}
        config = replace(config, unified=replace(config.unified, **keys))
    elif "q_rate" in params:
        config = replace(config, cubic=replace(config.cubic, q_rate=params["q_rate"]))
    return ReachingAgent(config, seed=seed)


def make_world(params: Mapping[str, Any], seed: int):
    params = check_params(params)
    kwargs = {"size": params["size"], "punishment": params["punishment"], "max_steps": params.get("max_steps")}
    if params["nao"]:
        from sim.nao_arm import NaoReachingEnv

        env = NaoReachingEnv(**kwargs)
    else:
        from sim.reaching import ReachingEnv

        env = ReachingEnv(**kwargs)
    env.reset(seed=seed)
    return env


def publish(env: Any, obs: Any) -> dict[str, np.ndarray]:
    return {"cells": np.asarray(obs, dtype=np.int32).reshape(4)}


def observation(samples: Mapping[str, np.ndarray]) -> np.ndarray:
    cells = np.asarray(samples["cells"])
    if cells.shape != (4,) or np.any(cells < 0) or np.any(cells >= MAX_SIZE):
        raise ValueError(f"cells must be 4 integers in 0..{MAX_SIZE - 1}, got {cells.tolist()}")
    return cells.astype(np.int64)


def apply(body: Mapping[str, Any]) -> int:
    action = body.get("action")
    if not _is_int(action) or not 0 <= action < MAX_ACTIONS:
        raise ValueError(f"action must be an integer in 0..{MAX_ACTIONS - 1}, got {action!r}")
    return int(action)


KIND = TaskKind(
    name="reaching",
    streams=(StreamSpec("cells", (4,), ("int32", "int64")),),
    make_learner=make_learner,
    observation=observation,
    make_world=make_world,
    publish=publish,
    apply=apply,
    check_params=check_params,
)
