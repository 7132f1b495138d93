"""Request bodies of the control plane. Validation errors become 422s that name the field."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Id = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]

SERIES_LENGTH = 14  # values per modality per trial (Sec. 5.3.2)


class TaskCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    kind: Literal["docking", "reaching", "categorization"]
    robot_id: Id
    params: dict[str, Any] = Field(default_factory=dict)
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    agent_id: Id | None = None
    sim_id: Id | None = None
    mode: Literal["lockstep", "realtime"] | None = None
    checkpoint_id: Annotated[str, Field(max_length=128)] | None = None
    resume: Literal["latest"] | None = None
    learning: bool = True  # False: start frozen, e.g. to evaluate a restored checkpoint


class Restore(BaseModel):
    model_config = ConfigDict(extra="forbid")

    checkpoint_id: Annotated[str, Field(min_length=1, max_length=128, pattern=r"^[A-Za-z0-9_.-]+$")]


class ClassifyRequest(BaseModel):
    """Either a recorded series (vision, proprioception) or a robot whose current brick to classify."""

    model_config = ConfigDict(extra="forbid")

    series: Annotated[
        list[Annotated[list[FiniteFloat], Field(min_length=SERIES_LENGTH, max_length=SERIES_LENGTH)]],
        Field(min_length=2, max_length=2),
    ] | None = None
    robot_id: Id | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> "ClassifyRequest":
        if (self.series is None) == (self.robot_id is None):
            raise ValueError("give exactly one of 'series' (2 lists of 14 numbers) or 'robot_id'")
        if self.series is not None and not all(math.isfinite(v) for row in self.series for v in row):
            raise ValueError("series contains NaN or inf")
        return self
