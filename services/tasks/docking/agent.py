"""The agent half of a docking task: the camera frame preprocessed once, in the task's ROI and
colour (`target_color`), and the docking network (agent/docking.py) with the world's action set."""

from __future__ import annotations

from agent.docking import DockingAgent, DockingConfig
from services.tasks.docking.contract import CONTRACT
from services.tasks.docking.settings import DockingSettings
from services.tasks.kind import AgentSide
from sim.docking_config import MIRROR_ACTIONS
from sim.preprocess import INPUT_SIZE, INPUT_WIDTH, DockingInput, centred_roi


def make_agent(settings: DockingSettings, seed: int) -> AgentSide:
    n_actions = 6 if settings.turn_actions else 4
    learner = DockingAgent(settings.part(DockingConfig), seed, n_inputs=INPUT_SIZE, n_actions=n_actions,
                           image_width=INPUT_WIDTH, mirror_actions=MIRROR_ACTIONS[:n_actions])
    return AgentSide(learner, DockingInput(centred_roi(settings.roi_width), stream="camera",
                                           grey=settings.input_grey, color=settings.target_color), CONTRACT.motor,
                     zero_input_hint="is the landmark's colour in target_color?")
