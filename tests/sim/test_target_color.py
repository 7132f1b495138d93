"""Docking's `target_color` (the HSV range the 32 x 10 input keeps) and the world's `landmark_color`:
red by default, bit for bit today's threshold; hue ranges wrap around 0; a blue landmark is seen
with a blue target_color and gives an all-zero input without one."""

from __future__ import annotations

import colorsys

import numpy as np
import pytest
from pydantic import ValidationError

from sim.docking import DockingEnv
from sim.docking_config import LANDMARK_RED, DockingWorldConfig, HsvRange
from sim.preprocess import RED_BANDS, DockingInput, colour_mask, docking_input, red_mask

BLUE = HsvRange(hue_min=228, hue_max=252)
LANDMARK_BLUE = (0.04, 0.04, 0.9)


def _rgb(hue_deg: float, saturation: float = 0.95, value: float = 0.8) -> tuple[int, int, int]:
    return tuple(int(round(255 * c)) for c in colorsys.hsv_to_rgb(hue_deg / 360, saturation, value))


def _swatches() -> np.ndarray:
    """A 160 x 120 frame whose 1-pixel columns sweep the colour wheel (2 deg apart), one band of rows
    per (saturation, value), so every threshold boundary falls inside the frame."""
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)  # noise: every hue, saturation, value
    for row, (s, v) in enumerate([(0.95, 0.8), (0.66, 0.9), (0.64, 0.9), (0.9, 0.56), (0.9, 0.54), (0.3, 0.3)]):
        for col in range(160):
            frame[40 + 4 * row:44 + 4 * row, col] = _rgb(col * 360 / 160, s, v)
    return frame


def test_the_default_target_color_is_todays_red_threshold_bit_for_bit():
    assert HsvRange().opencv_bands() == RED_BANDS
    assert DockingWorldConfig().target_color == HsvRange() and DockingWorldConfig().landmark_color == LANDMARK_RED
    frame = _swatches()
    np.testing.assert_array_equal(colour_mask(frame, HsvRange().opencv_bands()), red_mask(frame))
    for grey in ("mask", "luminance"):
        today = docking_input(frame, grey=grey)
        assert today.any()
        np.testing.assert_array_equal(docking_input(frame, grey=grey, color=HsvRange()), today)
        np.testing.assert_array_equal(DockingInput(grey=grey)({"camera": frame}), today)
        np.testing.assert_array_equal(DockingInput(grey=grey, color=HsvRange())({"camera": frame}), today)


@pytest.mark.parametrize("hue, kept", [(0, True), (10, True), (354, True), (20, False), (340, False),
                                       (120, False), (240, False)])
def test_the_default_keeps_saturated_bright_red_on_both_sides_of_hue_0(hue, kept):
    pixel = np.array([[_rgb(hue)]], np.uint8)
    assert bool(colour_mask(pixel, HsvRange().opencv_bands())[0, 0]) is kept


def test_a_hue_range_that_wraps_around_0_keeps_both_sides_and_a_plain_one_only_its_own():
    wrap = HsvRange(hue_min=330, hue_max=30, saturation_min=0.5, value_min=0.5)
    plain = HsvRange(hue_min=30, hue_max=330, saturation_min=0.5, value_min=0.5)  # the complement's hues
    assert len(wrap.opencv_bands()) == 2 and len(plain.opencv_bands()) == 1
    for hue in (0, 10, 25, 335, 359):
        assert colour_mask(np.array([[_rgb(hue)]], np.uint8), wrap.opencv_bands())[0, 0]
    for hue in (40, 120, 240, 320):
        assert not colour_mask(np.array([[_rgb(hue)]], np.uint8), wrap.opencv_bands())[0, 0]
        assert colour_mask(np.array([[_rgb(hue)]], np.uint8), plain.opencv_bands())[0, 0]
    # saturation and value bound from both sides: a dark grey landmark, any hue
    dark = HsvRange(hue_min=0, hue_max=360, saturation_min=0, saturation_max=0.2, value_min=0, value_max=0.3)
    assert colour_mask(np.array([[(40, 40, 45)]], np.uint8), dark.opencv_bands())[0, 0]
    assert not colour_mask(np.array([[(120, 120, 120)]], np.uint8), dark.opencv_bands())[0, 0]
    assert not colour_mask(np.array([[(40, 5, 5)]], np.uint8), dark.opencv_bands())[0, 0]


@pytest.mark.parametrize("bad", [{"hue_min": -1}, {"hue_max": 361}, {"saturation_min": 1.1},
                                 {"value_min": 0.8, "value_max": 0.5}, {"saturation_min": 0.9, "saturation_max": 0.8},
                                 {"hue": 120}, {"hue_min": float("nan")}, {"hue_min": "120"}])
def test_bad_target_colors_are_refused_with_their_field(bad):
    with pytest.raises(ValidationError) as info:
        DockingWorldConfig.model_validate({"target_color": bad})
    assert all(e["loc"][0] == "target_color" for e in info.value.errors())


@pytest.mark.parametrize("bad", [[0.0, 0.0], [0.0, 0.0, 1.5], [-0.1, 0.0, 1.0], "blue"])
def test_bad_landmark_colors_are_refused(bad):
    with pytest.raises(ValidationError):
        DockingWorldConfig.model_validate({"landmark_color": bad})


def test_the_rendered_landmark_takes_landmark_color_and_only_a_matching_target_color_sees_it():
    pose = (-0.9, 0.05, 0.0)
    frames = {}
    for name, colour in (("red", LANDMARK_RED), ("blue", LANDMARK_BLUE)):
        env = DockingEnv(scenario="complex", landmark_color=colour)
        try:
            env.reset(seed=2)
            env._set_pose(*pose)
            frames[name] = env._observe()
        finally:
            env.close()
    red_world, blue_world = frames["red"], frames["blue"]
    default = DockingEnv(scenario="complex")
    try:
        default.reset(seed=2)
        default._set_pose(*pose)
        np.testing.assert_array_equal(default._observe(), red_world)  # the default world is the red one
        roi = default.roi
    finally:
        default.close()
    seen = docking_input(red_world, roi)
    assert seen.sum() > 3  # the red landmark covers several cells' worth of pixels
    assert not docking_input(blue_world, roi).any()  # blind: the default keeps red only
    assert not docking_input(red_world, roi, color=BLUE).any()
    blue_seen = docking_input(blue_world, roi, color=BLUE)
    # the same landmark in the same pose: the blue input is the red one
    np.testing.assert_allclose(blue_seen, seen, atol=0.05)
    assert DockingInput(roi, color=BLUE)({"camera": blue_world}).any()
