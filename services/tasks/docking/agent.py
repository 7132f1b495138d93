"""The agent half of a docking task: the camera frame preprocessed once, in the task's ROI and
colour (`target_color`), and the docking network (agent/docking.py) with the world's action set."""

from __future__ import annotations

from typing import Any

import numpy as np

from agent.docking import DockingAgent, DockingConfig, action_probs, features
from services.tasks.docking.contract import CONTRACT
from services.tasks.docking.settings import DockingSettings
from services.tasks.kind import AgentSide
from services.tasks.views import matrix
from sim.docking_config import ACTION_NAMES, MIRROR_ACTIONS
from sim.preprocess import INPUT_HEIGHT, INPUT_SIZE, INPUT_WIDTH, DockingInput, centred_roi


def view(learner: DockingAgent, obs: np.ndarray | None) -> dict[str, Any]:
    """The 32 x 10 input, every feature unit's receptive field (a row of W as the image it likes
    best), Q, and for the last input the feature activations s and the action probabilities."""
    c = learner.config
    out: dict[str, Any] = {
        "input_shape": [INPUT_HEIGHT, INPUT_WIDTH],
        "receptive_fields": matrix(learner.W.reshape(-1, INPUT_HEIGHT, INPUT_WIDTH)),
        "q": matrix(learner.Q), "actions": list(ACTION_NAMES[: learner.n_actions]),
        "warming_up": learner.warming_up,
    }
    if obs is not None:
        I = learner._check_obs(obs)
        s = features(learner.W, I, c.beta_s)
        out.update(input=matrix(np.asarray(obs).reshape(INPUT_HEIGHT, INPUT_WIDTH)), features=matrix(s),
                   action_probs=matrix(action_probs(learner.Q, s, learner.beta_a)), winner=int(np.argmax(s)))
    return out


def make_agent(settings: DockingSettings, seed: int) -> AgentSide:
    n_actions = 6 if settings.turn_actions else 4
    learner = DockingAgent(settings.part(DockingConfig), seed, n_inputs=INPUT_SIZE, n_actions=n_actions,
                           image_width=INPUT_WIDTH, mirror_actions=MIRROR_ACTIONS[:n_actions])
    return AgentSide(learner, DockingInput(centred_roi(settings.roi_width), stream="camera",
                                           grey=settings.input_grey, color=settings.target_color), CONTRACT.motor,
                     zero_input_hint="is the landmark's colour in target_color?", view=view)
