"""A task kind in two halves, with its contract as data.

A task kind (docking, reaching, categorization) is defined once, in `services/tasks/<kind>/`:

* `settings`: one typed settings model (pydantic). Its defaults are the thesis's values; each
  field's description gives the unit, the range and the equation or section. It validates REST
  params, the experiment CLI's flags are generated from it, and every checkpoint records it.
* `contract` (`clients.wire.Contract`): the streams the robot publishes, the motor fields the agent
  answers with, the reward range and the event info fields, as data. docs/protocol.md's per-kind
  tables are generated from it and the settings model (`services/tasks/docs.py`).
* `make_agent(settings, seed) -> AgentSide`: the agent half turns a step's streams into the
  learner's observation, holds the learner, and turns its action into a motor message. It never
  builds a world: whatever it learns from comes through the robot's streams.
* `make_robot(settings, seed, offsets) -> RobotSide`: the robot half holds the world (a Gymnasium
  env, its episodes scheduled by `sim.episodes.EpisodeSchedule`), turns its observation into sensor
  streams, and turns a motor message into an env action. A robot that enact does not simulate
  only has to follow the contract; this half is then unused.
* `preset_entry(params)`: which entries of a preset apply to a request, the most specific first
  (docking: `complex-turns`, then `complex`).

The agent service (services/agent_service.py) and the simulator service (services/sim_service.py)
run the halves through `agent_runtime.Task` and `robot_runtime.RobotWorld`; the experiments run the
same halves in-process, without Zenoh.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np
from pydantic import BaseModel

from agent.base import OnlineLearner
from clients.wire import Contract, MotorSpec


@dataclass
class AgentSide:
    """The agent half of one task: its learner, how a step's samples become the learner's
    observation, and the motor fields of an action (`motor.body`)."""

    learner: OnlineLearner
    observation: Callable[[Mapping[str, np.ndarray]], np.ndarray]
    motor: MotorSpec
    # what to ask the robot's owner when a whole episode's observations are all zero (the task's
    # status counts such episodes and warns); None: an all-zero observation is nothing unusual
    zero_input_hint: str | None = None
    # what the learner looks like now, for GET /tasks/{id}/view and the dashboard: (learner, the
    # last observation or None) -> JSON-able dict (services/tasks/views.py); None: counters only
    view: Callable[[Any, np.ndarray | None], dict[str, Any]] | None = None
    # the learner uses a terminal step's observation (categorization: the trial's 14th sample): neither
    # its episode_end nor the next episode_start stands in for the step's samples, which are waited
    # for until the next episode's first step is complete (services/tasks/agent_runtime.py)
    terminal_observation: bool = False


@dataclass
class RobotSide:
    """The robot half of one simulated robot: its world, how an observation becomes the sensor
    streams, and which env action a motor message names (`motor.action`)."""

    env: Any  # a gymnasium.Env whose reset and step follow sim.episodes.EpisodeSchedule
    sensors: Callable[[Any], dict[str, np.ndarray]]
    motor: MotorSpec


@dataclass(frozen=True)
class TaskKind:
    name: str
    contract: Contract
    settings: type[BaseModel]
    make_agent: Callable[[Any, int], AgentSide]  # (settings, seed)
    make_robot: Callable[[Any, int, dict[str, int] | None], RobotSide]  # (settings, seed, episode offsets)
    # the preset entries that could apply to a request with these params, the most specific first
    preset_entry: Callable[[Mapping[str, Any]], tuple[str, ...]] = lambda params: ("default",)
    # POST /classify for a task of this kind: (learner, request) -> JSON-able answer; None: it does not classify
    classify: Callable[[OnlineLearner, Mapping[str, Any]], dict[str, Any]] | None = None
    # the checks of a classify request that need no learner (ValueError: a 422), run before it waits for one
    check_classify: Callable[[Mapping[str, Any]], None] | None = None
    # categories learned online (POST /tasks/{id}/examples): (learner, request) -> (answer, job or None);
    # the job is slow and runs off the worker, it returns the call that adopts its result on the worker
    categories: Callable[[OnlineLearner, Mapping[str, Any]], tuple[dict[str, Any], Any]] | None = None
    # a robot's labelled trial (services/tasks/labelled.py): (learner, the label the robot gave the trial that
    # just ended) -> (category name, the trial's series) to learn; DroppedTrial for a bad label or an
    # incomplete trial; None: the kind does not learn categories (a label is dropped, `no_categories`)
    labelled_trial: Callable[[OnlineLearner, Any], tuple[str, np.ndarray]] | None = None
    description: str = ""
    # what an agent runs once before it is announced, so that no robot's first step waits on it
    # (compiling the kind's learner kernels)
    warm_up: Callable[[], None] | None = None
