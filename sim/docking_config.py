"""The docking world's action set and settings (`DockingWorldConfig`), apart from the env so that
validating them needs no PyBullet (the control plane checks a task's settings before any world
exists, and the agent side reads the action set)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

FORWARD, BACKWARD, LEFT, RIGHT, TURN_LEFT, TURN_RIGHT = range(6)
ACTION_NAMES = ("forward", "backward", "left", "right", "turn_left", "turn_right")
MIRROR_ACTIONS = (FORWARD, BACKWARD, RIGHT, LEFT, TURN_RIGHT, TURN_LEFT)  # the mirror image of each action
TURN_STEP_RAD = 0.15
DEFAULT_STEP_NOISE = (0.01, 0.02)  # (translation std m per axis, rotation std rad) per step
LANDMARK_DEPTH = 0.25  # default distance of the rear sign behind the front one (m)
# World variants (docs/notes/2026-12-18-docking-world-vs-thesis.md): the defaults are today's world.
START_FAR = 2.1  # m from the landmark to the far edge of the full complex start region (0.6 m + 1.5 m deep)
DOCK_WIDTH, DOCK_DEPTH = 0.08, 0.20  # docking region (m) across and along the approach (Fig. 3.6: "8 x 20 cm")
FORWARD_STEP, SIDE_STEP = 0.12, 0.05  # m per forward / backward step and per sidestep
LANDMARK_RED = (0.9, 0.04, 0.04)  # the landmark's RGB colour (0..1) in the default world
Unit = Annotated[float, Field(ge=0, le=1)]


class HsvRange(BaseModel):
    """The colour the docking input keeps (Sec. 3.2's colour threshold): a pixel counts if its hue,
    saturation and value all lie in these ranges. Hue in degrees on the colour wheel (0 red, 120
    green, 240 blue); a range with hue_min > hue_max wraps around 0 (348..12 is red on both sides
    of 0). Saturation and value in [0, 1]. The bounds are inclusive and act to the nearest OpenCV
    step (2 deg of hue, 1/255 of saturation and value). The default is today's red."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, strict=True)

    hue_min: float = Field(348.0, ge=0, le=360, description="deg; above hue_max: the range wraps around 0")
    hue_max: float = Field(12.0, ge=0, le=360, description="deg; 0 and 360 are both red")
    saturation_min: float = Field(0.65, ge=0, le=1, description="least saturation kept")
    saturation_max: float = Field(1.0, ge=0, le=1, description="most saturation kept")
    value_min: float = Field(0.55, ge=0, le=1, description="least value (brightness) kept")
    value_max: float = Field(1.0, ge=0, le=1, description="most value (brightness) kept")

    @model_validator(mode="after")
    def _ordered(self) -> "HsvRange":
        for name in ("saturation", "value"):
            if getattr(self, f"{name}_min") > getattr(self, f"{name}_max"):
                raise ValueError(f"{name}_min must not exceed {name}_max")
        return self

    def opencv_bands(self) -> tuple[tuple[tuple[int, int, int], tuple[int, int, int]], ...]:
        """The range as OpenCV HSV bounds (hue 0..180 in half degrees, S and V 0..255), one
        (lower, upper) pair per band: two where the hue range wraps around 0."""
        s = (int(round(self.saturation_min * 255)), int(round(self.saturation_max * 255)))
        v = (int(round(self.value_min * 255)), int(round(self.value_max * 255)))
        low, high = int(round(self.hue_min / 2)), int(round(self.hue_max / 2))
        hues = [(low, high)] if self.hue_min <= self.hue_max else [(0, high), (low, 180)]
        return tuple(((h0, s[0], v[0]), (h1, s[1], v[1])) for h0, h1 in hues)


class DockingWorldConfig(BaseModel):
    """The docking world's settings; defaults are the thesis's world as built here (Sec. 3.2)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, strict=True)

    scenario: Literal["simple", "complex"] = Field("simple", description="start region: 'simple' near the target "
                                                   "(0.6-0.9 m, Sec. 3.4.1) or 'complex' up to 2.1 m (Sec. 3.4.2)")
    turn_actions: bool = Field(False, description="beyond the thesis: two more actions, turn left and right")
    turn_step: float = Field(TURN_STEP_RAD, gt=0, le=0.5, description="rad per turn action (with turn_actions)")
    step_noise_translation: float = Field(DEFAULT_STEP_NOISE[0], ge=0, le=0.2, description="std (m) of the "
                                          "Gaussian noise on each axis of every step's displacement")
    step_noise_rotation: float = Field(DEFAULT_STEP_NOISE[1], ge=0, le=0.5, description="std (rad) of the "
                                       "Gaussian noise on every step's heading change")
    max_steps: int = Field(25, ge=1, le=1000, description="steps before an episode is truncated (Sec. 3.4)")
    landmark_depth: float = Field(LANDMARK_DEPTH, ge=0.05, le=0.75, description="m from the front sign to the "
                                  "rear one; the wall behind stands at 1 m")
    rear_scale: float = Field(1.0, ge=0.5, le=2.5, description="the rear sign's size over the front one's")
    landmark_color: tuple[Unit, Unit, Unit] = Field(
        LANDMARK_RED, strict=False, description="simulated world: RGB (each 0..1) of both signs of the landmark; "
        "the agent sees it only if target_color keeps it")
    roi_width: float = Field(1.0, ge=0.2, le=1.0, description="central share of the camera columns the 32 x 10 "
                             "input covers (1: the whole width, Fig. 3.2 B); starts keep the landmark in it")
    start_far: float = Field(START_FAR, gt=0.9, le=2.7, description="complex scenario: m from the landmark to "
                             "the full start region's far edge. 2.1 reads Sec. 3.2's 'to finally span a distance "
                             "of up to 1.5 m' as the region's depth (0.6-2.1 m); 1.5 as the far edge's distance")
    dock_width: float = Field(DOCK_WIDTH, gt=0, le=0.5, description="m across the approach of the docking region "
                              "(Fig. 3.6: '8 x 20 cm', read as 8 across, 0.08, or 20 across, 0.2)")
    dock_depth: float = Field(DOCK_DEPTH, gt=0, le=0.3, description="m along the approach of the docking region, "
                              "centred 0.45 m in front of the landmark")
    forward_step: float = Field(FORWARD_STEP, gt=0, le=0.3, description="m per forward or backward step (the "
                                "thesis gives none)")
    side_step: float = Field(SIDE_STEP, gt=0, le=0.2, description="m per left or right sidestep (the thesis "
                             "gives none)")
    input_grey: Literal["mask", "luminance"] = Field("mask", description="grey level of the 32 x 10 input: 'mask', "
                                                     "the share of target_color pixels in each cell (1 where "
                                                     "all are); "
                                                     "'luminance', Sec. 3.2's order read literally: the colour-"
                                                     "thresholded RGB frame (other pixels black) downsized, then "
                                                     "converted to grey (ITU-R 601 luma; lit landmark red ~0.25)")
    target_color: HsvRange = Field(default_factory=HsvRange, description="the colour the 32 x 10 input keeps "
                                   "(Sec. 3.2's threshold; the default: saturated bright red, hue within 12 deg of "
                                   "red, saturation >= 0.65, value >= 0.55); every other pixel is 0")
    width: int = Field(160, ge=32, le=1280, description="camera frame width (pixels)")
    height: int = Field(120, ge=24, le=960, description="camera frame height (pixels)")
