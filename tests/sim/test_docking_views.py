"""DockingEnv.sample_views: inputs rendered at random poses, for starting the feature units on views."""

from __future__ import annotations

import numpy as np
import pytest

from sim.docking import DockingEnv
from sim.preprocess import docking_input


def test_views_are_seeded_in_region_and_leave_the_episode_alone():
    env = DockingEnv(scenario="complex")
    try:
        obs, info = env.reset(seed=5)
        frame = env.last_frame.copy()
        views, poses = env.sample_views(4, seed=11, yaw_std=0.05)
        assert views.shape == (4, 320) and views.dtype == np.float32 and poses.shape == (4, 3)
        assert (views.sum(axis=1) > 0).all()  # the landmark is in every view
        assert ((-poses[:, 0] >= 0.20) & (-poses[:, 0] <= 2.1 + 1e-9)).all()
        assert (poses[:, 2] != 0).all()  # headings drawn around 0
        # the robot is back where the episode left it, with the same frame, and the start-pose
        # sequence is untouched by the views' own generator
        np.testing.assert_array_equal(env._info()["pose"], info["pose"])
        np.testing.assert_array_equal(env.last_frame, frame)
        again, again_poses = env.sample_views(4, seed=11, yaw_std=0.05)
        np.testing.assert_array_equal(views, again)
        np.testing.assert_array_equal(poses, again_poses)
        env._set_pose(*poses[1])
        np.testing.assert_array_equal(docking_input(env.robot.camera_frame("CameraTop", 160, 120)), views[1])
    finally:
        env.close()


def test_start_sequence_is_the_same_with_or_without_views():
    first, second = DockingEnv(scenario="simple"), DockingEnv(scenario="simple")
    try:
        first.reset(seed=2)
        second.reset(seed=2)
        second.sample_views(2, seed=0)
        for _ in range(3):
            np.testing.assert_array_equal(first.reset()[1]["pose"], second.reset()[1]["pose"])
        with pytest.raises(ValueError):
            second.sample_views(0, seed=0)
        with pytest.raises(ValueError):
            second.sample_views(2, seed=0, yaw_std=-1.0)
    finally:
        first.close()
        second.close()
