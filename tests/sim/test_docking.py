"""The docking world: Gymnasium contract, geometry, motion, solvability and what the camera sees."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim  # noqa: F401  (registers the envs)
from sim.docking import FORWARD_STEP_M, SIDE_STEP_M, DockingEnv
from sim.docking_config import BACKWARD, FORWARD, LEFT, RIGHT, TURN_LEFT, TURN_RIGHT, TURN_STEP_RAD
from sim.preprocess import INPUT_HEIGHT, INPUT_WIDTH, docking_input


@pytest.fixture
def quiet_env():
    env = DockingEnv(scenario="complex", turn_actions=True, step_noise_translation=0.0, step_noise_rotation=0.0)
    yield env
    env.close()


def _inside(polygon, x, y) -> bool:
    """Point in convex polygon (corners counter-clockwise)."""
    corners = np.asarray(polygon)
    for k in range(len(corners)):
        a, b = corners[k], corners[(k + 1) % len(corners)]
        if (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]) < -1e-9:
            return False
    return True


def test_env_checker_and_registration():
    for kwargs in ({}, {"scenario": "complex", "turn_actions": True, "render_mode": "rgb_array"}):
        env = gym.make("enact/Docking-v0", **kwargs)
        check_env(env.unwrapped, skip_render_check=False)
        assert env.observation_space.shape == (120, 160, 3) and env.observation_space.dtype == np.uint8
        assert env.action_space.n == (6 if kwargs else 4)
        env.close()


def test_reset_is_seeded_and_observation_is_the_camera_frame():
    env = DockingEnv(width=160, height=120, render_mode="rgb_array")
    obs_a, info_a = env.reset(seed=7)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(obs_a, frame)  # what a robot sends: the frame, not the network input
    assert docking_input(obs_a).sum() > 1.0  # the landmark is in view
    assert set(info_a) >= {"pose", "success", "in_view"} and info_a["in_view"] and not info_a["success"]
    obs_b, info_b = env.reset(seed=7)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(info_a["pose"], info_b["pose"])
    env.close()
    env.close()  # closing twice is harmless


@pytest.mark.parametrize("scenario,difficulty,far", [("simple", None, 0.9), ("complex", 0.0, 0.9), ("complex", 0.5, 1.5),
                                                     ("complex", 1.0, 2.1)])
def test_starts_lie_in_the_trapezoid_with_landmark_in_view(scenario, difficulty, far):
    env = DockingEnv(scenario=scenario)
    options = None if difficulty is None else {"difficulty": difficulty}
    env.reset(seed=0, options=options)
    polygon = env.geometry()["start_region"]
    assert min(corner[0] for corner in polygon) == pytest.approx(-far)
    distances = []
    for _ in range(40):
        _, info = env.reset()
        x, y, yaw = info["pose"]
        assert _inside(polygon, x, y) and yaw == 0.0
        assert env.landmark_in_roi(whole=True)
        distances.append(-x)
    assert max(distances) > far - 0.35 * (far - 0.6) and min(distances) >= 0.6
    env.close()


def test_difficulty_and_options_are_checked():
    simple = DockingEnv(scenario="simple")
    with pytest.raises(ValueError, match="complex"):
        simple.reset(options={"difficulty": 0.5})
    with pytest.raises(ValueError, match="unknown reset options"):
        simple.reset(options={"speed": 2})
    simple.close()
    complex_ = DockingEnv(scenario="complex")
    assert complex_.difficulty == 1.0
    with pytest.raises(ValueError, match="difficulty"):
        complex_.reset(options={"difficulty": 1.5})
    complex_.reset(options={"difficulty": 0.25})
    assert complex_.difficulty == 0.25 and complex_.start_depth() == pytest.approx(0.6)
    complex_.close()
    easy = DockingEnv(scenario="complex", difficulty=0.0)
    assert easy.start_depth() == pytest.approx(0.3)
    easy.close()
    for bad in ({"scenario": "simple", "difficulty": 0.5}, {"scenario": "complex", "difficulty": -0.1}, {"scenario": "hard"}, {"step_noise_translation": -1.0}, {"max_steps": 0}, {"render_mode": "human"},
                {"width": 20, "height": 10}, {"turn_step": 0.0}, {"turn_step": 0.6}, {"turn_step": float("nan")},
                {"landmark_depth": 0.01}, {"landmark_depth": 0.9}, {"rear_scale": 0.2}, {"rear_scale": float("inf")}, {"roi_width": 0.1}, {"roi_width": 1.5}):
        with pytest.raises(ValueError):
            DockingEnv(**bad)


def test_actions_move_the_robot_in_its_own_frame(quiet_env):
    env = quiet_env
    env.reset(seed=1)
    env._set_pose(-1.0, 0.0, 0.0)
    moves = [(FORWARD, (FORWARD_STEP_M, 0, 0)), (BACKWARD, (-FORWARD_STEP_M, 0, 0)), (LEFT, (0, SIDE_STEP_M, 0)),
             (RIGHT, (0, -SIDE_STEP_M, 0)), (TURN_LEFT, (0, 0, TURN_STEP_RAD)), (TURN_RIGHT, (0, 0, -TURN_STEP_RAD))]
    for action, delta in moves:
        before = np.array(env._pose)
        _, _, _, _, info = env.step(action)
        np.testing.assert_allclose(info["pose"] - before, delta, atol=1e-9)
    env._set_pose(-1.0, 0.0, math.pi / 2)  # facing +y: forward moves along +y, left along -x
    _, _, _, _, info = env.step(FORWARD)
    np.testing.assert_allclose(info["pose"][:2], (-1.0, FORWARD_STEP_M), atol=1e-9)
    _, _, _, _, info = env.step(LEFT)
    np.testing.assert_allclose(info["pose"][:2], (-1.0 - SIDE_STEP_M, FORWARD_STEP_M), atol=1e-9)
    with pytest.raises(ValueError):
        env.step(6)


def test_turn_step_sets_the_turn_actions_angle():
    env = DockingEnv(scenario="complex", turn_actions=True, step_noise_translation=0.0, step_noise_rotation=0.0, turn_step=0.05)
    try:
        env.reset(seed=2)
        env._set_pose(-1.0, 0.0, 0.0)
        _, _, _, _, info = env.step(TURN_LEFT)
        assert info["pose"][2] == pytest.approx(0.05)
        _, _, _, _, info = env.step(TURN_RIGHT)
        _, _, _, _, info = env.step(TURN_RIGHT)
        assert info["pose"][2] == pytest.approx(-0.05)
    finally:
        env.close()


def test_close_starts_put_the_robot_between_the_stand_and_the_region():
    env = DockingEnv(scenario="complex")
    try:
        for k in range(30):
            _, info = env.reset(seed=k, options={"start": "close", "difficulty": 1.0})
            x, y, yaw = info["pose"]
            assert 0.20 <= -x < 0.35 and abs(y) <= 0.10 and yaw == 0.0 and info["in_view"]
            assert not info["success"]
        _, info = env.reset(seed=0)  # the option does not stick
        assert -info["pose"][0] >= 0.60
        with pytest.raises(ValueError, match="start"):
            env.reset(options={"start": "behind"})
    finally:
        env.close()


def test_aliased_starts_turn_the_robot_towards_the_landmark_from_off_the_line():
    """Off the line near the region, heading at the landmark: the landmark's tip lies near the image's
    centre column although the robot is 4-12 cm off the line (heading 0 there shows it off-centre)."""
    env = DockingEnv(scenario="complex")
    try:
        off_centre, off_centre_straight, sides = [], [], set()
        for k in range(30):
            _, info = env.reset(seed=k, options={"start": "aliased", "difficulty": 1.0})
            x, y, yaw = info["pose"]
            assert 0.35 <= -x <= 0.90 and 0.04 <= abs(y) <= 0.12 and info["in_view"] and not info["success"]
            assert y * yaw < 0 and abs(yaw - math.atan2(-y, -x)) < 0.1  # at the bearing, within 5 sd of the noise
            sides.add(y > 0)
            off_centre.append(abs(env._project(env.landmark_points())[2, 1] - env.width / 2))
            env._set_pose(x, y, 0.0)
            off_centre_straight.append(abs(env._project(env.landmark_points())[2, 1] - env.width / 2))
        assert sides == {True, False}
        assert np.mean(off_centre) < np.mean(off_centre_straight) / 3
        _, info = env.reset(seed=0)  # the option does not stick
        assert info["pose"][2] == 0.0
    finally:
        env.close()


def test_start_yaw_std_spreads_the_start_heading_with_the_landmark_still_in_view():
    env = DockingEnv(scenario="simple")
    try:
        yaws = []
        for k in range(40):
            _, info = env.reset(seed=k, options={"yaw_std": 0.1})
            x, y, yaw = info["pose"]
            assert 0.60 <= -x <= 0.90 and info["in_view"]
            yaws.append(yaw)
        assert 0.05 < np.std(yaws) < 0.15 and min(yaws) < 0 < max(yaws)
        _, info = env.reset(seed=0)  # the option does not stick
        assert info["pose"][2] == 0.0
        for bad in (-0.1, 0.6, float("nan"), "0.1", True):
            with pytest.raises(ValueError, match="yaw_std"):
                env.reset(options={"yaw_std": bad})
    finally:
        env.close()


def test_roi_width_sets_the_columns_the_input_covers():
    from sim.preprocess import centred_roi

    env = DockingEnv(scenario="complex", roi_width=0.6)
    try:
        frame, _ = env.reset(seed=4)
        assert env.roi == centred_roi(0.6)
        assert not np.array_equal(docking_input(frame, env.roi), docking_input(frame))
        env._set_pose(-0.4, 0.0, 0.45)  # turned 26 degrees away: outside the central 60 %, inside the full band
        assert env.landmark_in_roi(whole=False) is False and docking_input(env._observe(), env.roi).sum() == 0
        assert docking_input(env.last_frame).sum() > 0
    finally:
        env.close()


def test_a_deeper_rear_sign_shows_more_parallax_from_the_side():
    """The rear sign's shift against the front one, seen from 8 cm off the line, grows with its depth."""
    shifts = {}
    for depth, scale in ((0.25, 1.0), (0.6, 2.0)):
        env = DockingEnv(scenario="complex", landmark_depth=depth, rear_scale=scale)
        try:
            env.reset(seed=0)
            env._set_pose(-0.45, 0.08, 0.0)
            rows, cols = env._project(env.landmark_points()).T
            assert np.all(np.isfinite(rows)) and env.landmark_in_roi(whole=True)
            front_tip, rear_tip = cols[2], cols[5]
            shifts[depth] = front_tip - rear_tip  # robot left of the line: the rear sign appears further left
            image = docking_input(env._observe()).reshape(10, 32)
            assert image[:3].sum() > 0 and image[5:].sum() > 0  # both signs are in the input
            assert env.geometry()["landmark"][1] == (depth, 0.0)
        finally:
            env.close()
    assert shifts[0.25] > 0 and shifts[0.6] > 1.4 * shifts[0.25]


def test_four_action_env_rejects_turns_and_step_before_reset():
    env = DockingEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(FORWARD)
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(TURN_LEFT)
    env.close()


def test_step_noise_perturbs_translation_and_rotation():
    env = DockingEnv(scenario="complex", step_noise_translation=0.01, step_noise_rotation=0.02)
    env.reset(seed=3)
    yaw_changes, side_changes = [], []
    for _ in range(60):
        env._set_pose(-1.5, 0.0, 0.0)
        _, _, _, _, info = env.step(FORWARD)
        yaw_changes.append(info["pose"][2])
        side_changes.append(info["pose"][1])
    assert np.std(yaw_changes) == pytest.approx(0.02, rel=0.35)
    assert np.std(side_changes) == pytest.approx(0.01, rel=0.35)
    env.close()


def _scripted_docking(env, start):
    """Sidestep onto the docking line, then walk forward; returns (steps, terminated, reward)."""
    env._set_pose(*start)
    env._steps = 0
    for step in range(1, 26):
        x, y, _ = env._pose
        # Within half a sidestep (plus margin) of the line, but inside the 4 cm half-width.
        action = RIGHT if y > 0.03 else LEFT if y < -0.03 else FORWARD
        _, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return step, terminated, reward, info
    raise AssertionError("episode did not end within 25 steps")


def test_every_start_corner_is_solvable_within_25_steps(quiet_env):
    env = quiet_env
    env.reset(seed=0, options={"difficulty": 1.0})
    for x, y in env.geometry()["start_region"]:
        steps, terminated, reward, info = _scripted_docking(env, (x, y, 0.0))
        assert terminated and reward == 1.0 and info["success"] and steps <= 25, (x, y, steps)
        assert env.in_docking_region(*info["pose"][:2])


def test_walking_away_truncates_after_max_steps_without_reward():
    env = DockingEnv(max_steps=25)
    env.reset(seed=2)
    rewards = []
    for step in range(25):
        _, reward, terminated, truncated, _ = env.step(BACKWARD)
        rewards.append(reward)
        assert not terminated and truncated == (step == 24)
    assert sum(rewards) == 0.0
    env.close()


def _rear_minus_front_column(obs: np.ndarray) -> float:
    """Column centroid of the upper (rear) sign minus that of the lower (front) sign."""
    image = obs.reshape(INPUT_HEIGHT, INPUT_WIDTH)
    columns = np.arange(INPUT_WIDTH)
    upper, lower = image[:4], image[4:]
    return float((upper.sum(0) @ columns) / upper.sum() - (lower.sum(0) @ columns) / lower.sum())


def test_landmark_look_depends_on_viewpoint(quiet_env):
    env = quiet_env
    env.reset(seed=0)
    views = {}
    for y in (0.12, 0.0, -0.12):
        env._set_pose(-0.5, y, 0.0)
        views[y] = docking_input(env._observe())
    # Leading lights: from the left (+y) the rear sign appears left of the front one, and vice versa.
    assert _rear_minus_front_column(views[0.12]) < -0.5
    assert abs(_rear_minus_front_column(views[0.0])) < 0.5
    assert _rear_minus_front_column(views[-0.12]) > 0.5
    # Farther away the landmark covers fewer input cells.
    env._set_pose(-1.8, 0.0, 0.0)
    assert docking_input(env._observe()).sum() < 0.3 * views[0.0].sum()


def test_reddish_furniture_does_not_pass_the_threshold(quiet_env):
    env = quiet_env
    env.reset(seed=0)
    for yaw in (1.2, -1.2):  # towards the terracotta sofa and the salmon armchair
        env._set_pose(-1.0, 0.0, yaw)
        obs = docking_input(env._observe())
        frame = env.last_frame.astype(int)
        reddish = (frame[..., 0] > frame[..., 1] + 40) & (frame[..., 0] > frame[..., 2] + 40)
        assert reddish.mean() > 0.1, "the distractor should fill much of the view"
        assert obs.sum() == 0.0
        assert not env._info()["in_view"]


def _leading_lights_policy(obs: np.ndarray) -> int:
    """Hand-made vision-only controller: line the rear sign up over the front one, then walk on."""
    obs = docking_input(obs)
    image = obs.reshape(INPUT_HEIGHT, INPUT_WIDTH)
    if image[:4].sum() < 0.05 or image[4:].sum() < 0.05:
        return FORWARD  # too far to see both signs: get closer
    offset = _rear_minus_front_column(obs)
    return RIGHT if offset < -0.35 else LEFT if offset > 0.35 else FORWARD


def test_the_camera_input_alone_is_enough_to_dock_with_noise():
    env = DockingEnv(scenario="complex")  # default step noise, difficulty 1
    obs, _ = env.reset(seed=11)
    successes = 0
    for episode in range(20):
        if episode:
            obs, _ = env.reset()
        for _ in range(25):
            obs, _, terminated, truncated, _ = env.step(_leading_lights_policy(obs))
            if terminated or truncated:
                break
        successes += int(terminated)
    env.close()
    assert successes >= 18


def test_landmark_projection_matches_the_rendered_frame(quiet_env):
    from sim.preprocess import red_mask

    env = quiet_env
    env.reset(seed=0)
    for pose in ((-0.6, 0.05, 0.1), (-1.2, -0.2, -0.15), (-0.4, 0.0, 0.0)):
        env._set_pose(*pose)
        env._observe()
        mask = red_mask(env.last_frame) > 0
        corners = env.landmark_points()
        for triangle in (corners[:3], corners[3:]):
            row, col = env._project(triangle.mean(axis=0, keepdims=True))[0]
            assert mask[int(round(row)) - 1:int(round(row)) + 2, int(round(col)) - 1:int(round(col)) + 2].any(), pose
    env._set_pose(-1.0, 0.0, math.pi)  # facing away: behind the camera, not in view
    assert np.isnan(env._project(env.landmark_points())).all()
    assert not env._info()["in_view"]
