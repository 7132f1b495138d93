import numpy as np
import pytest
import torch

from agent.base import OnlineLearner
from agent.reaching.online import ReachingAgent, ReachingAgentConfig
from sim.reaching import ReachingEnv

torch.set_num_threads(1)


def _run(agent, env, iterations):
    obs, _ = env.reset()
    action = agent.begin_episode(obs)
    for _ in range(iterations):
        obs, reward, terminated, truncated, _ = env.step(action)
        action = agent.step(reward, obs, terminated, truncated)
        if action is None:
            obs, _ = env.reset()
            action = agent.begin_episode(obs)


@pytest.mark.parametrize("arch", ["unified", "cubic"])
def test_online_agent_learns_2x2(arch):
    agent = ReachingAgent(ReachingAgentConfig(rows=2, cols=2, arch=arch), seed=0)
    assert isinstance(agent, OnlineLearner)
    env = ReachingEnv(size=2)
    env.reset(seed=0)
    _run(agent, env, 12_000 if arch == "unified" else 3_000)
    correct = env.geometry.correct_action()
    assert np.array_equal(agent.greedy_policy(), correct)
    agent.learning = False  # test policy reaches every pair in one move
    for hand in range(4):
        for obj in range(4):
            obs, _ = env.reset(options={"hand_cell": hand, "object_cell": obj})
            _, reward, terminated, _, _ = env.step(agent.begin_episode(obs))
            assert reward == 1.0 and terminated


def test_state_dict_round_trip_resumes_exactly():
    config = ReachingAgentConfig(rows=2, cols=3)
    a, b = ReachingAgent(config, seed=1), ReachingAgent(config, seed=99)
    env = ReachingEnv(size=(2, 3))
    env.reset(seed=4)
    _run(a, env, 300)
    obs = np.array([0, 0, 1, 2])
    a.abort_episode()
    a.begin_episode(obs)  # mid-episode checkpoint: the pending move is part of the state
    b.load_state_dict(a.state_dict())
    for agent in (a, b):
        agent.trace = [agent.step(0.0, np.array([1, 1, 1, 2]), False, False) for _ in range(20)]
    assert a.trace == b.trace
    for key, value in a.state_dict().items():
        assert np.array_equal(value, b.state_dict()[key]), key
    assert all(k.endswith("rng_state") or v.dtype != np.uint8 for k, v in a.state_dict().items())


def test_bad_states_and_inputs_raise_value_error():
    agent = ReachingAgent(ReachingAgentConfig(rows=2, cols=2), seed=0)
    state = agent.state_dict()
    with pytest.raises(ValueError):
        agent.load_state_dict({k: v for k, v in state.items() if k != "Q"})
    with pytest.raises(ValueError):
        agent.load_state_dict({**state, "W": np.zeros((3, 3, 9), dtype=np.float32)})
    with pytest.raises(ValueError):
        agent.load_state_dict({**state, "pending": np.array([9, 0, 0])})
    with pytest.raises(ValueError):
        agent.begin_episode(np.array([0, 0, 2, 0]))
    with pytest.raises(ValueError):
        agent.begin_episode(np.array([0.5, 0, 1, 0]))
    with pytest.raises(ValueError):
        agent.step(1.0, np.array([0, 0, 1, 1]), True, False)  # no episode running
    with pytest.raises(ValueError):
        ReachingAgentConfig(rows=2, cols=2, arch="unsupervised")
    with pytest.raises(ValueError):
        ReachingAgent(ReachingAgentConfig(), seed="x")


def test_hyperparameters_are_json_serialisable():
    import json

    params = ReachingAgent(ReachingAgentConfig(), seed=0).hyperparameters()
    assert json.loads(json.dumps(params))["unified"]["beta_state_train"] == 10.0
