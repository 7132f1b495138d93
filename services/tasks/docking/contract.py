"""What a docking robot and the docking agent send each other (docs/protocol.md is generated from it)."""

from __future__ import annotations

from clients.wire import Contract, InfoField, MotorSpec, StreamSpec
from sim.docking_config import ACTION_NAMES

CONTRACT = Contract(
    kind="docking",
    streams=(StreamSpec("camera", (None, None, 3), ("uint8",),
                        "the top camera's RGB frame, any size whose ROI is at least 32 x 10 pixels (160 x 120 "
                        "is the reference; smaller is dropped as `bad_values`)"),),
    motor=MotorSpec(len(ACTION_NAMES), names=ACTION_NAMES,
                    description="0 forward (0.12 m), 1 backward, 2 left (0.05 m sidestep), 3 right; "
                                "4 turn left, 5 turn right (`turn_step` rad) only with `turn_actions`"),
    reward=(0.0, 1.0),
    info=(InfoField("success", "bool", "the robot stands in the docking region (Sec. 3.2); ends the episode",
                    read_by_agent=True),
          InfoField("pose", "[x, y, yaw]", "simulated robots: torso pose (m, m, rad), landmark at the origin"),
          InfoField("distance", "number", "simulated robots: m from the landmark"),
          InfoField("difficulty", "number", "simulated robots: start-region size of the curriculum, 0..1"),
          InfoField("episode_kind", "string", "simulated robots: warmup, training or evaluation")),
    description="The Nao walks to the red landmark by camera (thesis Ch. 3).",
    sees=("a 32 x 10 grey image of the landmark's colour only (Sec. 3.2, Fig. 3.2 B/C). Per frame the agent "
          "(1) crops the ROI: rows 30-80 % of the frame's height (where the landmark appears from every start "
          "and docking pose of the reference camera), the central `roi_width` of its columns; (2) keeps the "
          "pixels inside `target_color`, an HSV range (default: saturated bright red, hue within 12 deg of "
          "red, saturation >= 0.65, value >= 0.55; `hue_min` > `hue_max` wraps around 0), every other pixel "
          "is 0; (3) downsizes that mask to 32 x 10 by area averaging, so a cell is the share of its pixels "
          "in the colour (`input_grey` = `luminance`: the luma of the kept colour instead); (4) flattens it "
          "row by row to 320 numbers in [0, 1]. Nothing else of the frame reaches the learner: a landmark "
          "whose colour lies outside `target_color` (blue, green or black with the red default) gives an "
          "all-zero input, and the robot is blind. Set `target_color` to the landmark's colour as the "
          "robot's camera renders it, under its light. An episode whose every input is all zero is counted "
          "in GET /tasks/{id} as `zero_input_episodes`, with an entry in `warnings`"),
)
