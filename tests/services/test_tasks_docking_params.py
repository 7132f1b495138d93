"""The docking task kind's params beyond the thesis: view start, input normalisation, gated curriculum."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from agent.docking import DockingAgent, DockingConfig
from services.tasks.docking import VIEW_SEED_BASE, Curriculum, check_params, make_learner


class CountingWorld(gymnasium.Env):
    """Episodes of one step whose success the test scripts; records the difficulty asked for."""

    observation_space = gymnasium.spaces.Box(0.0, 1.0, (1,), np.float32)
    action_space = gymnasium.spaces.Discrete(2)

    def __init__(self) -> None:
        self.difficulties: list[float] = []

    def reset(self, *, seed=None, options=None):
        self.difficulties.append(options["difficulty"])
        return np.zeros(1, np.float32), {}

    def step(self, action):
        success = bool(action)
        return np.zeros(1, np.float32), float(success), success, not success, {"success": success}


def test_new_params_are_checked_and_defaulted():
    out = check_params({"scenario": "complex"})
    assert (out["w_init_views"], out["curriculum"], out["gate_window"]) == (0, "linear", 20)
    good = {"scenario": "complex", "normalize_input": True, "w_init_spread": 0.1, "w_init_views": 50,
            "curriculum": "gated", "gate_success": 0.8, "gate_window": 10, "gate_step": 0.2}
    assert check_params(good) == {**good, "turn_actions": False, "n_features": 36, "curriculum_trials": 1000}
    for bad in ({"normalize_input": 1}, {"w_init_spread": 0}, {"w_init_spread": "a"}, {"w_init_views": -1},
                {"w_init_views": 1.5}, {"curriculum": "fast"}, {"gate_success": 1.5}, {"gate_success": "x"},
                {"gate_window": 0}, {"gate_window": 2.0}, {"gate_step": 0}):
        with pytest.raises(ValueError):
            check_params({"scenario": "complex", **bad})


def test_learner_starts_on_the_same_view_prototypes_as_in_process():
    params = check_params({"scenario": "simple", "w_init_views": 3, "normalize_input": True})
    learner = make_learner(params, seed=4)
    assert learner.config.normalize_input is True
    from sim.docking import DockingEnv

    env = DockingEnv(scenario="simple")
    try:
        views, _ = env.sample_views(3, seed=VIEW_SEED_BASE + 4)
    finally:
        env.close()
    in_process = DockingAgent(DockingConfig(n_features=4, normalize_input=True), seed=4)
    in_process.init_features_from_views(views)
    np.testing.assert_array_equal(learner.W, in_process.W)
    np.testing.assert_array_equal(learner.Q, in_process.Q)


def test_gated_curriculum_wrapper_grows_on_success_only():
    from services.tasks.docking import GatedCurriculum

    world = Curriculum(CountingWorld(), trials=100, gate=GatedCurriculum(threshold=1.0, window=2, step=0.5))
    for action in (0, 1, 1, 1, 1):
        world.reset()
        world.step(action)
    world.reset()
    world.reset()  # the episode left unfinished counts as a failure
    world.reset()
    assert world.env.difficulties == [0.0, 0.0, 0.0, 0.5, 0.5, 1.0, 1.0, 1.0]
    linear = Curriculum(CountingWorld(), trials=4)
    for _ in range(5):
        linear.reset()
    assert linear.env.difficulties == [0.25, 0.5, 0.75, 1.0, 1.0]


def test_rate_decay_params_reach_the_learner_and_bad_ones_are_refused():
    params = check_params({"scenario": "complex", "lr_final": 0.1, "lr_decay_start": 1000, "lr_decay_trials": 999})
    config = make_learner(params, seed=0).config
    assert (config.lr_final, config.lr_decay_start, config.lr_decay_trials) == (0.1, 1000, 999)
    for bad in ({"lr_final": 1.5}, {"lr_final": True}, {"lr_final": "0.1"}, {"lr_decay_start": -1},
                {"lr_decay_trials": 2.5}, {"lr_decay_start": False}):
        with pytest.raises(ValueError):
            check_params({"scenario": "complex", **bad})


def test_turn_step_reaches_the_world_and_bad_ones_are_refused():
    from services.tasks.docking import make_world

    params = check_params({"scenario": "complex", "turn_actions": True, "turn_step": 0.03})
    world = make_world(params, seed=0)
    try:
        assert world.unwrapped.turn_step == 0.03 and world.action_space.n == 6
    finally:
        world.close()
    for bad in ({"turn_step": 0}, {"turn_step": 0.6}, {"turn_step": float("nan")}, {"turn_step": True},
                {"turn_step": "0.03"}):
        with pytest.raises(ValueError, match="turn_step"):
            check_params({"scenario": "complex", **bad})


def test_mirror_param_sets_the_learners_action_mirror_and_bad_ones_are_refused():
    four = make_learner(check_params({"scenario": "simple", "mirror": True}), seed=0).config
    six = make_learner(check_params({"scenario": "complex", "turn_actions": True, "mirror": True}), seed=0).config
    plain = make_learner(check_params({"scenario": "simple"}), seed=0).config
    assert four.mirror_actions == (0, 1, 3, 2) and six.mirror_actions == (0, 1, 3, 2, 5, 4)
    assert plain.mirror_actions == ()
    for bad in ({"mirror": 1}, {"mirror": "yes"}, {"mirror": None}):
        with pytest.raises(ValueError, match="mirror"):
            check_params({"scenario": "simple", **bad})
