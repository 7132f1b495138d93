"""The one settings model of a docking task: the learner's, the world's, the starts' and the schedule's
fields in one flat model (`DockingSettings`), each defined once, where it is used."""

from __future__ import annotations

from typing import Any

from pydantic import model_validator

# The warm-up keeps every view it sees (float32, 320 each, in memory and in every checkpoint) and then
# runs spherical k-means over them in the agent: both are bounded here. A warm-up episode keeps at
# most max_steps + 1 views (a simulated look keeps 2). `enact bench warmup` on the 2-core dev VM, beside
# two experiment runs, all-distinct views (2026-12-25): 6,500 views x 36 units 0.6 s, 7,540 x 288 2.1 s,
# 7,540 x 576 7.5 s, 20,000 x 250 5.8 s, 20,000 x 1,024 19 s (refused: the product is bounded too);
# the turn-action preset's 8,580 x 576 1.4 s on the restarted VM with nothing else running.
MAX_WARMUP_VIEWS = 20_000  # 25.6 MB of views at most
MAX_WARMUP_WORK = 5_000_000  # views x n_features


def warmup_bound_problem(views: int, n_features: int) -> str | None:
    """Why a warm-up that keeps `views` views for `n_features` units is refused, or None."""
    if views > MAX_WARMUP_VIEWS:
        return (f"warmup_episodes x (max_steps + 1) is {views:,} views; at most {MAX_WARMUP_VIEWS:,} "
                "are kept (memory and checkpoint size)")
    if views * n_features > MAX_WARMUP_WORK:
        return (f"warmup_episodes x (max_steps + 1) x n_features is {views * n_features:,}; at most "
                f"{MAX_WARMUP_WORK:,} (the warm-up's k-means runs in the agent)")
    return None

from agent.docking import DockingConfig
from sim.docking_config import DockingWorldConfig
from sim.docking_starts import DockingStartsConfig
from sim.episodes import ScheduleConfig


class DockingSettings(ScheduleConfig, DockingStartsConfig, DockingConfig, DockingWorldConfig):  # fields: world first
    """Everything a docking task is made of; the defaults are the thesis's (Ch. 3).

    The learner's fields are `agent.docking.DockingConfig`'s, the world's `sim.docking_config.
    DockingWorldConfig`'s, the starts' (curriculum, close starts, warm-up looks) `sim.docking_starts.
    DockingStartsConfig`'s and the episode schedule's (evaluation blocks, start sets)
    `sim.episodes.ScheduleConfig`'s. The complex scenario's thesis network has 36 feature units, so
    `n_features` defaults to 36 there (4 in the simple scenario). The warm-up's views are bounded:
    warmup_episodes x (max_steps + 1) <= 20,000, and that times n_features <= 5,000,000.
    """

    @model_validator(mode="before")
    @classmethod
    def _complex_has_36_units(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("scenario") == "complex" and data.get("n_features") is None:
            data = {**data, "n_features": 36}  # Sec. 3.4.2
        return data

    @model_validator(mode="after")
    def _warmup_is_bounded(self) -> "DockingSettings":
        problem = warmup_bound_problem(self.warmup_episodes * (self.max_steps + 1), self.n_features)
        if problem:
            raise ValueError(problem)
        return self

    def part(self, model):
        """The fields of one of the models this one is made of, as that model."""
        return model(**self.model_dump(include=set(model.model_fields)))
