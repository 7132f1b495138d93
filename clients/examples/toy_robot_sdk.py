"""A toy robot that learns docking with an enact agent through the SDK (`pip install ./clients`).

The robot is not a Nao and enact does not simulate it: it stands on a small grid in front of a red
landmark, `distance` cells away and `offset` cells to the side, and its "camera" is a 160 x 120 RGB
frame with the landmark drawn as a red rectangle (larger when near, off-centre when off to the
side). Docking's four actions move it: 0 forward, 1 backward, 2 left, 3 right. It docks at
distance 1, offset 0 (reward 1, the episode ends); after `--max-steps` steps the episode is
truncated.

    enact up                                    # in another terminal: the stack, robots at tcp/127.0.0.1:7447
    python clients/examples/toy_robot_sdk.py --episodes 20

It creates a docking task for its robot id with `"simulate": false` (enact never spawns a twin of
it), runs the episodes in lockstep and prints one JSON line: what it did and what the task counted.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from clients.rest import EnactClient
from clients.robot import RobotLink

FORWARD, BACKWARD, LEFT, RIGHT = range(4)


class ToyWorld:
    """The grid in front of the landmark; `frame()` is what the camera sees."""

    def __init__(self, rng: np.random.Generator, max_steps: int) -> None:
        self.rng, self.max_steps = rng, max_steps

    def reset(self) -> np.ndarray:
        self.distance, self.offset, self.steps = int(self.rng.integers(2, 6)), int(self.rng.integers(-2, 3)), 0
        return self.frame()

    def frame(self) -> np.ndarray:
        image = np.full((120, 160, 3), 90, np.uint8)  # a grey room
        half = 40 // self.distance  # the landmark looks larger when near
        centre = 80 - 18 * self.offset  # and moves the other way when the robot steps aside
        left, right = max(0, centre - half), min(160, centre + half)
        image[60 - half // 2: 60 + half // 2 + 1, left:right] = (230, 10, 10)
        return image

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool]:
        self.steps += 1
        if action == FORWARD:
            self.distance = max(1, self.distance - 1)
        elif action == BACKWARD:
            self.distance = min(6, self.distance + 1)
        elif action == LEFT:
            self.offset = max(-3, self.offset - 1)
        elif action == RIGHT:
            self.offset = min(3, self.offset + 1)
        docked = self.distance == 1 and self.offset == 0
        return self.frame(), float(docked), docked, not docked and self.steps >= self.max_steps


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the Zenoh endpoint `enact up` printed")
    parser.add_argument("--api", default="http://127.0.0.1:8000", help="the control plane")
    parser.add_argument("--robot-id", default="toy-sdk-1")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--max-steps", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    world = ToyWorld(np.random.default_rng(args.seed), args.max_steps)
    actions, successes, steps = [], 0, 0
    with EnactClient(args.api) as enact, RobotLink(args.robot_id, connect=[args.connect], mode="client") as robot:
        task = enact.create_task("docking", args.robot_id, params={"scenario": "simple"}, seed=args.seed,
                                 simulate=False)
        for _ in range(args.episodes):
            command = robot.begin({"camera": world.reset()})
            while command is not None:
                actions.append(command["action"])
                frame, reward, terminated, truncated = world.step(command["action"])
                steps += 1
                successes += int(terminated)
                command = robot.step({"camera": frame}, reward, terminated, truncated)
        state = enact.wait_for(task["id"], lambda t: t["episodes"] >= args.episodes, timeout=60)
        enact.delete(task["id"])
    result = {"robot_id": args.robot_id, "task": task["id"], "episodes": args.episodes, "steps": steps,
              "successes": successes, "actions": actions, "task_episodes": state["episodes"],
              "task_steps": state["steps"], "task_successes": state["successes"], "dropped": state["dropped"]}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
