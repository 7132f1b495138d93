"""The compiled docking steps (agent.docking.compiled_*) against the numpy reference, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from agent import docking
from agent.base import Diverged
from agent.docking import DockingAgent, DockingConfig


def test_pairwise_sum_adds_in_numpys_order():
    rng = np.random.default_rng(0)
    for n in [*range(1, 300), 511, 512, 1000, 1024, 1800, 5003, 70001]:
        a = rng.random(n) * np.exp(rng.normal(size=n) * 4)  # spread magnitudes: the order shows
        assert docking._pairwise_sum(a, 0, n) == a.sum(), n


def test_squared_length_follows_einsum():
    rng = np.random.default_rng(1)
    for n in (1, 2, 7, 8, 9, 15, 320, 321):
        rows = rng.random((20, n)) * np.exp(rng.normal(size=(20, n)) * 3)
        expected = np.einsum("ij,ij->i", rows, rows)
        assert [docking._squared_length(r) for r in rows] == expected.tolist(), n


def _episodes(compiled: bool, config: DockingConfig, steps: int = 1500, seed: int = 3):
    """A seeded stream of sparse inputs, rewards, ends and learning-off stretches."""
    rng = np.random.default_rng(42)
    agent = DockingAgent(config, seed=seed, n_actions=4, mirror_actions=(1, 0, 2, 3) if config.mirror else (),
                         compiled=compiled)
    actions = [agent.begin_episode(rng.random(320) * (rng.random(320) < 0.1))]
    deltas = []
    for k in range(steps):
        obs = rng.random(320) * (rng.random(320) < 0.1)
        terminated = rng.random() < 0.04
        truncated = not terminated and rng.random() < 0.03
        reward = 1.0 if terminated else (-0.1 if rng.random() < 0.2 else 0.0)
        agent.learning = (k // 200) % 5 != 4  # evaluation stretches use the other random stream
        actions.append(agent.step(reward, obs, terminated, truncated))
        deltas.append(agent.last_delta)
        if actions[-1] is None:
            actions.append(agent.begin_episode(obs))
    return actions, deltas, agent


@pytest.mark.parametrize("config", [
    DockingConfig(),  # the thesis's settings
    DockingConfig(normalize_input=True, beta_a_train=30.0, lr_w=0.3, mirror=True, warmup_episodes=5),
    DockingConfig(n_features=50, rule="local", trace_lambda=0.7, mirror=True, lr_final=0.1, lr_decay_trials=40),
    DockingConfig(n_features=130, lr_w=5.0, beta_s=20.0),  # many rows move; sums over > 128 numbers
], ids=["thesis", "enact-like", "local-traces-decay", "wide"])
def test_compiled_steps_equal_the_reference_bit_for_bit(config):
    reference_actions, reference_deltas, reference = _episodes(False, config)
    actions, deltas, compiled = _episodes(True, config)
    assert actions == reference_actions
    assert deltas == reference_deltas
    for name in ("W", "Q", "trace_Q"):
        np.testing.assert_array_equal(getattr(compiled, name), getattr(reference, name), err_msg=name)
    assert not np.array_equal(compiled.W, DockingAgent(config, seed=3, n_actions=4, mirror_actions=(1, 0, 2, 3)
                                                       if config.mirror else ()).W)  # it learned


@pytest.mark.parametrize("compiled", [True, False])
def test_a_non_finite_update_writes_nothing(compiled):
    agent = DockingAgent(DockingConfig(), seed=0, compiled=compiled)
    rng = np.random.default_rng(2)
    agent.begin_episode(rng.random(320))
    W, Q = agent.W.copy(), agent.Q.copy()
    with pytest.raises(Diverged, match="non-finite"):
        agent.step(1e300, rng.random(320), False, False)  # delta is finite, W's moved rows are not
    np.testing.assert_array_equal(agent.W, W)
    np.testing.assert_array_equal(agent.Q, Q)


def test_mirrored_and_checked_input_follow_the_reference():
    rng = np.random.default_rng(3)
    I = rng.random(320)
    np.testing.assert_array_equal(docking.compiled_mirror(I, 32), I.reshape(10, 32)[:, ::-1].reshape(-1))
    ok, normalised = docking.compiled_checked_input(I, True)
    assert ok and normalised.tolist() == (I / np.linalg.norm(I)).tolist()
    assert docking.compiled_checked_input(np.zeros(320), True)[0]  # all zero stays all zero
    for bad in (np.nan, np.inf):
        I[7] = bad
        assert not docking.compiled_checked_input(I, False)[0]


def test_all_finite_sees_one_bad_number_anywhere():
    W, Q, trace = np.ones((4, 320)), np.ones((4, 4)), np.zeros((4, 4))
    assert docking.compiled_all_finite(W, Q, trace)
    for array, index in ((W, (3, 319)), (Q, (0, 0)), (trace, (2, 1))):
        array[index] = np.nan
        assert not docking.compiled_all_finite(W, Q, trace)
        array[index] = 0.5
