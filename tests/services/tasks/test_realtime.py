"""Real-time mode: a step event names the command the robot executed, and the learner learns the
transition with that command's action, not with the last one the agent sent."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agent.docking import DockingAgent, DockingConfig
from clients import wire
from clients.wire import Contract, Event, MotorSpec, Rejected, SensorSample, StreamSpec
from services.tasks.agent_runtime import Task
from services.tasks.kind import AgentSide, TaskKind
from tests.services.tasks.test_agent_runtime import ToySettings


class CountingLearner:
    """Returns 0, 1, 2, ... in turn; records what each step was told was executed."""

    def __init__(self) -> None:
        self.learning = True
        self.next = 0
        self.steps: list[int | None] = []

    def _act(self) -> int:
        self.next += 1
        return (self.next - 1) % 4

    def begin_episode(self, obs):
        return self._act()

    def step(self, reward, obs, terminated, truncated, *, executed=None):
        self.steps.append(executed)
        return None if terminated or truncated else self._act()

    def abort_episode(self):
        pass

    def state_dict(self):
        return {}

    def load_state_dict(self, state):
        pass

    def hyperparameters(self):
        return {}


CONTRACT = Contract("test", (StreamSpec("a", (1,), ("float32",)),), MotorSpec(4), reward=(-1.0, 1.0))
KIND = TaskKind(name="test", contract=CONTRACT, settings=ToySettings, make_agent=None, make_robot=None)


def offer(task, kind, step, executed=None, terminated=False):
    task.offer_event(Event("r", kind, 0, step, 0.0, terminated, False, {}, executed=executed))
    return task.offer_sensor(SensorSample("r", "a", 0, step, np.array([1.0], np.float32)))


def test_the_learner_is_told_the_executed_action_when_it_is_not_the_last_one_sent():
    task = Task("t", KIND, "r", ToySettings(), 0, AgentSide(CountingLearner(), lambda s: s["a"], CONTRACT.motor),
                mode="realtime")
    assert offer(task, "episode_start", 0)["body"] == {"action": 0}
    assert offer(task, "step", 1, executed=0)["body"] == {"action": 1}  # ran the answer to step 0: as sent
    assert offer(task, "step", 2, executed=0)["body"] == {"action": 2}  # ran action 0 again, not 1
    assert offer(task, "step", 3)["body"] == {"action": 3}  # no `executed`: the answer to step 2
    assert task.learner.steps == [None, 0, None]
    assert task.counts["executed_other"] == 1 and task.status({}, True)["mode"] == "realtime"
    with pytest.raises(ValueError, match="no command was sent"):  # bad_values in the service: nothing learned
        offer(task, "step", 4, executed=17)
    assert task.learner.steps == [None, 0, None] and task.counts["steps"] == 3


def test_a_docking_update_moves_the_executed_actions_values_not_the_sent_ones():
    config = DockingConfig(n_features=4)
    obs = np.random.default_rng(0).uniform(0, 1, 320)

    def after(executed):
        learner = DockingAgent(config, seed=3)
        sent = learner.begin_episode(obs)
        before = learner.Q.copy()
        learner.step(1.0, obs, True, False, executed=executed)
        return sent, before, learner.Q

    sent, before, q = after(None)
    other = (sent + 1) % 4
    assert not np.allclose(q[sent], before[sent]) and np.allclose(q[other], before[other])
    sent_again, before, q = after(other)
    assert sent_again == sent  # the same seed chose the same action ...
    assert np.allclose(q[sent], before[sent]) and not np.allclose(q[other], before[other])  # ... but `other` ran
    with pytest.raises(ValueError):
        after(9)


def test_executed_on_the_wire():
    event = wire.Event("r1", "step", 3, 7, 0.5, executed=5)
    decoded = wire.decode_event(wire.encode_event(event, seq=1), robot="r1", max_bytes=1 << 20)
    assert decoded.executed == 5
    assert wire.decode_event(wire.encode_event(wire.Event("r1", "step", 3, 7, 0.5), seq=2), robot="r1",
                             max_bytes=1 << 20).executed is None
    base = {"schema": 1, "seq": 3, "stamp": 0, "robot": "r1", "type": "step", "episode": 3, "step": 7, "reward": 0.5}
    for bad in (7, 9, -1, "5", True, 2.0):  # not an earlier step of the episode
        with pytest.raises(Rejected) as info:
            wire.decode_event(json.dumps({**base, "executed": bad}).encode(), robot="r1", max_bytes=1 << 20)
        assert info.value.reason == "bad_header"
