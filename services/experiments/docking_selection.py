"""Guards against the late policy flips of constant-rate SARSA in the complex scenario (beyond the thesis).

Measured (docs/results.md, "Follow-up 3"): with constant rates the greedy policy of a complex run
swings by up to 20 points between checks 100 trials apart (validation 0.72 ... 0.94) and can
collapse within the last 100 trials (0.93 -> 0.31, turn actions, seed 2), because a small change
of Q flips the argmax in a state that many far starts pass through. Two remedies, each an option
of `DockingRun`:

* `--lr-final`: once the start region has reached full size, both learning rates decay linearly
  to `lr_final` times their value at the last trial (`DockingConfig.lr_final` and its decay
  clock, in the learner, so the services path has it too). `lr_final = 1` is the thesis's.
* `BestPolicy` (here): once the region has reached full size, every `every` trials the frozen network is tried on a
  fixed set of validation starts (seeded apart from training and test starts); at the end the
  weights of the best check are restored (ties go to the later check). Validation trials do not
  learn and are counted separately in the JSON; the test starts stay unseen.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class BestPolicy:
    """Validation checks and the weights of the best one (W and Q; the learner's state otherwise
    stays that of the last trial)."""

    def __init__(self, every: int, first_check: int, last_trial: int) -> None:
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.every, self.first_check, self.last_trial = int(every), int(first_check), int(last_trial)
        self.checks: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None
        self._weights: tuple[np.ndarray, np.ndarray] | None = None

    def due(self, trials_done: int) -> bool:
        """A check after `trials_done` training trials: every `every` from `first_check`, and at the end."""
        if trials_done == self.last_trial:
            return True
        return trials_done >= self.first_check and (trials_done - self.first_check) % self.every == 0

    def offer(self, trials_done: int, success_rate: float, W: np.ndarray, Q: np.ndarray) -> None:
        check = {"trial": int(trials_done), "success_rate": float(success_rate)}
        self.checks.append(check)
        if self.best is None or success_rate >= self.best["success_rate"]:
            self.best, self._weights = check, (W.copy(), Q.copy())

    def restore(self, agent) -> dict[str, Any] | None:
        """Put the best check's W and Q into `agent`; returns that check (None if none was made)."""
        if self._weights is not None:
            agent.W, agent.Q = self._weights[0].copy(), self._weights[1].copy()
        return self.best
