"""A real-time robot through the SDK: it names the command it executed, and the agent learns with it."""

from __future__ import annotations

import gymnasium

import sim  # noqa: F401  (registers the envs)
from clients.rest import EnactClient
from clients.robot import RobotLink
from tests.conftest import wait_until


def test_a_real_time_robot_that_reruns_an_older_command_says_so_and_the_agent_learns_that(stack):
    env = gymnasium.make("enact/Docking-v0", scenario="simple").unwrapped
    env.reset(seed=0)
    frame = {"camera": env.last_frame}
    with EnactClient(stack.base_url) as enact, RobotLink("outside-rx", connect=[stack.endpoints["agent"]],
                                                         mode="peer") as robot:
        wait_until(lambda: any(r["robot_id"] == "outside-rx" for r in enact.robots()), what="robot alive")
        task = enact.create_task("docking", "outside-rx", mode="realtime")
        assert task["mode"] == "realtime" and task["simulated_by"] is None

        def first_command():
            robot.send_begin(frame)  # re-sent until the routes have settled
            try:
                return wait_until(robot.latest, timeout=2, what="a command")
            except AssertionError:
                return None

        ran = wait_until(first_command, timeout=60, what="the first command")  # (step 0, its body)
        assert ran[0] == 0
        for _ in range(200):  # until the agent's newest command differs from the one the robot ran
            robot.send_step(frame, 0.0, executed=ran[0])
            newest = wait_until(lambda: (c := robot.latest()) is not None and c[0] == robot.step_index and c,
                                timeout=30, what=f"the answer to step {robot.step_index}")
            if newest[1] != ran[1]:
                break
            ran = newest
        else:
            raise AssertionError("the agent answered 200 steps with the same action")
        robot.send_step(frame, 0.0, executed=ran[0])  # ran the older command again, not the newest
        state = enact.wait_for(task["id"], lambda t: t["executed_other"] == 1, timeout=30)
        assert state["mode"] == "realtime" and not state["dropped"]
    env.close()
