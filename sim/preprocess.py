"""Camera preprocessing for docking (thesis Sec. 3.2, Fig. 3.2 B/C).

"The raw camera image is simply cropped and color-thresholded. After downsizing (32 x 10 pixels)
and a grayscale conversion, it is then directly used as input to the network."

Here, per frame of any resolution:
1. crop the region of interest (ROI, the thesis's white dotted rectangle): the full width and the
   horizontal band of rows in which the landmark appears from every start and docking pose;
2. colour threshold in HSV: by default saturated, bright red only (hue within +-12 deg of red,
   saturation >= 0.65, value >= 0.55). Reddish furniture (terracotta, salmon, maroon) fails one of
   the three. A task's `target_color` (sim.docking_config.HsvRange) sets another range, e.g. for
   a blue landmark; a landmark outside the range gives an all-zero input;
3. downsize the binary mask to 32 x 10 with area averaging, so a cell's grey level is the share of
   red pixels it covers (this is the grayscale image of Fig. 3.2 C). With grey="luminance" (a world
   variant, the thesis's order read literally) the thresholded RGB crop (other pixels black) is
   downsized instead and then converted to grey (ITU-R 601 luma), so a cell of lit landmark red
   (190, 8, 8) is ~0.25 and a shaded face darker;
4. flatten row by row to a float32 320-vector in [0, 1] (reshape(10, 32) gives the image back).
"""

from __future__ import annotations

from typing import Mapping

import cv2
import numpy as np
from numba import njit

from sim.docking_config import HsvRange

# The frames are tiny (160 x 120): OpenCV's thread pool costs more in wake-ups than it saves, and
# on the agent's hot path that showed as ~150 us per frame. One thread for all of OpenCV.
cv2.setNumThreads(1)

INPUT_WIDTH, INPUT_HEIGHT = 32, 10
INPUT_SIZE = INPUT_WIDTH * INPUT_HEIGHT
# ROI as fractions of the frame (top, bottom, left, right). Chosen from the docking geometry: the
# landmark spans rows 0.34..0.78 of the top camera at the nearest docking pose (0.35 m) and
# shrinks towards row 0.5 with distance (see docs/nao.md).
ROI = (0.30, 0.80, 0.0, 1.0)
Roi = tuple[float, float, float, float]


def centred_roi(width: float) -> Roi:
    """The default ROI's rows, narrowed to the central `width` fraction of the columns, so that the
    32 input columns cover a smaller angle: 1 / width times finer bearing and parallax (beyond the
    thesis's band; a landmark further off-centre than the ROI leaves the input)."""
    width = float(width)
    if not 0.2 <= width <= 1.0:
        raise ValueError(f"ROI width must lie in [0.2, 1], got {width!r}")
    return (ROI[0], ROI[1], 0.5 - width / 2, 0.5 + width / 2)
# OpenCV HSV: hue in [0, 180) (half degrees), saturation and value in [0, 255].
RED_HUE_HALF_DEG = 6
MIN_SATURATION = int(round(0.65 * 255))
MIN_VALUE = int(round(0.55 * 255))


def _check_frame(frame: np.ndarray, roi: Roi = ROI, columns: int = INPUT_WIDTH) -> None:
    if not isinstance(frame, np.ndarray):
        raise ValueError(f"frame must be a numpy array, got {type(frame).__name__}")
    if frame.dtype != np.uint8:
        raise ValueError(f"frame must be uint8 RGB, got dtype {frame.dtype}")
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"frame must have shape (H, W, 3), got {frame.shape}")
    top, bottom, left, right = roi_box(frame.shape[0], frame.shape[1], roi)
    if bottom - top < INPUT_HEIGHT or right - left < columns:
        raise ValueError(
            f"frame {frame.shape[1]}x{frame.shape[0]} is too small: its ROI must be at least "
            f"{columns}x{INPUT_HEIGHT} pixels"
        )


def roi_box(height: int, width: int, roi: Roi = ROI) -> tuple[int, int, int, int]:
    """Pixel bounds (top, bottom, left, right) of the ROI in a frame of this size (end exclusive)."""
    top, bottom, left, right = roi
    return (int(round(top * height)), int(round(bottom * height)),
            int(round(left * width)), int(round(right * width)))


# red wraps around hue 0 (OpenCV hue runs 0..179): two bands, one on each side
RED_BANDS = (((0, MIN_SATURATION, MIN_VALUE), (RED_HUE_HALF_DEG, 255, 255)),
             ((180 - RED_HUE_HALF_DEG, MIN_SATURATION, MIN_VALUE), (180, 255, 255)))
Bands = tuple[tuple[tuple[int, int, int], tuple[int, int, int]], ...]


def colour_mask(rgb: np.ndarray, bands: Bands = RED_BANDS) -> np.ndarray:
    """uint8 mask (255 = kept) of an RGB uint8 image: the pixels inside any of the OpenCV HSV
    `bands` ((lower, upper) pairs, inclusive; `HsvRange.opencv_bands()`)."""
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV)
    mask = cv2.inRange(hsv, *bands[0])
    for lower, upper in bands[1:]:
        mask = cv2.bitwise_or(mask, cv2.inRange(hsv, lower, upper))
    return mask


# A frame's mask by table look-up: `colour_mask` of all 2^24 RGB colours, one bit each (2 MiB per
# colour range), built once per range with colour_mask itself, so the masks are the same pixel for
# pixel (tests/sim/test_preprocess.py). Converting and thresholding the docking crop (160 x 60) in
# OpenCV took 55 us a frame on the loaded dev VM, the look-up 18 us.
_COLOUR_TABLES: dict[Bands, np.ndarray] = {}


def colour_table(bands: Bands = RED_BANDS) -> np.ndarray:
    """Bit i (little-endian within its byte) says whether the colour r << 16 | g << 8 | b is kept."""
    table = _COLOUR_TABLES.get(bands)
    if table is None:
        green, blue = np.meshgrid(np.arange(256, dtype=np.uint8), np.arange(256, dtype=np.uint8), indexing="ij")
        plane = np.empty((256, 256, 3), np.uint8)
        plane[..., 1], plane[..., 2] = green, blue
        kept = np.empty((256, 256 * 256), bool)
        for red in range(256):  # a plane of 65,536 colours at a time: no 50 MB image
            plane[..., 0] = red
            kept[red] = colour_mask(plane, bands).reshape(-1) > 0
        table = _COLOUR_TABLES.setdefault(bands, np.packbits(kept.reshape(-1), bitorder="little"))
    return table


@njit(cache=True)
def _mask_by_table(rgb, table):
    mask = np.empty(rgb.shape[:2], np.uint8)
    for y in range(rgb.shape[0]):
        for x in range(rgb.shape[1]):
            colour = (np.int64(rgb[y, x, 0]) << 16) | (np.int64(rgb[y, x, 1]) << 8) | np.int64(rgb[y, x, 2])
            mask[y, x] = 255 if (table[colour >> 3] >> (colour & 7)) & 1 else 0
    return mask


def table_mask(rgb: np.ndarray, bands: Bands = RED_BANDS) -> np.ndarray:
    """`colour_mask(rgb, bands)`, by look-up in `colour_table(bands)`."""
    return _mask_by_table(rgb, colour_table(bands))


def warm_up() -> None:
    """Build the default (red) table (~0.1 s) and compile the look-up for every kind of crop it
    meets: whole rows or a narrower ROI, of a frame of its own or read-only in a received payload
    (numba compiles each apart, ~0.4 s, which must not fall on a robot's first step)."""
    frame = np.zeros((4, 4, 3), np.uint8)
    received = np.frombuffer(frame.tobytes(), np.uint8).reshape(frame.shape)
    for image in (frame, received):
        table_mask(image[1:3])
        table_mask(image[1:3, 1:3])


def red_mask(rgb: np.ndarray) -> np.ndarray:
    """uint8 mask (255 = landmark red) of an RGB uint8 image."""
    return colour_mask(rgb, RED_BANDS)


def _bands(color: HsvRange | None) -> Bands:
    if color is None:
        return RED_BANDS
    if not isinstance(color, HsvRange):
        raise ValueError(f"color must be an HsvRange, got {type(color).__name__}")
    return color.opencv_bands()


GREY_MODES = ("mask", "luminance")
LUMA = np.array([0.299, 0.587, 0.114], np.float32)  # ITU-R 601, as cv2.COLOR_RGB2GRAY


def docking_input(frame: np.ndarray, roi: Roi = ROI, grey: str = "mask", color: HsvRange | None = None,
                  *, bands: Bands | None = None, columns: int = INPUT_WIDTH) -> np.ndarray:
    """Camera frame (H, W, 3) uint8 RGB -> network input I, (320,) float32 in [0, 1].

    grey "mask": a cell's share of target-colour pixels; "luminance": the luma of the thresholded
    colour crop, downsized (see the module docstring). `color`: the target colour (default red);
    `bands`: the same as OpenCV bounds, computed once by a caller that preprocesses many frames.
    `columns`: the input's width (the task's is 32; a diagnosis may ask what a finer input shows),
    giving (10 x columns,)."""
    columns = int(columns)
    if columns < 1:
        raise ValueError(f"columns must be >= 1, got {columns}")
    _check_frame(frame, roi, columns)
    if grey not in GREY_MODES:
        raise ValueError(f"grey must be one of {GREY_MODES}, got {grey!r}")
    top, bottom, left, right = roi_box(frame.shape[0], frame.shape[1], roi)
    crop = frame[top:bottom, left:right]
    mask = table_mask(crop, _bands(color) if bands is None else bands)
    if grey == "luminance":
        kept = np.where(mask[..., None] > 0, crop, 0).astype(np.float32)  # colour-thresholded
        small = cv2.resize(kept, (columns, INPUT_HEIGHT), interpolation=cv2.INTER_AREA)  # downsized
        return ((small @ LUMA) / np.float32(255.0)).astype(np.float32).reshape(-1)  # grey
    small = cv2.resize(mask, (columns, INPUT_HEIGHT), interpolation=cv2.INTER_AREA)
    return (small.astype(np.float32) / np.float32(255.0)).reshape(-1)


def roi_overlay(frame: np.ndarray, dash: int = 3, roi: Roi = ROI) -> np.ndarray:
    """Copy of the frame with the ROI drawn as a white dotted rectangle (as in thesis Fig. 3.2 B)."""
    _check_frame(frame, roi)
    if int(dash) < 1:
        raise ValueError(f"dash must be >= 1 pixel, got {dash}")
    out = frame.copy()
    top, bottom, left, right = roi_box(frame.shape[0], frame.shape[1], roi)
    on_rows = (np.arange(left, right) // dash) % 2 == 0
    on_cols = (np.arange(top, bottom) // dash) % 2 == 0
    for row in (top, bottom - 1):
        out[row, left:right][on_rows] = 255
    for col in (left, right - 1):
        out[top:bottom, col][on_cols] = 255
    return out


class DockingInput:
    """One step's network input: `docking_input` of the camera stream `stream`, in the task's ROI,
    keeping the task's `color` (an HsvRange; default red).

    The agent side of a docking task holds one and calls it with the step's samples, so the frame
    is preprocessed once, where the learner is.
    """

    def __init__(self, roi: Roi = ROI, stream: str = "camera", grey: str = "mask",
                 color: HsvRange | None = None) -> None:
        if grey not in GREY_MODES:
            raise ValueError(f"grey must be one of {GREY_MODES}, got {grey!r}")
        self.roi, self.stream, self.grey = roi, stream, grey
        self.color = HsvRange() if color is None else color
        self.bands = _bands(self.color)
        colour_table(self.bands)  # built now (~0.1 s), when the task is made, not on its first frame

    def __call__(self, samples: Mapping[str, np.ndarray]) -> np.ndarray:
        return docking_input(samples[self.stream], self.roi, self.grey, bands=self.bands)
