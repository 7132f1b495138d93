"""Fast single-run (and per-run-parallel) reaching training on the compiled kernels.

`FastCubic` and `FastUnified` hold R independent runs as numpy float64 arrays and advance them
with `agent/reaching/kernels.py`, which computes the same updates (Eq. 4.12-4.16 resp. Eq.
4.2-4.11) as the torch learners `CubicQ` and `UnifiedSigmaPi`; the configs and their
(thesis-default) hyper-parameters are the same dataclasses. The torch path stays the one for
1000-run statistics and CUDA; this one is for a lone run, or a few long ones (unified 4x4 and up).

`train_fast_until_converged` is `train.train_until_converged` for these learners: the same
convergence definition (first check with error rate 0), the same check points and the same error
curve (mean delta^2 of the moves that reached the object, per `check_every` window). A run that
has converged is no longer stepped. Randomness: one seeded `numpy.random.Generator`, drawn in
chunks (per run and iteration: the softmax uniform and the two cells of a fresh episode).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from agent.reaching.common import PREVIOUS_ERROR_RULES, check_runs
from agent.reaching.cubic import CubicConfig, cubic_weight_count
from agent.reaching.kernels import cubic_steps, unified_greedy, unified_steps
from agent.reaching.train import TrainResult
from agent.reaching.unified import UnifiedConfig, unified_weight_count

MAX_STREAM = 1 << 20  # random numbers per chunk and kind, bounds memory for many runs


def _check_next_cell(next_cell, cells: int, actions: int) -> np.ndarray:
    table = np.ascontiguousarray(np.asarray(next_cell, dtype=np.int64))
    if table.shape != (cells, actions) or table.min() < -1 or table.max() >= cells:
        raise ValueError(f"next_cell must be ({cells}, {actions}) cells in [-1, {cells}), got shape {table.shape}")
    return table


class _FastRuns:
    """State shared by both learners: world cells per run, the active mask and the curve sums."""

    def __init__(self, next_cell, runs: int, config, punishment: float, rng: np.random.Generator):
        config.check()
        self.config = config
        cells, actions = np.asarray(next_cell).shape
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if not (math.isfinite(punishment) and punishment >= 0):
            raise ValueError(f"punishment must be a finite number >= 0, got {punishment!r}")
        self.cells, self.actions, self.runs = int(cells), int(actions), check_runs(runs)
        self.next_cell = _check_next_cell(next_cell, self.cells, self.actions)
        self.punishment = float(punishment)
        self.rng = rng
        self.hand = np.zeros(self.runs, dtype=np.int64)
        self.object = np.zeros(self.runs, dtype=np.int64)
        self.active = np.ones(self.runs, dtype=np.bool_)
        self.squared_error = np.zeros(self.runs)
        self.successes = np.zeros(self.runs)

    def _place(self) -> None:
        self.hand = self.rng.integers(self.cells, size=self.runs).astype(np.int64)
        self.object = self.rng.integers(self.cells, size=self.runs).astype(np.int64)

    def run(self, steps: int) -> None:
        """`steps` iterations of every active run, random stream drawn here from `rng`."""
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
            raise ValueError(f"steps must be an int >= 0, got {steps!r}")
        chunk = max(1, MAX_STREAM // self.runs)
        while steps > 0:
            n = min(chunk, steps)
            uniforms = self.rng.random((self.runs, n))
            new_hand = self.rng.integers(self.cells, size=(self.runs, n))
            new_obj = self.rng.integers(self.cells, size=(self.runs, n))
            self.advance(uniforms, new_hand, new_obj)
            steps -= n

    def advance(self, uniforms, new_hand, new_obj) -> None:
        """Iterations on a given random stream, each (R, T); see kernels.py."""
        uniforms = np.ascontiguousarray(uniforms, dtype=np.float64)
        new_hand = np.ascontiguousarray(new_hand, dtype=np.int64)
        new_obj = np.ascontiguousarray(new_obj, dtype=np.int64)
        if uniforms.ndim != 2 or uniforms.shape[0] != self.runs or new_hand.shape != uniforms.shape \
                or new_obj.shape != uniforms.shape:
            raise ValueError(f"the random stream must be three ({self.runs}, T) arrays, got "
                             f"{uniforms.shape}, {new_hand.shape}, {new_obj.shape}")
        if uniforms.size and (new_hand.min() < 0 or new_hand.max() >= self.cells
                              or new_obj.min() < 0 or new_obj.max() >= self.cells):
            raise ValueError(f"fresh cells must lie in [0, {self.cells})")
        self._kernel(uniforms, new_hand, new_obj)


class FastCubic(_FastRuns):
    """R runs of cubic-table RL (Fig. 4.3) on the compiled kernel; mirrors `cubic.CubicQ`."""

    name = "cubic"

    def __init__(self, next_cell, runs: int, config: CubicConfig, *, rng: np.random.Generator,
                 punishment: float = 0.1):
        super().__init__(next_cell, runs, config, punishment, rng)
        self.Q = rng.random((self.runs, self.cells, self.cells, self.actions)) * config.init_scale
        self._place()

    @property
    def weight_count(self) -> int:
        return cubic_weight_count(self.cells, self.actions)

    def _kernel(self, uniforms, new_hand, new_obj) -> None:
        cubic_steps(self.Q, self.hand, self.object, uniforms, new_hand, new_obj, self.next_cell, self.active,
                    self.config.beta_action_train, self.config.q_rate, self.punishment,
                    self.squared_error, self.successes)

    def greedy(self) -> np.ndarray:
        return self.Q.argmax(axis=-1)

    def snapshot(self, run: int = 0) -> dict[str, torch.Tensor]:
        return {"Q": torch.from_numpy(self.Q[run].astype(np.float32))}


class FastUnified(_FastRuns):
    """R runs of the unified architecture (Fig. 4.2) on the compiled kernel; mirrors `UnifiedSigmaPi`."""

    name = "unified"

    def __init__(self, next_cell, runs: int, config: UnifiedConfig, *, rng: np.random.Generator,
                 punishment: float = 0.1):
        super().__init__(next_cell, runs, config, punishment, rng)
        self.states = self.actions  # Eq. 4.1: one state unit per action
        self.W = rng.random((self.runs, self.cells, self.cells, self.states)) * config.init_scale
        if config.normalize_w:
            self.W /= np.sqrt(np.square(self.W).sum(axis=(1, 2), keepdims=True))
        self.W_scale = np.ones((self.runs, self.states))  # W stays the weights between kernel calls
        self.Q = rng.random((self.runs, self.actions, self.states)) * config.init_scale
        self.eta = np.full((self.runs, self.actions), float(config.q_rate))
        self.previous_delta = np.zeros((self.runs, self.actions))
        self._place()

    @property
    def weight_count(self) -> int:
        return unified_weight_count(self.cells, self.actions)

    def _kernel(self, uniforms, new_hand, new_obj) -> None:
        c, rates = self.config, self.config.rates
        self.W_scale[:] = 1.0
        sqnorm = np.square(self.W).sum(axis=(1, 2))  # exact at every call: no drift of the running sums
        unified_steps(self.W, self.W_scale, sqnorm, self.Q, self.eta, self.previous_delta, self.hand, self.object,
                      uniforms, new_hand, new_obj, self.next_cell, self.active, c.beta_state_train,
                      c.beta_action_train, c.w_rate, c.adaptive, c.local_rule, c.normalize_w, rates.xi_up,
                      rates.xi_down, rates.eta_min, rates.eta_max, PREVIOUS_ERROR_RULES.index(rates.previous_error),
                      self.punishment, self.squared_error, self.successes)
        if c.normalize_w:
            self.W *= self.W_scale[:, None, None, :]  # fold the per-unit scales back in

    def greedy(self) -> np.ndarray:
        return unified_greedy(self.W, self.Q, self.config.beta_state_test)

    def state_of_pairs(self) -> torch.Tensor:
        return torch.from_numpy(self.W.argmax(axis=-1))

    def snapshot(self, run: int = 0) -> dict[str, torch.Tensor]:
        return {"W": torch.from_numpy(self.W[run].astype(np.float32)),
                "Q": torch.from_numpy(self.Q[run].astype(np.float32))}


def train_fast_until_converged(learner: _FastRuns, correct_action, *, max_iterations: int, check_every: int,
                               stop_when_done: bool = True, on_check=None) -> TrainResult:
    """Step all runs, checking the test policy every `check_every` iterations (and at the cap).

    `on_check(t, iterations, error_rates)`, if given, is called after every check with numpy
    copies (the caller may log progress of long runs; nothing here does I/O).
    """
    for name, value in (("max_iterations", max_iterations), ("check_every", check_every)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")
    correct = np.asarray(correct_action)
    if correct.shape != (learner.cells, learner.cells):
        raise ValueError(f"correct_action must be ({learner.cells}, {learner.cells}), got {correct.shape}")
    runs = learner.runs
    iterations = np.full(runs, math.nan)
    final_error = np.full(runs, math.nan)
    result = TrainResult(torch.zeros(0), torch.zeros(0), 0)
    t = 0
    while t < max_iterations:
        steps = min(check_every - t % check_every, max_iterations - t)
        learner.run(steps)
        t += steps
        mse = np.where(learner.successes > 0, learner.squared_error / np.maximum(learner.successes, 1), math.nan)
        mse[~np.isnan(iterations)] = math.nan  # converged runs are no longer stepped
        result.curve_iterations.append(t)
        result.curve_mse.append(torch.from_numpy(mse.astype(np.float32)))
        learner.squared_error[:] = 0.0
        learner.successes[:] = 0.0
        errors = (learner.greedy() != correct[None]).mean(axis=(1, 2))
        open_runs = np.isnan(iterations)
        solved = open_runs & (errors == 0)
        iterations[solved] = t
        final_error[solved] = 0.0
        final_error[np.isnan(iterations)] = errors[np.isnan(iterations)]
        if on_check is not None:
            on_check(t, iterations.copy(), final_error.copy())
        if stop_when_done:
            learner.active &= np.isnan(iterations)
            if not learner.active.any():
                break
    result.iterations = torch.from_numpy(iterations)  # float64: exact beyond 2**24
    result.error_rate = torch.from_numpy(final_error.astype(np.float32))
    result.total_iterations = t
    result.snapshots[t] = learner.snapshot()
    return result
