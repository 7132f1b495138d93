"""sim/docking_starts.py: the one curriculum, close starts and warm-up looks of the docking world."""

from __future__ import annotations

import numpy as np
import pytest

from sim.docking_starts import DockingStarts, DockingStartsConfig, GatedCurriculum


def test_the_linear_curriculum_grows_the_region_with_the_training_episode():
    plan = DockingStarts(DockingStartsConfig(curriculum_trials=1000), "complex", False, seed=0)
    assert [plan.difficulty(k) for k in (0, 250, 999, 1000, 5000)] == [0.0, 0.25, 0.999, 1.0, 1.0]
    assert plan.options("training", 500) == {"difficulty": 0.5}
    assert plan.options("evaluation", 3) == {"difficulty": 1.0}  # tests start in the full region
    assert DockingStarts(DockingStartsConfig(curriculum_trials=0), "complex", False, 0).difficulty(0) == 1.0
    simple = DockingStarts(DockingStartsConfig(), "simple", False, seed=0)
    assert simple.options("training", 10) is None and simple.options("evaluation", 0) is None


def test_the_gated_curriculum_grows_only_after_a_window_of_success_and_judges_each_size_afresh():
    gate = GatedCurriculum(threshold=0.75, window=4, step=0.25, floor_trials=10**6)
    assert gate.difficulty == 0.0
    for success in (True, True, False, True):  # 3 of 4 = 0.75: enough
        gate.record(success)
    assert gate.difficulty == pytest.approx(0.25, abs=1e-5)
    for success in (True, True, True):  # the window is not full at the new size yet
        gate.record(success)
    assert gate.gated == 0.25
    gate.record(False)  # 3 of 4 again
    assert gate.gated == 0.5
    for _ in range(12):
        gate.record(False)
    assert gate.gated == 0.5  # failures never grow it
    stalled = GatedCurriculum(threshold=1.0, window=3, step=0.5, floor_trials=10)
    for _ in range(5):
        stalled.record(False)
    assert stalled.difficulty == pytest.approx(0.5)  # the linear floor: 5 of 10 trials


def test_a_gated_plan_hears_only_training_outcomes():
    config = DockingStartsConfig(curriculum="gated", gate_success=1.0, gate_window=2, gate_step=0.5,
                                 curriculum_trials=10**6)
    plan = DockingStarts(config, "complex", False, seed=0)
    for kind in ("evaluation", "evaluation", "warmup"):
        plan.finished(kind, 0, True)
    assert plan.difficulty(0) == pytest.approx(0.0, abs=1e-5)
    plan.finished("training", 0, True)
    plan.finished("training", 1, True)
    assert plan.options("training", 2)["difficulty"] == pytest.approx(0.5, abs=1e-5)


def test_close_starts_are_a_share_of_training_episodes_drawn_per_episode():
    plan = DockingStarts(DockingStartsConfig(close_starts=0.2), "complex", False, seed=3)
    close = [plan.close_start(k) for k in range(2000)]
    assert 0.17 < np.mean(close) < 0.23
    assert close == [plan.close_start(k) for k in range(2000)]  # the same episode is always the same
    other = DockingStarts(DockingStartsConfig(close_starts=0.2), "complex", False, seed=4)
    assert close != [other.close_start(k) for k in range(2000)]
    k = close.index(True)
    assert plan.options("training", k)["start"] == "close"
    assert not any(DockingStarts(DockingStartsConfig(), "complex", False, 3).close_start(k) for k in range(100))


def test_aliased_starts_are_a_share_of_their_own_and_close_starts_win():
    plan = DockingStarts(DockingStartsConfig(aliased_starts=0.2), "complex", False, seed=3)
    aliased = [plan.aliased_start(k) for k in range(2000)]
    assert 0.17 < np.mean(aliased) < 0.23 and aliased == [plan.aliased_start(k) for k in range(2000)]
    assert plan.options("training", aliased.index(True))["start"] == "aliased"
    assert plan.options("evaluation", aliased.index(True)) == {"difficulty": 1.0}  # tests keep the thesis's starts
    both = DockingStarts(DockingStartsConfig(close_starts=0.5, aliased_starts=0.5), "complex", False, seed=3)
    kinds = [(both.options("training", k) or {}).get("start") for k in range(2000)]
    assert not any(both.close_start(k) and both.aliased_start(k) for k in range(2000))
    assert 0.45 < kinds.count("close") / 2000 < 0.55 and 0.2 < kinds.count("aliased") / 2000 < 0.3  # 0.5 of the rest
    assert not any(DockingStarts(DockingStartsConfig(), "complex", False, 3).aliased_start(k) for k in range(100))


def test_warmup_looks_are_one_step_views_with_the_heading_spread():
    plan = DockingStarts(DockingStartsConfig(), "complex", turn_actions=False, seed=0)
    assert plan.options("warmup", 0) == {"difficulty": 1.0, "start": "view", "yaw_std": 0.05}
    assert plan.max_steps("warmup") == 1 and plan.max_steps("training") is None
    turns = DockingStarts(DockingStartsConfig(), "complex", turn_actions=True, seed=0)
    assert turns.options("warmup", 0)["yaw_std"] == 0.15
    assert DockingStarts(DockingStartsConfig(view_yaw_std=0.3), "simple", False, 0).options("warmup", 0) == \
        {"start": "view", "yaw_std": 0.3}
    yawed = DockingStarts(DockingStartsConfig(start_yaw_std=0.1), "simple", False, 0)
    assert yawed.options("training", 0) == {"yaw_std": 0.1} and yawed.options("evaluation", 0) is None
