"""What a reaching robot and the reaching agent send each other (docs/protocol.md is generated from it)."""

from __future__ import annotations

from clients.wire import Contract, InfoField, MotorSpec, StreamSpec
from sim.reaching import MAX_SIZE

MAX_ACTIONS = (2 * MAX_SIZE - 1) ** 2

CONTRACT = Contract(
    kind="reaching",
    streams=(StreamSpec("cells", (4,), ("int32", "int64"),
                        "[hand_row, hand_col, object_row, object_col] on the size x size grid (Fig. 4.1)"),),
    motor=MotorSpec(MAX_ACTIONS, description="the relative move k = (drow + n - 1)(2n - 1) + (dcol + n - 1) of an "
                                             "n x n grid, (2n - 1)^2 moves (Eq. 4.1); a world takes only its own"),
    reward=(-1.0, 1.0),
    info=(InfoField("success", "bool", "the hand reached the object (reward 1, the episode ends)", read_by_agent=True),
          InfoField("outcome", "string", "reached, left (the move left the grid: reward -punishment) or moved"),
          InfoField("hand_cell", "int", "simulated robots: the hand's cell after the move"),
          InfoField("object_cell", "int", "simulated robots: the object's cell")),
    description="Reach the object in one relative move with Sigma-Pi neurons (thesis Ch. 4).",
    sees="the four cell coordinates as integers, unchanged (no preprocessing); the learner (`arch`: the "
         "Sigma-Pi network or the cubic table) codes them itself. A step whose cells lie outside the task's `size` x `size` grid is dropped "
         "as `bad_values`",
)
