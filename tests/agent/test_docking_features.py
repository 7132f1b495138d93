"""Beyond-the-thesis options of agent/docking.py: feature units started on views (spherical k-means), the
view warm-up from the stream, traces, rate decay, the mirror, the separate evaluation stream."""

from __future__ import annotations

import numpy as np
import pytest

from agent.docking import (DockingAgent, DockingConfig, features, mirror_input, rate_factor, training_beta,
                           value, view_prototypes)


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
    agent = DockingAgent(DockingConfig(n_features=8, normalize_input=True), seed=0, n_inputs=30)
    assert agent.init_features_from_views(views) == 8  # 120 distinct views fill all 8 rows
    winners = {int(np.argmax(features(agent.W, agent._check_obs(c), 100.0))) for c in centres}
    assert len(winners) == 6  # every cluster is won by a unit of its own
    assert (agent.W >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(agent.W, axis=1), 1.0)
    with pytest.raises(ValueError):
        agent.init_features_from_views(np.ones((3, 29)))


def test_units_beyond_the_distinct_views_keep_their_random_start():
    agent = DockingAgent(DockingConfig(n_features=4), seed=0, n_inputs=3)
    random_rows = agent.W[2:].copy()
    assert agent.init_features_from_views(np.array([[1.0, 0, 0], [0, 0, 3.0], [0, 0, 1.0]])) == 2
    np.testing.assert_array_equal(agent.W[2:], random_rows)
    assert {tuple(row) for row in agent.W[:2]} == {(1.0, 0.0, 0.0), (0.0, 0.0, 1.0)}


def test_trace_lambda_zero_is_one_step_sarsa_and_traces_spread_delta_back():
    rng = np.random.default_rng(5)
    observations = [rng.uniform(0, 1, 10) for _ in range(3)]
    plain = DockingAgent(DockingConfig(n_features=3, lr_w=0.0), seed=2, n_inputs=10)
    traced = DockingAgent(DockingConfig(n_features=3, lr_w=0.0, trace_lambda=0.0), seed=2, n_inputs=10)
    for agent in (plain, traced):
        agent.begin_episode(observations[0])
        agent.step(0.0, observations[1], False, False)
        agent.step(1.0, observations[2], True, False)
    np.testing.assert_array_equal(plain.Q, traced.Q)

    lam, gamma, lr = 0.8, 0.9, 0.1
    agent = DockingAgent(DockingConfig(n_features=3, lr_w=0.0, lr_q=lr, trace_lambda=lam), seed=2, n_inputs=10)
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
    agent = DockingAgent(DockingConfig(n_features=3), seed=1, n_inputs=10)
    state = agent.state_dict()
    del state["trace_Q"]
    restored = DockingAgent(DockingConfig(n_features=3), seed=9, n_inputs=10)
    restored.load_state_dict(state)
    np.testing.assert_array_equal(restored.Q, agent.Q)
    assert not restored.trace_Q.any()


def test_rate_factor_holds_then_falls_linearly_to_the_final_fraction():
    factors = [rate_factor(t, 1000, 999, 0.1) for t in range(2000)]
    assert factors[:1001] == [1.0] * 1001
    assert factors[1500] == pytest.approx(1.0 - 0.9 * 500 / 999)
    assert factors[1999] == pytest.approx(0.1) and rate_factor(5000, 1000, 999, 0.1) == pytest.approx(0.1)
    assert all(a >= b for a, b in zip(factors, factors[1:]))
    assert rate_factor(5000, 0, 10, 1.0) == 1.0  # the thesis's constant rates
    assert rate_factor(3, 3, 0, 0.25) == 0.25  # no decay span: the final rate at once


def test_training_beta_rises_geometrically_on_the_rate_clock():
    betas = [training_beta(t, 1000, 1000, 30.0, 300.0) for t in range(2500)]
    assert betas[:1001] == [30.0] * 1001
    assert betas[1500] == pytest.approx(30.0 * 10 ** 0.5)  # half-way in log: the geometric mean
    assert betas[2000] == pytest.approx(300.0) and betas[2499] == pytest.approx(300.0)
    assert all(a <= b for a, b in zip(betas, betas[1:]))
    assert training_beta(5000, 0, 10, 30.0, None) == 30.0  # the thesis's constant temperature
    assert training_beta(3, 3, 0, 30.0, 90.0) == 90.0  # no span: the final temperature at once


def test_the_agent_draws_training_actions_at_the_scheduled_temperature():
    rng = np.random.default_rng(4)
    inputs = rng.uniform(0, 1, (8, 320))
    agent = DockingAgent(DockingConfig(n_features=5, beta_a_train=2.0, beta_a_final=50.0, lr_decay_start=1,
                                       lr_decay_trials=2, q_init_scale=0.5), seed=3)
    seen = []
    for episode in range(4):  # episodes 0-3; the rise starts at episode 1 and ends at 3
        agent.begin_episode(inputs[2 * episode])
        seen.append(agent.beta_a)
        agent.step(0.0, inputs[2 * episode + 1], False, True)
    assert seen == pytest.approx([2.0, 2.0, 10.0, 50.0])
    agent.learning = False
    assert agent.beta_a == agent.config.beta_a_test
    # past the rise, the scheduled agent draws exactly as one trained at beta 50 throughout, in the compiled
    # and the reference path, and not as one at beta 2 (the same seed gives the same W, Q and draws)
    views = rng.uniform(0, 1, (60, 320))

    def actions(config, compiled):
        twin = DockingAgent(config, seed=8, compiled=compiled)
        twin.episodes_learned = 100  # the clock is past the rise
        return [twin.begin_episode(x) for x in views]

    scheduled = actions(agent.config, True)
    assert scheduled == actions(agent.config, False)
    assert scheduled == actions(agent.config.model_copy(update={"beta_a_train": 50.0, "beta_a_final": None}), True)
    assert scheduled != actions(agent.config.model_copy(update={"beta_a_final": None}), True)


def test_rate_decay_scales_both_updates_by_episode_and_survives_a_checkpoint():
    rng = np.random.default_rng(12)
    inputs = rng.uniform(0, 1, (6, 320))
    base = dict(n_features=5, lr_q=0.4, lr_w=0.5)
    decayed = DockingAgent(DockingConfig(**base, lr_final=0.25, lr_decay_start=1, lr_decay_trials=0), seed=2)
    reference = DockingAgent(DockingConfig(**base), seed=2)
    for agent in (decayed, reference):  # episode 0: full rates in both, same draws
        agent.begin_episode(inputs[0])
        agent.step(1.0, inputs[1], True, False)
    np.testing.assert_array_equal(decayed.Q, reference.Q)
    assert decayed.episodes_learned == 1
    restored = DockingAgent(decayed.config, seed=99)
    restored.load_state_dict(decayed.state_dict())
    assert restored.episodes_learned == 1
    Q, W = restored.Q.copy(), restored.W.copy()
    action = restored.begin_episode(inputs[2])  # episode 1: quarter rates
    restored.step(1.0, inputs[3], True, False)
    s = features(W, restored._check_obs(inputs[2]), 100.0)
    delta = 1.0 - value(Q, s, action)
    np.testing.assert_allclose(restored.Q[action], Q[action] + 0.25 * 0.4 * delta * s)
    restored.learning = False  # test episodes do not advance the clock
    restored.begin_episode(inputs[4])
    assert restored.episodes_learned == 2
    old = {k: v for k, v in decayed.state_dict().items() if k != "episodes_learned"}
    restored.load_state_dict(old)  # a checkpoint from before the decay existed: clock at 0
    assert restored.episodes_learned == 0
    with pytest.raises(ValueError, match="lr_final"):
        DockingConfig(lr_final=1.5)
    with pytest.raises(ValueError, match="lr_decay_start"):
        DockingConfig(lr_decay_start=-1)


def test_mirror_input_reverses_each_row_and_is_its_own_inverse():
    I = np.arange(12.0)  # 3 rows of 4 pixels
    np.testing.assert_array_equal(mirror_input(I, 4), [3, 2, 1, 0, 7, 6, 5, 4, 11, 10, 9, 8])
    np.testing.assert_array_equal(mirror_input(mirror_input(I, 4), 4), I)


def mirror_world(mirror: bool) -> tuple[DockingAgent, np.ndarray, np.ndarray]:
    """Two units started on a 'landmark left' and a 'landmark right' view of a 2 x 4 image."""
    left_view = np.array([1.0, 0.5, 0, 0, 1.0, 0, 0, 0])
    right_view = mirror_input(left_view, 4)
    config = DockingConfig(n_features=2, beta_a_train=1.0, mirror=mirror)
    agent = DockingAgent(config, seed=3, n_inputs=8, n_actions=4, image_width=4, mirror_actions=(0, 1, 3, 2))
    agent.W[:] = np.stack([left_view, right_view]) / np.linalg.norm(left_view)
    return agent, left_view, right_view


@pytest.mark.parametrize("mirror", [False, True])
def test_mirror_teaches_the_unseen_side(mirror):
    """Rewarded only for stepping left when the landmark is on the left; with the mirror the
    agent also learns to step right when it is on the right (left = 2, right = 3)."""
    agent, left_view, right_view = mirror_world(mirror)
    q_right_before = agent.Q[:, 1].copy()
    for _ in range(300):
        action = agent.begin_episode(left_view)
        agent.step(1.0 if action == 2 else 0.0, left_view, terminated=True, truncated=False)
    assert agent.greedy_action(left_view) == 2
    if mirror:
        assert agent.greedy_action(right_view) == 3
        assert agent.Q[3, 1] > 0.9 and agent.Q[2, 1] < 0.1
    else:  # the right-view unit never won, so its action values never moved
        np.testing.assert_allclose(agent.Q[:, 1], q_right_before, atol=1e-9)


def test_mirrored_update_is_the_real_update_of_the_mirrored_transition():
    agent, left_view, right_view = mirror_world(True)
    plain, _, _ = mirror_world(False)
    plain.W, plain.Q = agent.W.copy(), agent.Q.copy()
    agent.rng = np.random.default_rng(7)
    plain.rng = np.random.default_rng(7)
    a = agent.begin_episode(left_view)
    assert plain.begin_episode(left_view) == a
    next_a = agent.step(0.5, right_view, terminated=False, truncated=False)
    assert plain.step(0.5, right_view, terminated=False, truncated=False) == next_a
    # by hand: the mirrored transition (right view, mirrored action) -> (left view, mirrored next action)
    s_next = features(plain.W, left_view, plain.config.beta_s)
    plain._learn(right_view, (0, 1, 3, 2)[a], 0.5, value(plain.Q, s_next, (0, 1, 3, 2)[next_a]), traces=False)
    np.testing.assert_allclose(agent.W, plain.W, atol=1e-12)
    np.testing.assert_allclose(agent.Q, plain.Q, atol=1e-12)


@pytest.mark.parametrize("bad", [dict(mirror_actions=(0, 1, 2)), dict(mirror_actions=(1, 2, 3, 0)),
                                 dict(mirror_actions=("a", 1, 3, 2)), dict(mirror_actions=(0, 1, 3, 2), image_width=7)])
def test_bad_mirror_settings_are_refused(bad):
    with pytest.raises(ValueError, match="mirror_actions|image_width"):
        DockingAgent(DockingConfig(mirror=True), n_inputs=8, n_actions=4, **{"image_width": 4, **bad})


def test_the_view_warmup_explores_learns_nothing_then_starts_W_on_its_views():
    rng = np.random.default_rng(3)
    centres = np.eye(3, 12)[[0, 1, 2]] + np.eye(3, 12, 6)  # three distinct views
    agent = DockingAgent(DockingConfig(n_features=3, warmup_episodes=4, w_init_spread=0.1), seed=1, n_inputs=12)
    W0, Q0 = agent.W.copy(), agent.Q.copy()
    seen = []
    for episode in range(4):
        assert agent.warming_up
        view = centres[episode % 3] * rng.uniform(0.5, 2.0)
        seen.append(view)
        agent.begin_episode(view)
        agent.step(1.0, view, True, False)  # rewarded, yet nothing is learned while warming up
        if episode < 3:
            np.testing.assert_array_equal(agent.Q, Q0)
            np.testing.assert_array_equal(agent.W, W0)
    assert not agent.warming_up and agent.episodes_learned == 0
    np.testing.assert_array_equal(agent.Q, Q0)  # Q untouched: only W starts on the views
    winners = {int(np.argmax(agent.W @ (c / np.linalg.norm(c)))) for c in centres}
    assert len(winners) == 3  # each view now has a unit of its own
    np.testing.assert_allclose(np.sort(np.max(agent.W @ (centres / np.linalg.norm(centres, axis=1)[:, None]).T, axis=0)),
                               1.0, atol=1e-9)
    agent.begin_episode(seen[0])
    assert agent.episodes_learned == 1  # the first learning episode starts the decay clock


def test_a_checkpoint_in_the_middle_of_the_warmup_resumes_it():
    config = DockingConfig(n_features=2, warmup_episodes=3)
    agent = DockingAgent(config, seed=0, n_inputs=6)
    agent.begin_episode(np.array([1.0, 0, 0, 0, 0, 0]))
    agent.step(0.0, np.array([0, 1.0, 0, 0, 0, 0]), False, True)
    restored = DockingAgent(config, seed=5, n_inputs=6)
    restored.load_state_dict(agent.state_dict())
    assert restored.warmup_left == 2 and len(restored._warmup_views) == 2
    for twin in (agent, restored):
        for _ in range(2):
            twin.begin_episode(np.array([0, 0, 0, 0, 1.0, 0]))
            twin.step(0.0, np.array([0, 0, 0, 0, 0, 1.0]), False, True)
    np.testing.assert_array_equal(agent.W, restored.W)
    assert not restored.warming_up


def test_evaluation_episodes_do_not_change_what_training_does():
    rng = np.random.default_rng(4)
    inputs = rng.uniform(0, 1, (200, 10))

    def train(with_evaluation: bool) -> DockingAgent:
        agent = DockingAgent(DockingConfig(n_features=3, beta_a_train=5.0), seed=2, n_inputs=10)
        for episode in range(20):
            if with_evaluation and episode % 4 == 0:  # an evaluation episode between training episodes
                agent.learning = False
                agent.begin_episode(inputs[episode])
                for t in range(5):
                    agent.step(0.0, inputs[episode + t], False, t == 4)
                agent.learning = True
            agent.begin_episode(inputs[episode])
            for t in range(5):
                agent.step(float(t == 4), inputs[episode + 50 + t], t == 4, False)
        return agent

    plain, interleaved = train(False), train(True)
    np.testing.assert_array_equal(plain.W, interleaved.W)
    np.testing.assert_array_equal(plain.Q, interleaved.Q)
    assert plain.episodes_learned == interleaved.episodes_learned == 20
