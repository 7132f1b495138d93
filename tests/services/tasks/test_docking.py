"""The docking task kind: one settings model, presets as data, and its two halves."""

from __future__ import annotations

import numpy as np
import pytest

from services.settings_models import SettingsError, resolve
from services.tasks import get_kind
from services.tasks.docking.settings import DockingSettings
from services.tasks.presets import preset_entry, resolve_settings
from sim.preprocess import centred_roi, docking_input

KIND = get_kind("docking")


def test_the_defaults_are_the_thesis_and_the_complex_scenario_has_36_units():
    simple, complex_ = DockingSettings(), DockingSettings(scenario="complex")
    assert (simple.n_features, complex_.n_features) == (4, 36)
    assert (simple.beta_s, simple.beta_a_train, simple.beta_a_test, simple.gamma) == (100.0, 2.0, 100.0, 0.9)
    assert (simple.rule, simple.max_steps, complex_.curriculum_trials, simple.warmup_episodes) == ("nonlocal", 25, 1000, 0)
    assert DockingSettings(scenario="complex", n_features=8).n_features == 8


@pytest.mark.parametrize("bad, field", [({"lr_q": -0.1}, "lr_q"), ({"lr_final": 1.5}, "lr_final"),
                                        ({"mirror": 1}, "mirror"), ({"lr_q": True}, "lr_q"),
                                        ({"scenario": "medium"}, "scenario"), ({"n_features": 2.5}, "n_features"),
                                        ({"turn_step": 0.6}, "turn_step"), ({"gate_window": 0}, "gate_window"),
                                        ({"lr_w": float("nan")}, "lr_w"), ({"w_init_views": 500}, "w_init_views")])
def test_a_bad_value_is_refused_with_its_field(bad, field):
    with pytest.raises(SettingsError) as info:
        resolve(DockingSettings, bad)
    assert [e["loc"] for e in info.value.errors] == [[field]]


def test_presets_pick_their_entry_from_the_scenario_and_the_request_wins():
    settings, entry = resolve_settings(KIND, "enact", {"scenario": "complex"})
    assert entry["entry"] == "complex" and settings.beta_a_train == 30.0 and settings.warmup_episodes == 250
    settings, entry = resolve_settings(KIND, "enact", {"scenario": "complex", "turn_actions": True, "lr_w": 0.2})
    assert entry["entry"] == "complex-turns" and settings.turn_step == 0.03 and settings.lr_w == 0.2
    settings, entry = resolve_settings(KIND, "thesis", {"scenario": "complex", "turn_actions": True})
    assert entry["entry"] == "complex" and settings == DockingSettings(scenario="complex", turn_actions=True)
    settings, entry = resolve_settings(KIND, None, {})  # the default preset is enact
    assert entry["name"] == "enact" and entry["entry"] == "simple" and settings.mirror
    assert preset_entry(KIND, "enact", {"scenario": "simple", "turn_actions": True})["entry"] == "simple"


def test_the_agent_half_preprocesses_once_in_the_tasks_roi_and_answers_with_the_action_field():
    settings = DockingSettings(scenario="complex", roi_width=0.6, mirror=True, turn_actions=True)
    side = KIND.make_agent(settings, seed=3)
    frame = np.zeros((120, 160, 3), np.uint8)
    frame[50:70, 60:70] = (230, 10, 10)
    np.testing.assert_array_equal(side.observation({"camera": frame}), docking_input(frame, centred_roi(0.6)))
    assert not np.array_equal(side.observation({"camera": frame}), docking_input(frame))
    assert side.learner.mirror_actions == (0, 1, 3, 2, 5, 4) and side.learner.n_actions == 6
    assert side.motor.body(np.int64(4)) == {"action": 4}
    four = KIND.make_agent(DockingSettings(mirror=True), seed=3).learner
    assert four.mirror_actions == (0, 1, 3, 2)


def test_the_agent_half_makes_the_worlds_grey_level_and_the_robot_half_its_variants():
    frame = np.zeros((120, 160, 3), np.uint8)
    frame[50:70, 60:70] = (230, 10, 10)
    side = KIND.make_agent(DockingSettings(input_grey="luminance"), seed=0)
    np.testing.assert_array_equal(side.observation({"camera": frame}), docking_input(frame, grey="luminance"))
    assert side.observation({"camera": frame}).max() < 0.5 < docking_input(frame).max()
    robot = KIND.make_robot(DockingSettings(scenario="complex", start_far=1.5, dock_width=0.2, dock_depth=0.08,
                                            forward_step=0.06, side_step=0.04), seed=0)
    try:
        world = robot.env.unwrapped
        assert (world.complex_extra_depth, world.dock_half_width, world.forward_step, world.side_step) == \
            pytest.approx((0.6, 0.1, 0.06, 0.04))
    finally:
        robot.env.close()


def test_the_robot_half_runs_the_tasks_world_and_schedule():
    settings = DockingSettings(scenario="complex", turn_actions=True, turn_step=0.03, warmup_episodes=2,
                               eval_every=1, eval_episodes=1)
    side = KIND.make_robot(settings, seed=0)
    try:
        frame, info = side.env.reset()
        assert side.env.unwrapped.turn_step == 0.03 and side.env.action_space.n == 6
        assert info["episode_kind"] == "warmup" and side.sensors(frame)["camera"] is frame
        *_, truncated, _ = side.env.step(0)
        assert truncated  # a warm-up look is one step
        side.env.reset()
        side.env.step(0)
        _, info = side.env.reset()
        assert info["episode_kind"] == "training" and info["difficulty"] == 0.0
        with pytest.raises(ValueError, match="action"):
            side.motor.action({"action": 7})
    finally:
        side.env.close()


def test_every_preset_entry_of_every_kind_validates():
    from services.tasks import all_kinds
    from services.tasks.presets import load_presets

    for kind in all_kinds():
        for name, entries in load_presets(kind.name).items():
            for entry, table in entries.items():
                resolve(kind.settings, table["settings"])  # raises on a misspelt or out-of-range key
                assert table["figure"] and table["command"], (kind.name, name, entry)


BLUE_TARGET = {"hue_min": 228.0, "hue_max": 252.0}
BLUE_LANDMARK = (0.04, 0.04, 0.9)


def test_target_color_flows_from_post_tasks_params_into_the_agents_preprocessing():
    from pydantic import TypeAdapter, ValidationError

    from services.api.schemas import TaskCreate
    from sim.docking_config import HsvRange

    body = TypeAdapter(TaskCreate).validate_python(
        {"kind": "docking", "robot_id": "bot-1", "params": {"target_color": BLUE_TARGET}})
    params = body.model_dump(exclude_none=True)["params"]  # what the control plane sends the agent
    settings, _ = resolve_settings(KIND, None, params)
    assert settings.target_color == HsvRange(**BLUE_TARGET) and settings.target_color.saturation_min == 0.65
    assert resolve_settings(KIND, None, {})[0].target_color == HsvRange()  # red unless set
    with pytest.raises(ValidationError) as info:
        TypeAdapter(TaskCreate).validate_python(
            {"kind": "docking", "robot_id": "bot-1", "params": {"target_color": {"hue_min": 400}}})
    assert any(e["loc"][-3:] == ("params", "target_color", "hue_min") for e in info.value.errors())
    frame = np.zeros((120, 160, 3), np.uint8)
    frame[50:70, 60:70] = (10, 10, 200)  # a blue landmark
    blue = KIND.make_agent(settings, seed=0).observation({"camera": frame})
    assert blue.any() and not KIND.make_agent(DockingSettings(), seed=0).observation({"camera": frame}).any()
    np.testing.assert_array_equal(blue, docking_input(frame, color=HsvRange(**BLUE_TARGET)))


def test_a_blue_landmark_is_blind_and_warned_about_with_the_default_target_color_and_seen_with_a_blue_one():
    from experiments.driver import InProcessRobot
    from services.tasks.agent_runtime import Task
    from services.tasks.robot_runtime import RobotWorld

    statuses = {}
    for name, target in (("default", {}), ("blue", {"target_color": BLUE_TARGET})):
        settings = DockingSettings(landmark_color=BLUE_LANDMARK, eval_every=0, max_steps=5, **target)
        robot = InProcessRobot(RobotWorld("bot", KIND.make_robot(settings, 0)))
        task = Task(name, KIND, "bot", settings, 0, KIND.make_agent(settings, 0))
        try:
            for _ in range(3):
                robot.run_episode(task)
        finally:
            robot.world.env.close()
        statuses[name] = task.status({}, robot_alive=True)
    blind, seeing = statuses["default"], statuses["blue"]
    assert blind["episodes"] == seeing["episodes"] == 3
    assert blind["zero_input_episodes"] == 3
    assert blind["warnings"] == ["input all zero for a whole episode (3 of 3 episodes): is the landmark's colour "
                                 "in target_color?"]
    assert (seeing["zero_input_episodes"], seeing["warnings"]) == (0, [])
