"""One simulated robot on the robot side: runs its world and says what it would publish.

`RobotWorld` steps the robot half's env and turns every reset and step into the messages a robot
sends: an event (episode_start, step, episode_end) and, with every episode_start and step, one
sample per stream. The simulator service publishes them over Zenoh; the in-process experiments
hand them straight to an agent-side `Task`. Both therefore see the same episodes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from clients.wire import Event
from services.tasks.kind import RobotSide

Message = tuple[Event, dict[str, np.ndarray] | None]  # an event and the samples of its step (None: none)


def jsonable_info(info: Mapping[str, Any]) -> dict[str, Any]:
    """The part of an env's info dict that an event can carry: scalars and short arrays."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if isinstance(value, (bool, int, float, str)) or value is None:
            out[key] = value
        elif hasattr(value, "tolist"):
            value = value.tolist()
            if not isinstance(value, list) or len(value) <= 16:
                out[key] = value
        elif isinstance(value, (tuple, list)) and len(value) <= 16:
            out[key] = [v.item() if hasattr(v, "item") else v for v in value]
    return out


@dataclass
class RobotWorld:
    robot_id: str
    side: RobotSide
    episode: int = 0
    step: int = 0
    info: dict[str, Any] = field(default_factory=dict)  # the env's last info, unconverted
    episodes_done: int = 0
    successes: int = 0
    steps_total: int = 0

    @property
    def env(self):
        return self.side.env

    def reset(self) -> Message:
        """Start the next episode: its episode_start event and first samples."""
        obs, self.info = self.side.env.reset()
        self.step = 0
        event = Event(self.robot_id, "episode_start", self.episode, 0, info=jsonable_info(self.info),
                      evaluation=bool(self.info.get("evaluation", False)))
        return event, self.side.sensors(obs)

    def act(self, body: Mapping[str, Any], executed: int | None = None) -> list[Message]:
        """Execute a motor command's fields; the messages that follow, in order. After the last step
        of an episode: its step event, episode_end, and the next episode's start. ValueError if
        the command names no action this world takes (nothing happens then). `executed`: the step
        that the command answered, which the step event names (a real-time robot's; None: lockstep,
        the step before)."""
        action = self.side.motor.action(body)
        if not self.side.env.action_space.contains(action):
            raise ValueError(f"action {action!r} is outside this world's {self.side.env.action_space}")
        obs, reward, terminated, truncated, self.info = self.side.env.step(action)
        self.step += 1
        self.steps_total += 1
        info = jsonable_info(self.info)
        messages: list[Message] = [(Event(self.robot_id, "step", self.episode, self.step, float(reward),
                                          bool(terminated), bool(truncated), info, executed=executed),
                                    self.side.sensors(obs))]
        if terminated or truncated:
            success = bool(info.get("success", terminated and reward > 0))
            self.episodes_done += 1
            self.successes += int(success)
            messages.append((Event(self.robot_id, "episode_end", self.episode, self.step, float(reward),
                                   bool(terminated), bool(truncated), {"success": success, "steps": self.step}), None))
            self.episode += 1
            messages.append(self.reset())
        return messages

    def close(self) -> None:
        self.side.env.close()
