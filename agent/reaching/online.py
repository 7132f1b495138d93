"""One reaching learner for the services: `agent.base.OnlineLearner` around a batched learner.

The agent service feeds one transition at a time. `ReachingAgent` holds a single run (R = 1,
CPU) of the unified Sigma-Pi architecture (default) or of cubic-table RL, so the equations are
exactly those of `unified.py` / `cubic.py`. Observation: [hand_row, hand_col, object_row,
object_col]; action: index into the (2n-1)(2m-1) relative moves (see sim/reaching.py).

The unsupervised-then-RL architecture is not offered here: its first phase needs pairs drawn
by a teacher with a given relative position, which an online robot stream does not provide.

Every reaching move ends or continues an episode with an immediate reward (Eq. 4.7 has no
discounted future value), so a step only needs the pending (hand, object, action).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from agent.base import StateDict, check_state_dict
from agent.reaching.cubic import CubicQ
from agent.reaching.settings import ReachingAgentConfig
from agent.reaching.unified import UnifiedSigmaPi


class ReachingAgent:
    """OnlineLearner for the reaching task (thesis Ch. 4), seeded, checkpointable."""

    def __init__(self, config: ReachingAgentConfig | None = None, seed: int = 0) -> None:
        self.config = config or ReachingAgentConfig()
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise ValueError(f"seed must be an int, got {seed!r}")
        self.generator = torch.Generator().manual_seed(int(seed))
        c = self.config
        if c.arch == "unified":
            self.learner = UnifiedSigmaPi(c.cells, c.actions, 1, c.unified, generator=self.generator)
        else:
            self.learner = CubicQ(c.cells, c.actions, 1, c.cubic, generator=self.generator)
        self.learning = True
        self._pending = np.array([-1, -1, -1], dtype=np.int64)  # hand, object, action; -1: none

    # --- observation handling -------------------------------------------------------------
    def cells_of(self, obs: np.ndarray) -> tuple[int, int]:
        obs = np.asarray(obs)
        if obs.shape != (4,) or not np.all(np.isfinite(obs)) or np.any(obs != np.round(obs)):
            raise ValueError(f"a reaching observation is 4 integers [hr, hc, or, oc], got {obs!r}")
        hr, hc, orow, ocol = (int(v) for v in obs)
        rows, cols = self.config.rows, self.config.cols
        if not (0 <= hr < rows and 0 <= orow < rows and 0 <= hc < cols and 0 <= ocol < cols):
            raise ValueError(f"observation {obs.tolist()} lies outside the {rows} x {cols} grid")
        return hr * cols + hc, orow * cols + ocol

    def _choose(self, obs: np.ndarray) -> int:
        hand, obj = self.cells_of(obs)
        h, o = torch.tensor([hand]), torch.tensor([obj])
        with torch.no_grad():
            action = self.learner.act(h, o) if self.learning else self.learner.test_action(h, o)
        self._pending = np.array([hand, obj, int(action[0])], dtype=np.int64)
        return int(action[0])

    # --- OnlineLearner --------------------------------------------------------------------
    def begin_episode(self, obs: np.ndarray) -> int:
        return self._choose(obs)

    def step(self, reward: float, obs: np.ndarray, terminated: bool, truncated: bool, *,
             executed: int | None = None) -> int | None:
        if self._pending[2] < 0:
            raise ValueError("step() called outside an episode; call begin_episode() first")
        if executed is not None:  # a real-time robot ran another command than the last one returned
            if isinstance(executed, bool) or not isinstance(executed, (int, np.integer)) \
                    or not 0 <= executed < self.config.actions:
                raise ValueError(f"executed action must be in 0..{self.config.actions - 1}, got {executed!r}")
        reward = float(reward)
        if not np.isfinite(reward):
            raise ValueError(f"reward must be finite, got {reward!r}")
        if not (terminated or truncated):
            self.cells_of(obs)  # a bad next observation (ValueError) must refuse the step before it is learned
        if executed is not None:
            self._pending[2] = int(executed)  # the transition is learned with what was done
        if self.learning:
            hand, obj, action = (torch.tensor([int(v)]) for v in self._pending)
            with torch.no_grad():
                self.learner.remember(hand, obj, action)
                self.learner.learn(torch.tensor([reward]))
        if terminated or truncated:
            self._pending = np.array([-1, -1, -1], dtype=np.int64)
            return None
        return self._choose(obs)

    def abort_episode(self) -> None:
        self._pending = np.array([-1, -1, -1], dtype=np.int64)

    def greedy_policy(self) -> np.ndarray:
        """(cells, cells) test-time move of every (hand, object) pair."""
        with torch.no_grad():
            return self.learner.greedy()[0].numpy()

    def _tensors(self) -> dict[str, torch.Tensor]:
        if self.config.arch == "unified":
            return {"W": self.learner.W, "Q": self.learner.Q, "eta": self.learner.eta,
                    "previous_delta": self.learner.previous_delta}
        return {"Q": self.learner.Q}

    def state_dict(self) -> StateDict:
        state = {name: tensor[0].numpy().copy() for name, tensor in self._tensors().items()}
        state["pending"] = self._pending.copy()
        state["rng_state"] = self.generator.get_state().numpy().copy()
        return state

    def load_state_dict(self, state: StateDict) -> None:
        check_state_dict(self.state_dict(), state)
        pending = np.asarray(state["pending"])
        limits = (self.config.cells, self.config.cells, self.config.actions)
        if not (np.all(pending == -1) or all(0 <= p < n for p, n in zip(pending, limits))):
            raise ValueError(f"state pending {pending.tolist()} out of range")
        for name, value in state.items():
            if not np.all(np.isfinite(value)) and name != "rng_state":
                raise ValueError(f"state {name!r} contains NaN or inf")
        try:
            self.generator.set_state(torch.from_numpy(np.array(state["rng_state"], dtype=np.uint8)))
        except RuntimeError as exc:
            raise ValueError(f"state 'rng_state' is not a torch generator state: {exc}") from None
        for name, tensor in self._tensors().items():
            tensor[0] = torch.from_numpy(np.array(state[name]))
        self._pending = pending.astype(np.int64).copy()

    def weights_finite(self) -> bool:
        """Every weight and adaptive rate is finite (checked after every learning step)."""
        # through numpy views: a torch reduction costs ~15 us per small tensor, numpy's ~2 us
        return all(bool(np.isfinite(tensor.numpy()).all()) for tensor in self._tensors().values())

    def hyperparameters(self) -> dict[str, Any]:
        return self.config.model_dump()
