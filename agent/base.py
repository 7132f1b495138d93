"""The contract every online learner in `agent/` follows.

Learners are pure: arrays in, arrays out, no I/O, no clocks, no threads. The agent service
(`services/agent_service.py`) drives them from Zenoh messages; experiments drive them from a
Gymnasium env in-process. Both call the same four methods in the same order:

    action = learner.begin_episode(obs)
    while episode runs:
        action = learner.step(reward, next_obs, terminated, truncated)   # None once it ended
    (or learner.abort_episode() when the robot vanished and no final observation will come)

`learner.learning` switches learning on and off. With learning off the weights are frozen and
the learner acts with its evaluation (test) policy, e.g. the thesis's large test-time beta.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

StateDict = dict[str, np.ndarray]


@runtime_checkable
class OnlineLearner(Protocol):
    """A learner that acts and learns one transition at a time."""

    learning: bool

    def begin_episode(self, obs: np.ndarray) -> int:
        """First observation of an episode; returns the first action."""
        ...

    def step(
        self, reward: float, obs: np.ndarray, terminated: bool, truncated: bool, *, executed: int | None = None
    ) -> int | None:
        """Feedback for the last action and the next observation.

        `executed`: the action the robot actually ran since the last observation, when it is not the
        one this learner returned (a real-time robot that ran an older command); the transition is
        learned with it. ValueError if it is not an action of the learner (nothing learned).
        Returns the next action, or None when `terminated or truncated` (episode over).
        """
        ...

    def abort_episode(self) -> None:
        """The episode ended without a final observation (robot lost): drop pending state."""
        ...

    def state_dict(self) -> StateDict:
        """All arrays needed to resume exactly: weights and learner state (e.g. adaptive rates, RNG)."""
        ...

    def load_state_dict(self, state: StateDict) -> None:
        """Inverse of state_dict. Raises ValueError on missing keys or wrong shapes."""
        ...

    def hyperparameters(self) -> dict[str, Any]:
        """JSON-serialisable hyper-parameters (the dataclass as a dict)."""
        ...


class Diverged(ArithmeticError):
    """A learner's prediction error, an update or its weights became NaN or infinite.

    A learner raises it *before* it applies the update when it can (the weights stay as they
    were); the task that drives it then stops learning and restores its last finite weights.
    """


def state_finite(state: StateDict) -> bool:
    """True when every float array of `state` is finite (RNG states and counters are not floats)."""
    return all(np.isfinite(a).all() for a in state.values() if np.asarray(a).dtype.kind in "fc")


def learner_finite(learner: Any) -> bool:
    """Whether `learner`'s weights are finite: its own cheap `weights_finite()` if it has one,
    else every float array of its state_dict (a copy, so callers keep this off the hot path)."""
    check = getattr(learner, "weights_finite", None)
    return bool(check()) if callable(check) else state_finite(learner.state_dict())


def check_state_dict(expected: StateDict, given: StateDict) -> None:
    """Raise ValueError unless `given` has exactly the keys, shapes and dtypes of `expected`.

    Every learner's load_state_dict calls this first, so that a checkpoint from another
    configuration is refused with a clear message instead of corrupting the weights.
    """
    missing = sorted(set(expected) - set(given))
    extra = sorted(set(given) - set(expected))
    if missing or extra:
        raise ValueError(f"state keys differ: missing {missing}, unexpected {extra}")
    for key, ref in expected.items():
        arr = np.asarray(given[key])
        if key.endswith("rng_state"):  # serialised RNG state: its length varies
            if arr.dtype != np.uint8 or arr.ndim != 1:
                raise ValueError(f"state {key!r}: expected a 1-D uint8 array")
            continue
        if arr.shape != ref.shape:
            raise ValueError(f"state {key!r}: shape {arr.shape}, expected {ref.shape}")
        if arr.dtype != ref.dtype:
            raise ValueError(f"state {key!r}: dtype {arr.dtype}, expected {ref.dtype}")


def rng_state(rng: np.random.Generator) -> np.ndarray:
    """A numpy Generator's state as a uint8 array, so it can live in safetensors."""
    import json

    return np.frombuffer(json.dumps(rng.bit_generator.state).encode(), dtype=np.uint8).copy()


def load_rng_state(rng: np.random.Generator, state: np.ndarray) -> None:
    import json

    rng.bit_generator.state = json.loads(bytes(np.asarray(state, dtype=np.uint8)).decode())
