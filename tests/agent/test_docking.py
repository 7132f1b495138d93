"""Tests for agent/docking.py: the equations against torch autograd, invariants, the protocol."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agent.base import OnlineLearner
from agent.docking import (
    DockingAgent,
    DockingConfig,
    action_probs,
    delta_Q,
    delta_W_local,
    delta_W_nonlocal,
    features,
    rectify_normalize,
    sample_action,
    td_error,
    value,
)


def random_problem(rng: np.random.Generator, n_features=6, n_inputs=20, n_actions=4):
    W = rectify_normalize(rng.uniform(0, 1, (n_features, n_inputs)))
    Q = rng.normal(0, 1, (n_actions, n_features))
    I = rng.uniform(0, 1, n_inputs)
    return W, Q, I


def torch_value(W, Q, I, action, beta_s):
    """v(W, Q) by Eq. 3.1, 3.2 and 3.5, in torch so autograd gives dv/dW and dv/dQ."""
    Wt = torch.tensor(W, requires_grad=True)
    Qt = torch.tensor(Q, requires_grad=True)
    s = torch.softmax(beta_s * (Wt @ torch.tensor(I)), dim=0)
    v = Qt[action] @ s
    v.backward()
    return float(v.detach()), Wt.grad.numpy(), Qt.grad.numpy()


@pytest.mark.parametrize("beta_s", [1.0, 3.0, 100.0])
def test_nonlocal_dW_is_delta_times_autograd_gradient(beta_s):
    # Eq. 3.11-3.16: Delta W = delta dv/dW, with the beta_s of the softmax derivative folded
    # into the proportionality constant (delta_W_nonlocal returns the gradient / beta_s).
    rng = np.random.default_rng(1)
    for trial in range(5):
        W, Q, I = random_problem(rng)
        if beta_s == 100.0:
            I = I * 0.02  # keep the softmax soft enough that the gradient is not ~0
        action = int(rng.integers(4))
        delta = float(rng.normal())
        v, grad_W, _ = torch_value(W, Q, I, action, beta_s)
        dW = delta_W_nonlocal(delta, features(W, I, beta_s), I, Q, action)
        assert np.abs(grad_W).max() > 1e-6
        np.testing.assert_allclose(beta_s * dW, delta * grad_W, rtol=1e-9, atol=1e-12)


def test_dQ_is_delta_times_autograd_gradient():
    rng = np.random.default_rng(2)
    for trial in range(5):
        W, Q, I = random_problem(rng)
        action = int(rng.integers(4))
        delta = float(rng.normal())
        v, _, grad_Q = torch_value(W, Q, I, action, 2.0)
        s = features(W, I, 2.0)
        assert value(Q, s, action) == pytest.approx(v)
        np.testing.assert_allclose(delta_Q(delta, s, action, 4), delta * grad_Q, rtol=1e-12)


def test_forward_equations_match_torch():
    rng = np.random.default_rng(3)
    W, Q, I = random_problem(rng)
    s = features(W, I, 100.0)
    expected_s = torch.softmax(100.0 * torch.tensor(W @ I), 0).numpy()
    np.testing.assert_allclose(s, expected_s, rtol=1e-10)
    p = action_probs(Q, s, 2.0)
    np.testing.assert_allclose(p, torch.softmax(2.0 * torch.tensor(Q @ s), 0).numpy(), rtol=1e-10)
    assert td_error(1.0, 0.5, 0.2, 0.9) == pytest.approx(1.0 + 0.45 - 0.2)
    # beta = 100 on large activations must not overflow
    assert np.all(np.isfinite(features(W, I * 1e3, 100.0)))


def test_local_rule_drops_the_bracket():
    rng = np.random.default_rng(4)
    W, Q, I = random_problem(rng)
    s = features(W, I, 1.0)
    np.testing.assert_allclose(delta_W_local(0.3, s, I), 0.3 * np.outer(s, I))
    # with a one-hot state the non-local bracket vanishes: learning has converged (Sec. 3.3.2)
    one_hot = np.eye(W.shape[0])[2]
    assert np.abs(delta_W_nonlocal(0.7, one_hot, I, Q, 1)).max() == 0.0


def test_rectify_normalize_invariants():
    rng = np.random.default_rng(5)
    raw = rng.normal(0, 1, (7, 30))
    W = rectify_normalize(raw)
    assert np.all(W >= 0)
    np.testing.assert_allclose(np.linalg.norm(W, axis=1), 1.0)
    np.testing.assert_allclose(W[raw <= 0], 0.0)
    dead = raw.copy()
    dead[3] = -1.0
    fallback = rectify_normalize(rng.uniform(0, 1, (7, 30)))
    W2 = rectify_normalize(dead, fallback=fallback)
    np.testing.assert_allclose(W2[3], fallback[3])
    with pytest.raises(ValueError, match="all zero"):
        rectify_normalize(dead)


def test_sample_action_follows_probabilities():
    rng = np.random.default_rng(6)
    probs = np.array([0.1, 0.6, 0.0, 0.3])
    counts = np.bincount([sample_action(probs, rng) for _ in range(20000)], minlength=4)
    np.testing.assert_allclose(counts / 20000, probs, atol=0.015)
    assert counts[2] == 0


def test_agent_implements_protocol_and_weights_stay_valid():
    agent = DockingAgent(DockingConfig(n_features=8), seed=0)
    assert isinstance(agent, OnlineLearner)
    rng = np.random.default_rng(7)
    action = agent.begin_episode(rng.uniform(0, 1, 320).astype(np.float32))
    W0 = agent.W.copy()
    for t in range(30):
        assert 0 <= action < 4
        action = agent.step(float(t % 7 == 0), rng.uniform(0, 1, 320), False, t == 29)
    assert action is None
    assert not np.allclose(agent.W, W0)
    assert np.all(agent.W >= 0)
    np.testing.assert_allclose(np.linalg.norm(agent.W, axis=1), 1.0)


@pytest.mark.parametrize("rule", ["nonlocal", "local"])
def test_one_step_update_matches_the_equations(rule):
    config = DockingConfig(n_features=3, beta_s=2.0, lr_q=0.3, lr_w=0.2, rule=rule)
    agent = DockingAgent(config, seed=3, n_inputs=10)
    rng = np.random.default_rng(8)
    I0, I1 = rng.uniform(0, 1, 10), rng.uniform(0, 1, 10)
    a0 = agent.begin_episode(I0)
    W, Q = agent.W.copy(), agent.Q.copy()
    agent.step(1.0, I1, True, False)  # terminal: v' = 0
    s0 = features(W, I0, 2.0)
    delta = 1.0 - value(Q, s0, a0)
    np.testing.assert_allclose(agent.Q, Q + 0.3 * delta_Q(delta, s0, a0, 4))
    if rule == "nonlocal":
        dW = delta_W_nonlocal(delta, s0, I0, Q, a0)
    else:
        dW = delta_W_local(delta, s0, I0)
    expected_W = rectify_normalize(W + 0.2 * dW)
    np.testing.assert_allclose(agent.W, expected_W)
    # a bootstrapped (non-terminal) step: delta uses gamma * v' of the sampled next action
    agent2 = DockingAgent(config, seed=3, n_inputs=10)
    a0 = agent2.begin_episode(I0)
    W, Q = agent2.W.copy(), agent2.Q.copy()
    state = agent2.state_dict()
    a1 = agent2.step(0.0, I1, False, False)
    s0, s1 = features(W, I0, 2.0), features(W, I1, 2.0)
    delta = 0.9 * value(Q, s1, a1) - value(Q, s0, a0)
    np.testing.assert_allclose(agent2.Q, Q + 0.3 * delta_Q(delta, s0, a0, 4))
    assert state["pending_action"][0] == a0


def test_learning_false_freezes_weights_and_uses_test_beta():
    agent = DockingAgent(DockingConfig(n_features=4), seed=1)
    agent.Q[:] = 0.0
    agent.Q[2] = 0.05  # beta 100 makes action 2 near-certain (e^5 vs 1); beta 2 does not
    agent.learning = False
    W, Q = agent.W.copy(), agent.Q.copy()
    rng = np.random.default_rng(9)
    actions = [agent.begin_episode(rng.uniform(0, 1, 320))]
    for t in range(200):
        actions.append(agent.step(1.0, rng.uniform(0, 1, 320), False, False))
    np.testing.assert_array_equal(agent.W, W)
    np.testing.assert_array_equal(agent.Q, Q)
    assert np.mean(np.array(actions) == 2) > 0.9
    agent.learning = True
    train_actions = [agent.step(0.0, rng.uniform(0, 1, 320), False, False) for _ in range(200)]
    assert np.mean(np.array(train_actions) == 2) < 0.5


def test_state_dict_round_trip_resumes_exactly():
    rng = np.random.default_rng(10)
    inputs = rng.uniform(0, 1, (40, 320))
    a = DockingAgent(DockingConfig(n_features=5), seed=4)
    a.begin_episode(inputs[0])
    for t in range(1, 10):
        a.step(float(t == 5), inputs[t], False, False)
    state = a.state_dict()
    assert any(key.endswith("rng_state") for key in state)
    b = DockingAgent(DockingConfig(n_features=5), seed=99)
    b.load_state_dict(state)
    for t in range(10, 40):
        act_a = a.step(float(t % 9 == 0), inputs[t], False, False)
        act_b = b.step(float(t % 9 == 0), inputs[t], False, False)
        assert act_a == act_b
    np.testing.assert_array_equal(a.W, b.W)
    np.testing.assert_array_equal(a.Q, b.Q)


def test_load_state_dict_refuses_bad_state():
    agent = DockingAgent(DockingConfig(n_features=4))
    other = DockingAgent(DockingConfig(n_features=36)).state_dict()
    with pytest.raises(ValueError, match="shape"):
        agent.load_state_dict(other)
    state = agent.state_dict()
    del state["Q"]
    with pytest.raises(ValueError, match="missing"):
        agent.load_state_dict(state)
    state = agent.state_dict()
    state["W"] = -state["W"]
    with pytest.raises(ValueError, match="non-negative"):
        agent.load_state_dict(state)


def test_bad_input_raises_value_error():
    agent = DockingAgent(DockingConfig())
    with pytest.raises(ValueError, match="no episode"):
        agent.step(0.0, np.zeros(320), False, False)
    with pytest.raises(ValueError, match="shape"):
        agent.begin_episode(np.zeros(319))
    with pytest.raises(ValueError, match="NaN"):
        agent.begin_episode(np.full(320, np.nan))
    agent.begin_episode(np.zeros(320))
    with pytest.raises(ValueError, match="reward"):
        agent.step(float("inf"), np.zeros(320), False, False)
    with pytest.raises(ValueError, match="rule"):
        DockingConfig(rule="hebb")
    with pytest.raises(ValueError, match="n_features"):
        DockingConfig(n_features=0)
    with pytest.raises(ValueError, match="gamma"):
        DockingConfig(gamma=1.5)
    with pytest.raises(ValueError, match="lr_q"):
        DockingConfig(lr_q=True)  # strict: a boolean is not a rate
    with pytest.raises(ValueError, match="config"):
        DockingAgent({"n_features": 4})
    with pytest.raises(ValueError, match="n_actions"):
        DockingAgent(DockingConfig(), n_actions=1)
    with pytest.raises(ValueError, match="mirror_actions"):
        DockingAgent(DockingConfig(mirror=True), n_actions=4, mirror_actions=(0, 1, 2))


def test_abort_episode_drops_pending_transition():
    agent = DockingAgent(DockingConfig())
    agent.begin_episode(np.ones(320) / 320)
    agent.abort_episode()
    W, Q = agent.W.copy(), agent.Q.copy()
    with pytest.raises(ValueError, match="no episode"):
        agent.step(1.0, np.zeros(320), True, False)
    np.testing.assert_array_equal(agent.Q, Q)
    np.testing.assert_array_equal(agent.W, W)


def synthetic_patterns(rng: np.random.Generator, n_inputs=40):
    """4 non-overlapping bar patterns plus pixel noise; pattern k is rewarded for action k."""
    patterns = np.zeros((4, n_inputs))
    width = n_inputs // 4
    for k in range(4):
        patterns[k, k * width : (k + 1) * width] = 1.0
    return patterns


@pytest.mark.parametrize("rule", ["nonlocal", "local"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_learns_a_tiny_synthetic_task(rule, seed):
    # One-step episodes: a pattern is shown; the matching action ends the episode with reward 1,
    # any other action ends it with reward 0. Features and the mapping must both be learned.
    rng = np.random.default_rng(11)
    patterns = synthetic_patterns(rng)
    config = DockingConfig(n_features=6, rule=rule)
    agent = DockingAgent(config, seed=seed, n_inputs=40)

    def noisy(k):
        return np.clip(patterns[k] + rng.normal(0, 0.1, 40), 0, 1)

    def test_accuracy():
        agent.learning = False
        correct = 0
        for trial in range(100):
            k = trial % 4
            correct += agent.begin_episode(noisy(k)) == k
            agent.abort_episode()
        agent.learning = True
        return correct / 100

    assert test_accuracy() < 0.6
    for trial in range(600):
        k = int(rng.integers(4))
        action = agent.begin_episode(noisy(k))
        agent.step(float(action == k), noisy(k), True, False)
    assert test_accuracy() == 1.0


def test_normalize_input_makes_h_a_cosine_and_updates_use_the_unit_input():
    config = DockingConfig(n_features=3, beta_s=2.0, lr_q=0.3, lr_w=0.2, normalize_input=True)
    agent = DockingAgent(config, seed=3, n_inputs=10)
    rng = np.random.default_rng(9)
    I0, I1 = rng.uniform(0, 1, 10) * 0.05, rng.uniform(0, 1, 10) * 3.0  # faint and bright views
    unit0 = I0 / np.linalg.norm(I0)
    a0 = agent.begin_episode(I0)
    W, Q = agent.W.copy(), agent.Q.copy()
    # scaling the view does not change the greedy choice: h = cos(W_j, I)
    assert agent.greedy_action(I0) == agent.greedy_action(I0 * 40.0)
    agent.step(1.0, I1, True, False)
    s0 = features(W, unit0, 2.0)
    delta = 1.0 - value(Q, s0, a0)
    np.testing.assert_allclose(agent.Q, Q + 0.3 * delta_Q(delta, s0, a0, 4))
    np.testing.assert_allclose(agent.W, rectify_normalize(W + 0.2 * delta_W_nonlocal(delta, s0, unit0, Q, a0)))
    # the raw-input agent sees a different (unnormalised) h, so its update differs
    raw = DockingAgent(DockingConfig(n_features=3, beta_s=2.0, lr_q=0.3, lr_w=0.2), seed=3, n_inputs=10)
    raw.begin_episode(I0)
    raw.step(1.0, I1, True, False)
    assert not np.allclose(raw.W, agent.W)
    # an all-black view stays zero instead of dividing by zero
    assert agent.begin_episode(np.zeros(10)) in range(4)


@pytest.mark.parametrize("trace_lambda", [0.0, 0.8])
def test_a_runaway_update_raises_diverged_and_leaves_every_weight_as_it_was(trace_lambda):
    """A reward of 1e300 (past the contract's range) would make W's row norms overflow and W NaN;
    the learner refuses the update before writing anything, so its weights stay finite."""
    from agent.base import Diverged

    agent = DockingAgent(DockingConfig(n_features=4, trace_lambda=trace_lambda), seed=1, n_inputs=10)
    I = np.linspace(0.1, 1.0, 10)
    agent.begin_episode(I)
    agent.step(0.5, I, False, False)  # one ordinary update, so the traces are not zero
    before = {k: v.copy() for k, v in agent.state_dict().items()}
    with pytest.raises(Diverged):
        for _ in range(50):
            agent.step(1e300, I, False, False)
            assert agent.weights_finite()
    assert agent.weights_finite()
    after = agent.state_dict()
    if trace_lambda == 0.0:  # (with traces, updates before the overflow changed them, finitely)
        for key in ("W", "Q", "trace_Q"):
            np.testing.assert_array_equal(after[key], before[key], err_msg=key)
