"""Honest progress: the training policy's success and the greedy (test) policy's success are measured
apart, on a seeded run, and the greedy one comes only from episodes acted with learning off."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel

from clients.wire import Event, SensorSample
from experiments.driver import InProcessRobot
from services.settings_models import resolve
from services.tasks import get_kind
from services.tasks.agent_runtime import Task
from services.tasks.kind import AgentSide
from services.tasks.robot_runtime import RobotWorld
from sim.episodes import evaluation_due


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


class _Scheduled(BaseModel):
    eval_every: int = 2
    eval_episodes: int = 1


def _toy_task():
    from tests.services.tasks.test_agent_runtime import CONTRACT, KIND, RecordingLearner, add

    return Task("t", KIND, "r", _Scheduled(), 0, AgentSide(RecordingLearner(), add, CONTRACT.motor))


def test_a_robot_without_a_schedule_gets_evaluation_blocks_from_the_agent_by_the_same_rule():
    from tests.services.tasks.test_agent_runtime import play

    task = _toy_task()
    learning = []
    for episode in range(9):  # training, training, evaluation, ...; the evaluations succeed, the rest fail
        due = evaluation_due(task.counts["training_episodes"], task.counts["evaluation_episodes"], 2, 1)
        play(task, episode, success=due)
        learning.append(task.episode_log[-1]["kind"])
    assert learning == ["training", "training", "evaluation"] * 3
    m = task.metrics()
    assert (m["training_success_rate"], m["greedy_success_rate"], m["evaluation_episodes"]) == (0.0, 1.0, 3)


def test_a_robot_that_announces_or_labels_its_episodes_keeps_its_own_schedule():
    from tests.services.tasks.test_agent_runtime import play

    for first in ({"evaluation": True}, {"info": {"episode_kind": "training"}}):
        task = _toy_task()
        start = Event("r", "episode_start", 0, 0, **first)
        task.offer_event(start)
        task.offer_sensor(SensorSample("r", "a", 0, 0, np.array([1.0], np.float32)))
        task.offer_sensor(SensorSample("r", "b", 0, 0, np.array([1.0], np.float32)))
        for episode in range(1, 7):
            play(task, episode, success=False)
        assert [e["kind"] for e in task.episode_log][1:] == ["training"] * 6  # no evaluation forced on it
