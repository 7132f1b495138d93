"""Feature-unit start from real views (agent/docking.py, beyond the thesis): spherical k-means."""

from __future__ import annotations

import numpy as np
import pytest

from agent.docking import DockingAgent, DockingConfig, features, view_prototypes


def clustered_views(rng: np.random.Generator, centres: np.ndarray, per_cluster: int) -> np.ndarray:
    noisy = [np.abs(c + 0.05 * rng.standard_normal((per_cluster, c.shape[0]))) for c in centres]
    return np.concatenate(noisy) * rng.uniform(0.2, 5.0, (per_cluster * len(centres), 1))  # any scale


def test_prototypes_recover_clusters_and_are_valid_feature_rows():
    rng = np.random.default_rng(0)
    centres = np.zeros((4, 40))
    for j in range(4):
        centres[j, 10 * j : 10 * j + 10] = 1.0  # four disjoint "landmark views"
    views = clustered_views(rng, centres, 30)
    prototypes = view_prototypes(views, 4, np.random.default_rng(1))
    assert prototypes.shape == (4, 40)
    assert (prototypes >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(prototypes, axis=1), 1.0)
    unit_centres = centres / np.linalg.norm(centres, axis=1, keepdims=True)
    similarity = prototypes @ unit_centres.T
    assert sorted(np.argmax(similarity, axis=1)) == [0, 1, 2, 3]  # one prototype per cluster
    assert similarity.max(axis=1).min() > 0.95
    again = view_prototypes(views, 4, np.random.default_rng(1))
    np.testing.assert_array_equal(prototypes, again)  # seeded


def test_prototypes_drop_zero_views_and_cap_k_at_distinct_views():
    views = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    prototypes = view_prototypes(views, 5, np.random.default_rng(0))
    assert prototypes.shape == (2, 3)  # [1,0,0] and [2,0,0] are one direction
    expected = {(1.0, 0.0, 0.0), (0.0, round(2 ** -0.5, 6), round(2 ** -0.5, 6))}
    assert {tuple(np.round(row, 6)) for row in prototypes} == expected


@pytest.mark.parametrize("views, k", [
    (np.zeros((3, 4)), 2),  # nothing but blank views
    (-np.ones((3, 4)), 2),  # negative pixels
    (np.full((3, 4), np.nan), 2),
    (np.ones(4), 2),  # not one view per row
    (np.ones((3, 4)), 0),
])
def test_prototypes_refuse_bad_input(views, k):
    with pytest.raises(ValueError):
        view_prototypes(views, k, np.random.default_rng(0))


def test_agent_starts_each_unit_on_a_view_and_each_view_has_its_unit():
    rng = np.random.default_rng(3)
    centres = np.zeros((6, 30))
    for j in range(6):
        centres[j, 5 * j : 5 * j + 5] = 1.0
    views = clustered_views(rng, centres, 20)
    agent = DockingAgent(DockingConfig(n_inputs=30, n_features=8, normalize_input=True), seed=0)
    assert agent.init_features_from_views(views) == 8  # 120 distinct views fill all 8 rows
    winners = {int(np.argmax(features(agent.W, agent._check_obs(c), 100.0))) for c in centres}
    assert len(winners) == 6  # every cluster is won by a unit of its own
    assert (agent.W >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(agent.W, axis=1), 1.0)
    with pytest.raises(ValueError):
        agent.init_features_from_views(np.ones((3, 29)))


def test_units_beyond_the_distinct_views_keep_their_random_start():
    agent = DockingAgent(DockingConfig(n_inputs=3, n_features=4), seed=0)
    random_rows = agent.W[2:].copy()
    assert agent.init_features_from_views(np.array([[1.0, 0, 0], [0, 0, 3.0], [0, 0, 1.0]])) == 2
    np.testing.assert_array_equal(agent.W[2:], random_rows)
    assert {tuple(row) for row in agent.W[:2]} == {(1.0, 0.0, 0.0), (0.0, 0.0, 1.0)}


def test_trace_lambda_zero_is_one_step_sarsa_and_traces_spread_delta_back():
    rng = np.random.default_rng(5)
    observations = [rng.uniform(0, 1, 10) for _ in range(3)]
    plain = DockingAgent(DockingConfig(n_inputs=10, n_features=3, lr_w=0.0), seed=2)
    traced = DockingAgent(DockingConfig(n_inputs=10, n_features=3, lr_w=0.0, trace_lambda=0.0), seed=2)
    for agent in (plain, traced):
        agent.begin_episode(observations[0])
        agent.step(0.0, observations[1], False, False)
        agent.step(1.0, observations[2], True, False)
    np.testing.assert_array_equal(plain.Q, traced.Q)

    lam, gamma, lr = 0.8, 0.9, 0.1
    agent = DockingAgent(DockingConfig(n_inputs=10, n_features=3, lr_w=0.0, lr_q=lr, trace_lambda=lam), seed=2)
    Q = agent.Q.copy()
    a0 = agent.begin_episode(observations[0])
    s0, s1 = (features(agent.W, o, 100.0) for o in observations[:2])
    a1 = agent.step(0.0, observations[1], False, False)
    trace = np.zeros_like(Q)
    trace[a0] += s0
    Q += lr * (0.0 + gamma * Q[a1] @ s1 - Q[a0] @ s0) * trace  # first delta, by hand
    np.testing.assert_allclose(agent.Q, Q)
    assert agent.step(1.0, observations[2], True, False) is None
    trace *= gamma * lam * (1.0 - s1)
    trace[a1] += s1
    Q += lr * (1.0 - Q[a1] @ s1) * trace  # terminal: v' = 0; the first pair shares this delta
    np.testing.assert_allclose(agent.Q, Q)
    assert np.abs(trace[a0] - (a0 == a1) * s1).max() > 0  # the first pair really was traced
    state = agent.state_dict()
    np.testing.assert_allclose(state["trace_Q"], trace)
    agent.begin_episode(observations[0])
    assert not agent.trace_Q.any()  # cleared at a new episode
    with pytest.raises(ValueError):
        DockingConfig(trace_lambda=1.5)


def test_a_state_without_traces_still_loads():
    agent = DockingAgent(DockingConfig(n_inputs=10, n_features=3), seed=1)
    state = agent.state_dict()
    del state["trace_Q"]
    restored = DockingAgent(DockingConfig(n_inputs=10, n_features=3), seed=9)
    restored.load_state_dict(state)
    np.testing.assert_array_equal(restored.Q, agent.Q)
    assert not restored.trace_Q.any()
