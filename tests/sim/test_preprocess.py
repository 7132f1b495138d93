"""Docking preprocessing: crop, red threshold, 32 x 10 downsizing, validation."""

from __future__ import annotations

import numpy as np
import pytest

from sim.preprocess import INPUT_HEIGHT, INPUT_SIZE, INPUT_WIDTH, ROI, docking_input, red_mask, roi_box, roi_overlay

LANDMARK_RED = (190, 8, 8)  # the landmark's front face as the docking world renders it
SHADED_RED = (150, 6, 6)  # a side face in less light
# Reddish distractors as rendered: terracotta sofa, salmon armchair, maroon cushion, orange, pink.
DISTRACTORS = [(192, 110, 73), (201, 127, 116), (94, 24, 24), (230, 120, 20), (235, 148, 170)]


def _frame(height=120, width=160, background=(178, 153, 115)):
    return np.tile(np.array(background, np.uint8), (height, width, 1))


def test_output_shape_dtype_range_for_several_resolutions():
    for height, width in ((120, 160), (240, 320), (60, 80), (480, 640)):
        frame = _frame(height, width)
        top, bottom, left, right = roi_box(height, width)
        frame[top + 2:bottom - 2, width // 3:width // 2] = LANDMARK_RED
        vector = docking_input(frame)
        assert vector.shape == (INPUT_SIZE,) == (320,)
        assert vector.dtype == np.float32
        assert vector.min() >= 0.0 and vector.max() <= 1.0
        assert vector.max() == pytest.approx(1.0)


def test_red_block_maps_to_its_cells_and_resolution_does_not_matter():
    inputs = []
    for scale in (1, 2, 4):
        frame = _frame(120 * scale, 160 * scale)
        top, _, _, _ = roi_box(120 * scale, 160 * scale)
        # Block covering ROI rows 2..5 (of 10) and columns 10..15 (of 32): 6 px per row cell at scale 1.
        rows = slice(top + 12 * scale, top + 36 * scale)
        cols = slice(50 * scale, 80 * scale)
        frame[rows, cols] = LANDMARK_RED
        inputs.append(docking_input(frame).reshape(INPUT_HEIGHT, INPUT_WIDTH))
    expected = np.zeros((INPUT_HEIGHT, INPUT_WIDTH), np.float32)
    expected[2:6, 10:16] = 1.0
    for image in inputs:
        np.testing.assert_allclose(image, expected, atol=1e-6)


def test_a_finer_input_averages_back_to_the_task_input():
    """columns=64: each of the task's 32 cells is the mean of the two finer cells it covers (area
    averaging), so the finer input holds the same red and only resolves it more finely."""
    frame = _frame()
    top, _, _, _ = roi_box(120, 160)
    frame[top + 10:top + 40, 47:83] = LANDMARK_RED  # edges inside cells, so both inputs have grey levels
    coarse = docking_input(frame).reshape(INPUT_HEIGHT, INPUT_WIDTH)
    fine = docking_input(frame, columns=64).reshape(INPUT_HEIGHT, 64)
    assert fine.dtype == np.float32 and not np.array_equal(np.repeat(coarse, 2, axis=1), fine)
    np.testing.assert_allclose(fine.reshape(INPUT_HEIGHT, 32, 2).mean(axis=2), coarse, atol=1e-6)
    with pytest.raises(ValueError, match="too small"):
        docking_input(frame, columns=200)  # wider than the frame's 160 ROI columns


def test_crop_removes_red_outside_the_region_of_interest():
    frame = _frame()
    top, bottom, _, _ = roi_box(120, 160)
    assert (top, bottom) == (round(ROI[0] * 120), round(ROI[1] * 120))
    frame[:top] = LANDMARK_RED
    frame[bottom:] = LANDMARK_RED
    assert docking_input(frame).sum() == 0.0
    frame[top] = LANDMARK_RED
    assert docking_input(frame)[:INPUT_WIDTH].sum() > 0.0


def test_threshold_keeps_landmark_red_and_rejects_reddish_distractors():
    swatches = np.array([[LANDMARK_RED, SHADED_RED] + DISTRACTORS], np.uint8)
    mask = red_mask(swatches)[0]
    assert list(mask) == [255, 255] + [0] * len(DISTRACTORS)
    frame = _frame()
    top, bottom, _, _ = roi_box(120, 160)
    for k, colour in enumerate(DISTRACTORS):
        frame[top:bottom, 20 * k:20 * k + 20] = colour
    assert docking_input(frame).sum() == 0.0


def test_partial_cells_give_grey_levels():
    frame = _frame()
    top, _, _, _ = roi_box(120, 160)
    frame[top:top + 6, 0:2] = LANDMARK_RED  # 2 of the 5 columns of cell (0, 0)
    vector = docking_input(frame).reshape(INPUT_HEIGHT, INPUT_WIDTH)
    assert vector[0, 0] == pytest.approx(0.4, abs=0.01)
    assert vector.sum() == pytest.approx(0.4, abs=0.01)


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((120, 160, 3), np.float32),
        np.zeros((120, 160), np.uint8),
        np.zeros((120, 160, 4), np.uint8),
        np.zeros((12, 20, 3), np.uint8),
        [[[0, 0, 0]]],
    ],
)
def test_bad_frames_raise_value_error(bad):
    with pytest.raises(ValueError):
        docking_input(bad)


def test_roi_overlay_draws_a_dotted_white_border_only():
    frame = _frame()
    out = roi_overlay(frame)
    top, bottom, left, right = roi_box(120, 160)
    changed = np.any(out != frame, axis=2)
    assert changed[top, left] and changed[bottom - 1, left] and changed[top, left + 2]
    assert not changed[top, left + 3]  # the gap of a 3-pixel dash
    border = np.zeros_like(changed)
    border[[top, bottom - 1], left:right] = True
    border[top:bottom, [left, right - 1]] = True
    assert not np.any(changed & ~border)
    assert 0.4 < changed.sum() / border.sum() < 0.6  # dotted: about half the border
    assert np.all(out[changed] == 255)
    np.testing.assert_array_equal(frame, _frame())  # the input is untouched
    with pytest.raises(ValueError):
        roi_overlay(frame, dash=0)


def test_red_mask_matches_its_definition_on_random_pixels():
    import cv2

    from sim.preprocess import MIN_SATURATION, MIN_VALUE, RED_HUE_HALF_DEG

    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 256, (60, 160, 3), dtype=np.uint8)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV).astype(int)
    hue, sat, val = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    expected = ((hue <= RED_HUE_HALF_DEG) | (hue >= 180 - RED_HUE_HALF_DEG)) & (sat >= MIN_SATURATION) & (val >= MIN_VALUE)
    np.testing.assert_array_equal(red_mask(rgb) > 0, expected)


def test_a_centred_roi_keeps_the_rows_and_narrows_the_columns():
    from sim.preprocess import centred_roi

    assert centred_roi(1.0) == ROI
    top, bottom, left, right = centred_roi(0.6)
    assert (top, bottom) == ROI[:2] and (left, right) == pytest.approx((0.2, 0.8))
    assert roi_box(120, 160, centred_roi(0.6)) == (36, 96, 32, 128)
    for bad in (0.1, 1.2, float("nan")):
        with pytest.raises(ValueError, match="ROI width"):
            centred_roi(bad)


def test_a_narrower_roi_spreads_the_same_blob_over_more_input_columns():
    from sim.preprocess import centred_roi

    frame = np.zeros((120, 160, 3), np.uint8)
    frame[60:70, 76:84] = (230, 10, 10)  # an 8-pixel-wide red blob in the middle
    wide = docking_input(frame).reshape(INPUT_HEIGHT, INPUT_WIDTH)
    narrow = docking_input(frame, centred_roi(0.5)).reshape(INPUT_HEIGHT, INPUT_WIDTH)
    assert (wide.sum(axis=0) > 0).sum() < (narrow.sum(axis=0) > 0).sum()
    frame[:] = 0
    frame[60:70, 4:12] = (230, 10, 10)  # near the frame's left edge: outside the narrow ROI
    assert docking_input(frame).sum() > 0 and docking_input(frame, centred_roi(0.5)).sum() == 0


@pytest.mark.parametrize("color", [None, "blue", "wrapping"])
def test_the_table_look_up_gives_opencvs_mask_pixel_for_pixel(color):
    from sim.docking_config import HsvRange
    from sim.preprocess import RED_BANDS, colour_mask, colour_table, table_mask

    bands = {None: RED_BANDS, "blue": HsvRange(hue_min=200, hue_max=250).opencv_bands(),
             "wrapping": HsvRange(hue_min=300, hue_max=40, saturation_min=0.3).opencv_bands()}[color]
    assert colour_table(bands).shape == (1 << 21,)  # one bit per 24-bit colour
    rng = np.random.default_rng(5)
    kept = 0
    for k in range(60):
        height, width = rng.integers(1, 130, size=2)
        frame = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        if k % 2:  # near the range's edges as well as anywhere
            frame[::2] = rng.integers(0, 256, 3, dtype=np.uint8)
        expected = colour_mask(frame, bands)
        np.testing.assert_array_equal(table_mask(frame, bands), expected)
        kept += int(expected.any())
    assert kept > 10  # the frames did hit the range
    crop = rng.integers(0, 256, (20, 40, 3), dtype=np.uint8)[:, ::2]  # not contiguous
    np.testing.assert_array_equal(table_mask(crop, bands), colour_mask(crop, bands))


def test_warm_up_compiles_the_look_up_for_every_crop_an_agent_meets():
    from sim import preprocess

    preprocess.warm_up()
    kinds = {(args[0].layout, args[0].mutable) for args in preprocess._mask_by_table.signatures}
    # whole rows (C) or a narrower ROI (A), of the agent's own frame or read-only in a payload
    assert {("C", True), ("A", True), ("C", False), ("A", False)} <= kinds
