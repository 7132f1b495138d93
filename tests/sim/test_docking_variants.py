"""World variants of the docking world (docs/notes/2026-12-18-docking-world-vs-thesis.md): each
changes the world as its setting says, and the defaults are today's world exactly."""

from __future__ import annotations

import numpy as np
import pytest

from sim import docking
from sim.docking import DockingEnv
from sim.docking_config import BACKWARD, FORWARD, LEFT, RIGHT, DockingWorldConfig
from sim.preprocess import LUMA, DockingInput, docking_input, red_mask, roi_box

LANDMARK_RED = np.array((190, 8, 8))


def test_the_defaults_are_the_module_constants_bit_for_bit():
    env = DockingEnv(scenario="complex")
    try:
        assert env.complex_extra_depth == docking.COMPLEX_EXTRA_DEPTH == 1.2
        assert (env.dock_half_width, env.dock_near, env.dock_far) == (0.04, 0.35, 0.55)
        assert (docking.DOCK_HALF_WIDTH, docking.DOCK_NEAR, docking.DOCK_FAR) == (0.04, 0.35, 0.55)
        assert (env.forward_step, env.side_step) == (docking.FORWARD_STEP_M, docking.SIDE_STEP_M) == (0.12, 0.05)
        assert env.input_grey == "mask" and env.start_depth(1.0) == 1.5
    finally:
        env.close()


@pytest.mark.parametrize("bad", [{"start_far": 0.9}, {"start_far": 3.0}, {"dock_width": 0.0}, {"dock_depth": 0.35},
                                 {"forward_step": 0.0}, {"side_step": 0.3}, {"input_grey": "rgb"}])
def test_variant_settings_are_checked(bad):
    with pytest.raises(ValueError):
        DockingWorldConfig(**bad)


def test_start_far_moves_the_full_regions_far_edge_and_the_view_looks():
    env = DockingEnv(scenario="complex", start_far=1.5)
    try:
        env.reset(seed=0)
        assert min(corner[0] for corner in env.geometry()["start_region"]) == pytest.approx(-1.5)
        assert env.start_depth(0.5) == pytest.approx(0.3 + 0.3)
        starts = [-env.reset()[1]["pose"][0] for _ in range(60)]
        assert 0.6 <= min(starts) and max(starts) <= 1.5 + 1e-9 and max(starts) > 1.3
        views = [-env.reset(options={"start": "view"})[1]["pose"][0] for _ in range(60)]
        assert max(views) <= 1.5 + 1e-9 and max(views) > 1.3
    finally:
        env.close()
    wide = DockingEnv(scenario="complex")  # today's world: starts out to 2.1 m
    try:
        wide.reset(seed=0)
        assert max(-wide.reset()[1]["pose"][0] for _ in range(60)) > 1.6
    finally:
        wide.close()


def test_a_wide_shallow_docking_region_docks_other_poses():
    """20 cm across and 8 cm deep: 8 cm off the line docks, 9 cm short of the centre does not."""
    default = DockingEnv(scenario="complex")
    wide = DockingEnv(scenario="complex", dock_width=0.2, dock_depth=0.08)
    try:
        for env in (default, wide):
            env.reset(seed=0)
        assert not default.in_docking_region(-0.45, 0.08) and wide.in_docking_region(-0.45, 0.08)
        assert default.in_docking_region(-0.52, 0.0) and not wide.in_docking_region(-0.52, 0.0)
        assert wide.geometry()["docking_region"][0] == pytest.approx((-0.49, -0.1))
        # ... and the episode ends there: a quiet sidestep onto y = 0.08 at 0.45 m docks in `wide` only.
        for env, docks in ((default, False), (wide, True)):
            env.step_noise = (0.0, 0.0)
            env._set_pose(-0.45, 0.03, 0.0)
            _, reward, terminated, _, info = env.step(LEFT)
            assert info["pose"][1] == pytest.approx(0.08)
            assert (terminated, reward, info["success"]) == (docks, float(docks), docks)
    finally:
        default.close()
        wide.close()


def test_step_lengths_set_how_far_each_action_moves():
    env = DockingEnv(scenario="complex", forward_step=0.06, side_step=0.08, step_noise_translation=0.0,
                     step_noise_rotation=0.0)
    try:
        env.reset(seed=0)
        for action, (dx, dy) in ((FORWARD, (0.06, 0)), (BACKWARD, (-0.06, 0)), (LEFT, (0, 0.08)), (RIGHT, (0, -0.08))):
            env._set_pose(-1.2, 0.1, 0.0)
            _, _, _, _, info = env.step(action)
            np.testing.assert_allclose(info["pose"][:2], (-1.2 + dx, 0.1 + dy), atol=1e-12)
    finally:
        env.close()


def test_luminance_input_is_the_luma_of_the_thresholded_colour_crop():
    frame = np.tile(np.array((178, 153, 115), np.uint8), (120, 160, 1))  # floor colour: not red
    top, _, _, _ = roi_box(120, 160)
    frame[top + 12:top + 36, 50:80] = LANDMARK_RED  # cells rows 2..5, columns 10..15
    frame[top + 12:top + 18, 100:105] = (150, 6, 6)  # a shaded face: cell (2, 20)
    mask, luma = docking_input(frame), docking_input(frame, grey="luminance")
    assert luma.dtype == np.float32 and luma.shape == (320,)
    lit = float(LUMA @ LANDMARK_RED) / 255
    image = luma.reshape(10, 32)
    np.testing.assert_allclose(image[2:6, 10:16], lit, rtol=1e-5)
    assert 0.24 < lit < 0.25 and image[2, 20] == pytest.approx(float(LUMA @ (150, 6, 6)) / 255, rel=1e-5)
    np.testing.assert_array_equal(luma > 0, mask > 0)  # the same cells, a different grey
    assert mask.reshape(10, 32)[2, 20] == 1.0 and image[2, 20] < image[2, 10]
    assert image.sum() == pytest.approx((mask.reshape(10, 32)[2:6, 10:16].sum()) * lit + image[2, 20])
    with pytest.raises(ValueError, match="grey"):
        docking_input(frame, grey="rgb")
    assert np.array_equal(DockingInput(grey="luminance")({"camera": frame}), luma)


def test_a_rendered_view_in_luminance_is_darker_and_shaded_but_covers_the_same_cells():
    env = DockingEnv(scenario="complex", input_grey="luminance")
    try:
        env.reset(seed=5)
        env._set_pose(-0.45, 0.1, 0.0)  # near and off the line: lit front faces and a shaded side face
        frame = env._observe()
        mask, luma = docking_input(frame, env.roi), docking_input(frame, env.roi, env.input_grey)
        assert mask.max() == 1.0 and 0.2 < luma.max() < 0.3
        np.testing.assert_array_equal(luma > 0, mask > 0)
        assert 0.2 < luma.sum() / mask.sum() < 0.25  # about the lit red's luma: the input scaled by ~0.24
        red = red_mask(frame) > 0
        assert len(np.unique(frame[red], axis=0)) >= 2  # faces in different light: the grey shows it
    finally:
        env.close()
