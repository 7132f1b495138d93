"""Honest progress: the training policy's success and the greedy (test) policy's success are measured
apart, on a seeded run, and the greedy one comes only from episodes acted with learning off."""

from __future__ import annotations

import numpy as np

from experiments.driver import InProcessRobot
from services.settings_models import resolve
from services.tasks import get_kind
from services.tasks.agent_runtime import Task
from services.tasks.robot_runtime import RobotWorld


def _run(episodes: int, **params):
    kind = get_kind("reaching")
    settings = resolve(kind.settings, {"size": 3, **params})
    task = Task("t", kind, "arm", settings, 0, kind.make_agent(settings, 0))
    robot = InProcessRobot(RobotWorld("arm", kind.make_robot(settings, 0, None)))
    try:
        records = [robot.run_episode(task) for _ in range(episodes)]
    finally:
        robot.close()
    return task, records


def test_greedy_and_training_success_differ_on_a_seeded_run_and_each_counts_its_own_episodes():
    task, records = _run(120, eval_every=20, eval_episodes=10)
    m = task.metrics()
    assert m["evaluation_episodes"] == 40 and m["greedy_window"] == 10  # blocks of 10 after every 20 training
    kinds = [r.kind for r in records]
    training = [r.success for r in records if r.kind == "training"][-100:]
    greedy = [r.success for r in records if r.kind == "evaluation"][-10:]
    assert kinds[20:30] == ["evaluation"] * 10
    assert m["training_success_rate"] == sum(training) / len(training)
    assert m["greedy_success_rate"] == sum(greedy) / len(greedy)
    # the exploring policy's success stays near random while the greedy one has improved (issue 14, item 7)
    assert m["greedy_success_rate"] >= m["training_success_rate"] + 0.2
    assert task.status({}, True)["training_success_rate"] == m["training_success_rate"]


def test_evaluation_episodes_learn_nothing_and_every_episode_counts_as_greedy_while_learning_is_off():
    task, _ = _run(20, eval_every=0)
    assert task.metrics()["greedy_success_rate"] is None  # no evaluation block: nothing greedy measured yet
    kind = get_kind("reaching")
    before = {k: v.copy() for k, v in task.learner.state_dict().items()}
    task.set_learning(False)
    robot = InProcessRobot(RobotWorld("arm", kind.make_robot(task.settings, 1, None)))
    try:
        for _ in range(5):
            robot.run_episode(task)
    finally:
        robot.close()
    m = task.metrics()
    assert m["evaluation_episodes"] == 5 and m["greedy_window"] == 5 and m["training_episodes"] == 20
    after = task.learner.state_dict()
    for key in ("W", "Q"):
        np.testing.assert_array_equal(after[key], before[key])
