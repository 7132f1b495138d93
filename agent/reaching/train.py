"""Train R runs of a batched reaching learner until each converges; pure (no clock, no I/O).

Definitions used in the results (docs/reaching.md):
* error rate of a policy: the share of all (hand, object) pairs, hand = object included, whose
  test-time move (the most probable one at beta = 100) does not land on the object;
* a run has converged at the first check where its error rate is 0, or, for a learner that
  never gets there (unsupervised-then-RL), at the last change of its test policy once that
  policy has stayed the same for `patience` iterations; a run that does neither within
  `max_iterations` has not converged (iterations = NaN);
* the error curve (Fig. 4.5, 4.8, 4.10) is, per run and window of `curve_every` iterations, the
  mean squared prediction error delta^2 of the moves that reached the object.

`world` is anything with `hand`, `object` (R,) tensors, `correct_action` (cells, cells) and
`step(actions) -> (rewards, reached)`, i.e. sim.reaching.BatchedReachingWorld.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch


@dataclass
class TrainResult:
    iterations: torch.Tensor  # (R,) float, NaN where not converged
    error_rate: torch.Tensor  # (R,) at convergence (or at the end)
    total_iterations: int  # iterations actually run (the batch stops when all runs are done)
    curve_iterations: list[int] = field(default_factory=list)
    curve_mse: list[torch.Tensor] = field(default_factory=list)  # each (R,), NaN: no success in window
    snapshots: dict[int, dict[str, torch.Tensor]] = field(default_factory=dict)  # of run 0

    @property
    def converged(self) -> torch.Tensor:
        return ~torch.isnan(self.iterations)


def error_rates(greedy: torch.Tensor, correct_action: torch.Tensor) -> torch.Tensor:
    """(R,) share of pairs whose test move misses."""
    return (greedy != correct_action.unsqueeze(0)).float().mean(dim=(1, 2))


def train_until_converged(
    learner,
    world,
    *,
    max_iterations: int,
    check_every: int,
    patience: int | None = None,
    curve_every: int | None = None,
    snapshot_at: tuple[int, ...] = (),
    stop_when_done: bool = True,
) -> TrainResult:
    """Run act/step/learn until every run has converged or `max_iterations` is reached."""
    for name, value in (("max_iterations", max_iterations), ("check_every", check_every)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")
    if patience is not None and patience < check_every:
        raise ValueError(f"patience ({patience}) must be at least check_every ({check_every})")
    curve_every = curve_every or check_every
    runs, device = learner.runs, world.hand.device
    correct = world.correct_action
    iterations = torch.full((runs,), math.nan)
    final_error = torch.full((runs,), math.nan)
    last_policy = learner.greedy()
    last_change = torch.zeros(runs)
    squared_error = torch.zeros(runs, device=device)
    successes = torch.zeros(runs, device=device)
    result = TrainResult(iterations, final_error, 0)
    snapshot_at = tuple(sorted(set(snapshot_at)))
    if 0 in snapshot_at:
        result.snapshots[0] = learner.snapshot()
    t = 0
    while t < max_iterations:
        action = learner.act(world.hand, world.object)
        reward, reached = world.step(action)
        delta = learner.learn(reward)
        squared_error += torch.where(reached, delta * delta, torch.zeros_like(delta))
        successes += reached.float()
        t += 1
        if t in snapshot_at:
            result.snapshots[t] = learner.snapshot()
        if t % curve_every == 0:
            mse = torch.where(successes > 0, squared_error / successes.clamp(min=1), torch.full_like(successes, math.nan))
            result.curve_iterations.append(t)
            result.curve_mse.append(mse.cpu())
            squared_error.zero_()
            successes.zero_()
        if t % check_every == 0 or t == max_iterations:
            policy = learner.greedy()
            errors = error_rates(policy, correct).cpu()
            changed = (policy != last_policy).flatten(1).any(dim=1).cpu()
            last_change[changed] = t
            last_policy = policy
            open_runs = torch.isnan(iterations)
            solved = open_runs & (errors == 0)
            iterations[solved] = t
            final_error[solved] = 0.0
            if patience is not None:
                settled = open_runs & ~solved & (t - last_change >= patience)
                iterations[settled] = last_change[settled]
                final_error[settled] = errors[settled]
            still_open = torch.isnan(iterations)
            final_error[still_open] = errors[still_open]
            if stop_when_done and not bool(still_open.any()):
                break
    result.total_iterations = t
    result.snapshots[t] = learner.snapshot()  # the final weights
    return result
