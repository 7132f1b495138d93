"""Where a simulated Nao starts each docking episode: the curriculum, close starts and warm-up looks.

`DockingStarts` is the `sim.episodes.EpisodePlan` of the docking world, for the services and the
experiments alike:

* training episode k of the complex scenario starts in the start region at difficulty
  d = min(1, k / curriculum_trials): "learning from easy missions" (Sec. 3.2), the region growing
  linearly with the training episodes. With `curriculum` "gated" (beyond the thesis) d grows by
  `gate_step` once `gate_success` of the last `gate_window` training episodes at the current size
  succeeded, with the linear schedule as a floor;
* a share `close_starts` of the training episodes (beyond the thesis) starts closer than the
  docking region, where an overshoot ends; a share `aliased_starts` (beyond the thesis) starts off
  the line near the region, turned towards the landmark (DockingEnv start "aliased"), the pose the
  turn-action failures end in; `start_yaw_std` spreads training start headings;
* warm-up episodes are one-step looks from poses anywhere between 0.20 m and the full region's far
  edge (DockingEnv start "view"), heading ~ N(0, view_yaw_std): the frames a learner with a view
  warm-up starts its features on;
* evaluation episodes start in the full region with heading 0, as the thesis's tests do.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field


class DockingStartsConfig(BaseModel):
    """Start settings of the docking world; the defaults are the thesis's schedule."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, strict=True)

    curriculum: Literal["linear", "gated"] = Field("linear", description="complex scenario: the start region "
                                                   "grows linearly with the training episodes (Sec. 3.2) or, "
                                                   "beyond the thesis, when recent training success is high")
    curriculum_trials: int = Field(1000, ge=0, le=10**9, description="complex scenario: training episodes until "
                                   "the start region is full size (the thesis: half of 2000 trials; 0: full size "
                                   "at once); with the gated curriculum the linear floor")
    gate_success: float = Field(0.7, gt=0, le=1, description="gated curriculum: success share of the last "
                                "gate_window training episodes that grows the region")
    gate_window: int = Field(20, ge=1, le=10**6, description="gated curriculum: training episodes judged at "
                             "each size")
    gate_step: float = Field(0.1, gt=0, le=1, description="gated curriculum: difficulty added at each gate")
    close_starts: float = Field(0.0, ge=0, le=1, description="beyond the thesis: share of training episodes "
                                "started 0.20-0.35 m from the landmark, closer than the docking region")
    aliased_starts: float = Field(0.0, ge=0, le=1, description="beyond the thesis: share of training episodes "
                                  "started off the line (dock half-width to 0.12 m), from the docking region's "
                                  "near edge to 0.90 m from the landmark and turned towards it, so that it looks "
                                  "centred; drawn apart from close_starts, which win")
    start_yaw_std: float = Field(0.0, ge=0, le=0.5, description="beyond the thesis: training start headings "
                                 "~ N(0, this) rad (evaluation starts keep heading 0)")
    view_yaw_std: float | None = Field(None, ge=0, le=0.5, description="heading spread (rad) of the warm-up "
                                       "looks; default 0.05, 0.15 with turn actions")


class GatedCurriculum:
    """Success-gated difficulty with a linear floor (beyond the thesis's fixed schedule)."""

    def __init__(self, threshold: float, window: int, step: float, floor_trials: int) -> None:
        self.threshold, self.window, self.step, self.floor_trials = float(threshold), int(window), float(step), int(floor_trials)
        self.gated, self.trials = 0.0, 0
        self._recent: list[bool] = []

    @property
    def difficulty(self) -> float:
        floor = min(1.0, self.trials / self.floor_trials) if self.floor_trials else 1.0
        return max(self.gated, floor)

    def record(self, success: bool) -> None:
        """One finished training episode at the current difficulty."""
        self.trials += 1
        self._recent = (self._recent + [bool(success)])[-self.window :]
        if len(self._recent) == self.window and sum(self._recent) >= self.threshold * self.window:
            self.gated = min(1.0, self.gated + self.step)
            self._recent = []  # the next gate is judged at the new size only


class DockingStarts:
    """The docking world's `EpisodePlan` (see the module docstring)."""

    def __init__(self, config: DockingStartsConfig, scenario: str, turn_actions: bool, seed: int) -> None:
        self.config = config
        self.complex = scenario == "complex"
        self.seed = int(seed)
        self.view_yaw_std = config.view_yaw_std if config.view_yaw_std is not None else (0.15 if turn_actions else 0.05)
        self.gate = (GatedCurriculum(config.gate_success, config.gate_window, config.gate_step, config.curriculum_trials)
                     if self.complex and config.curriculum == "gated" else None)

    def difficulty(self, index: int) -> float:
        """Start-region difficulty of training episode `index` (complex scenario)."""
        if self.gate is not None:
            return self.gate.difficulty
        trials = self.config.curriculum_trials
        return 1.0 if trials <= 0 else min(1.0, index / trials)

    def close_start(self, index: int) -> bool:
        """Whether training episode `index` starts close (a draw of its own per episode)."""
        share = self.config.close_starts
        if share <= 0:
            return False
        draw = np.random.default_rng(np.random.SeedSequence([self.seed, 3, int(index)])).random()
        return bool(draw < share)

    def aliased_start(self, index: int) -> bool:
        """Whether training episode `index` starts aliased (a draw of its own per episode; a close
        start takes precedence)."""
        share = self.config.aliased_starts
        if share <= 0:
            return False
        draw = np.random.default_rng(np.random.SeedSequence([self.seed, 4, int(index)])).random()
        return bool(draw < share) and not self.close_start(index)

    def options(self, kind: str, index: int) -> dict[str, Any] | None:
        full = {"difficulty": 1.0} if self.complex else {}
        if kind == "warmup":
            return {**full, "start": "view", "yaw_std": self.view_yaw_std}
        if kind == "evaluation":
            return full or None
        options: dict[str, Any] = {"difficulty": self.difficulty(index)} if self.complex else {}
        if self.close_start(index):
            options["start"] = "close"
        elif self.aliased_start(index):
            options["start"] = "aliased"
        elif self.config.start_yaw_std:
            options["yaw_std"] = self.config.start_yaw_std
        return options or None

    def finished(self, kind: str, index: int, success: bool) -> None:
        if kind == "training" and self.gate is not None:
            self.gate.record(success)

    def max_steps(self, kind: str) -> int | None:
        return 1 if kind == "warmup" else None
