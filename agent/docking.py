"""Docking by vision: a two-layer network that learns features and actions from one TD error.

Thesis Ch. 3, Sec. 3.3 (after Weber and Triesch, 2009). The input I (320 = 32x10 pixels) drives a
softmax feature layer s through the feature weights W; s drives the action layer through the action
weights Q; one action is drawn by softmax. The SARSA prediction error delta trains Q (Eq. 3.7) and,
"even when no reward is given", W (Eq. 3.8 / 3.16). After every update W is rectified to be
non-negative and each feature unit's weight vector is normalised to length 1, so that a unit that
wins for one input does not also win for all others.

Pure: arrays in, arrays out. The module-level functions are the thesis's equations one by one (the
tests check them against torch autograd); `DockingAgent` strings them together behind the
`agent.base.OnlineLearner` protocol.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from agent.base import StateDict, check_state_dict, load_rng_state, rng_state
from agent.docking_views import mirror_input, view_prototypes


@dataclass
class DockingConfig:
    """Hyper-parameters. Defaults are the thesis's values where it gives them (Sec. 3.3.1).

    The thesis gives no learning rates (Eq. 3.7 and 3.8 are stated as proportionalities), so:

    * `lr_q = 0.1`: the action weights carry the value estimate; with a near-one-hot state s the
      Q update is a tabular SARSA update. The training policy (beta_a = 2 on values <= 1) is close
      to random, so single returns are noisy: in the sweep on the simple scenario (docs/results.md)
      lr_q = 0.3 and 1.0 made Q, and the greedy test policy, swing from trial to trial, 0.01-0.03
      learned no better within 300 trials, and 0.1 was best.
    * `lr_w = 1.0`: the feature update is applied *without* the beta_s factor that the exact
      gradient carries (Eq. 3.16 drops it into the proportionality; dv/dW = beta_s * Eq. 3.16),
      so 1.0 here is a gradient step of 0.01 on v. With beta_s = 100 the bracket of Eq. 3.16 is
      small except for inputs near a feature boundary, so the non-local rule needs a larger rate
      than the local one; 1.0 was best for it in the same sweep (0.1 and 5.0 were worse).
    * `w_init_spread`, `q_init_scale`: W starts uniform in [1 - w_init_spread, 1) (then each row
      is normalised; spread 1 is plain U(0, 1)); Q starts uniform in [0, q_init_scale). A small
      spread makes every untrained unit respond alike to any input, so a unit that has learned
      one landmark view only wins for similar views and fresh units can capture the others. A small
      positive Q start is needed for the non-local rule: with Q = 0 its bracket (Q_ij - sum_k
      Q_ik s_k) is zero and W could not move before Q has learned anything.
    * `normalize_input` (not in the thesis, off by default): the input I is scaled to length 1
      before Eq. 3.1, as the W rows are (Sec. 3.3.1), so h_j = W_j . I is the cosine between a
      unit's field and the view. Raw, the far landmark (~6 faint pixels) gives |I| << 1, h is tiny
      for every unit and beta_s = 100 cannot make the softmax winner-take-all there; with |I| = 1
      the competition is equally sharp at every distance. An all-zero input stays zero.
      Measured (docs/results.md): it lifts the simple scenario at beta_a_train = 10 (99.5 %) but
      not at the thesis's beta_a_train = 2, nor the complex scenario, so it stays off by default.
    * `trace_lambda` (not in the thesis, 0 by default = its one-step SARSA): SARSA(lambda)
      eligibility traces for Q (replacing traces, softened for the softmax state s). From 2 m the
      walk needs ~19 steps, so with one-step SARSA the reward creeps back one state per visit;
      with traces one rewarded trial updates the whole path. W keeps its one-step rule (3.8/3.16).
    * `lr_final`, `lr_decay_start`, `lr_decay_trials` (not in the thesis; lr_final = 1 is its
      constant rates): after `lr_decay_start` learning episodes both rates fall linearly to
      `lr_final` times their value over the next `lr_decay_trials` episodes, then stay there, so a
      lifelong learner keeps learning at the lower rate. With constant rates the greedy policy of
      a complex run swings by up to 20 points between checks 100 trials apart and can collapse in
      the last 100 (docs/results.md, follow-up 3): stochastic-approximation step sizes let it settle.
    * `mirror_actions`, `image_width` (not in the thesis; empty = off): the docking world is
      left-right symmetric (the landmark, the start and docking regions, the action set), so every
      transition also teaches its mirror image: the input with its columns reversed (the flat
      input is `image_width` columns per row) and each action replaced by `mirror_actions[a]`
      (e.g. left <-> right). After the real update the learner makes the same one-step update on
      the mirrored transition. Trained networks otherwise fail on one side of the line far more
      than on the other (docs/results.md, issue 3 follow-up 4).
    """

    n_inputs: int = 320  # 32 x 10 pixel image (Sec. 3.2)
    n_features: int = 4  # 4 (simple scenario) or 36 (complex scenario)
    n_actions: int = 4  # forward, backward, left, right (6 with the two turns)
    beta_s: float = 100.0  # feature softmax, winner-take-all-like (Eq. 3.2)
    beta_a_train: float = 2.0  # action softmax while learning: explore (Eq. 3.4)
    beta_a_test: float = 100.0  # action softmax with learning off: exploit
    gamma: float = 0.9  # discount (Eq. 3.6)
    lr_q: float = 0.1
    lr_w: float = 1.0
    rule: Literal["nonlocal", "local"] = "nonlocal"  # Eq. 3.16 or Eq. 3.8 without the bracket
    w_init_spread: float = 1.0
    q_init_scale: float = 0.01
    normalize_input: bool = False  # deviation: I scaled to length 1, so h_j = cos(W_j, I)
    trace_lambda: float = 0.0  # deviation if > 0: SARSA(lambda) traces for Q; 0 is the thesis's SARSA
    lr_final: float = 1.0  # deviation if < 1: rates decay to this fraction (see above)
    lr_decay_start: int = 0  # learning episodes before the decay begins
    lr_decay_trials: int = 0  # episodes over which it falls to lr_final (0: at once)
    mirror_actions: tuple[int, ...] = ()  # deviation if set: also learn each transition mirrored
    image_width: int = 32  # columns of the flattened input image (used by the mirror)

    def __post_init__(self) -> None:
        for name in ("n_inputs", "n_features", "n_actions"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.n_actions < 2:
            raise ValueError(f"n_actions must be at least 2, got {self.n_actions}")
        if not 0.0 < self.w_init_spread <= 1.0:
            raise ValueError(f"w_init_spread must lie in (0, 1], got {self.w_init_spread!r}")
        for name in ("beta_s", "beta_a_train", "beta_a_test"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        for name in ("lr_q", "lr_w", "q_init_scale"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a non-negative number, got {value!r}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {self.gamma!r}")
        if not 0.0 <= self.lr_final <= 1.0:
            raise ValueError(f"lr_final must lie in [0, 1], got {self.lr_final!r}")
        for name in ("lr_decay_start", "lr_decay_trials"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
        if not 0.0 <= self.trace_lambda <= 1.0:
            raise ValueError(f"trace_lambda must lie in [0, 1], got {self.trace_lambda!r}")
        if self.rule not in ("nonlocal", "local"):
            raise ValueError(f"rule must be 'nonlocal' or 'local', got {self.rule!r}")
        try:
            self.mirror_actions = tuple(int(a) for a in self.mirror_actions)
        except (TypeError, ValueError):
            raise ValueError(f"mirror_actions must be a sequence of action indices, got {self.mirror_actions!r}") from None
        if self.mirror_actions:
            if sorted(self.mirror_actions) != list(range(self.n_actions)):
                raise ValueError(f"mirror_actions must be a permutation of 0..{self.n_actions - 1}, "
                                 f"got {self.mirror_actions!r}")
            if any(self.mirror_actions[self.mirror_actions[a]] != a for a in range(self.n_actions)):
                raise ValueError(f"mirror_actions must be its own inverse (a swap of pairs), got {self.mirror_actions!r}")
            if not isinstance(self.image_width, (int, np.integer)) or self.image_width < 1 \
                    or self.n_inputs % self.image_width:
                raise ValueError(f"image_width must divide n_inputs = {self.n_inputs}, got {self.image_width!r}")


# ---------------------------------------------------------------------------------------------
# The equations, one function each.


def softmax(h: np.ndarray, beta: float) -> np.ndarray:
    """exp(beta h_j) / sum_k exp(beta h_k), shifted by max(h) so beta = 100 cannot overflow."""
    z = np.exp(beta * (h - h.max()))
    return z / z.sum()


def features(W: np.ndarray, I: np.ndarray, beta_s: float) -> np.ndarray:
    """Feature layer state s for input I."""
    h = W @ I  # Eq. 3.1
    return softmax(h, beta_s)  # Eq. 3.2


def action_probs(Q: np.ndarray, s: np.ndarray, beta_a: float) -> np.ndarray:
    """Probability of each action given state s."""
    h = Q @ s  # Eq. 3.3
    return softmax(h, beta_a)  # Eq. 3.4


def value(Q: np.ndarray, s: np.ndarray, action: int) -> float:
    """v = sum_kl Q_kl a_k s_l with a one-hot on `action` (Eq. 3.5)."""
    return float(Q[action] @ s)


def td_error(reward: float, v_next: float, v: float, gamma: float) -> float:
    """delta = r + gamma v' - v (Eq. 3.6); pass v_next = 0 after a terminal step."""
    return reward + gamma * v_next - v


def delta_Q(delta: float, s: np.ndarray, action: int, n_actions: int) -> np.ndarray:
    """Delta Q_ij = delta a_i s_j (Eq. 3.7 = Eq. 3.12), before the learning rate."""
    dQ = np.zeros((n_actions, s.shape[0]))
    dQ[action] = delta * s
    return dQ


def delta_W_nonlocal(
    delta: float, s: np.ndarray, I: np.ndarray, Q: np.ndarray, action: int
) -> np.ndarray:
    """Delta W_jn = delta s_j I_n (Q_ij - sum_k Q_ik s_k), i = chosen action (Eq. 3.8 = 3.16).

    This is delta * dv/dW / beta_s: the softmax derivative (Eq. 3.14-3.15) carries a factor
    beta_s that the thesis folds into the proportionality constant.
    """
    bracket = Q[action] - Q[action] @ s  # (Q_ij - sum_k Q_ik s_k) for every j
    return np.outer(delta * s * bracket, I)


def delta_W_local(delta: float, s: np.ndarray, I: np.ndarray) -> np.ndarray:
    """Delta W_jn = delta s_j I_n: Eq. 3.8 without its bracketed non-local terms."""
    return np.outer(delta * s, I)


def rectify_normalize(W: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    """Rectify W to be non-negative and scale each row to length 1 (Sec. 3.3.1).

    A row that the rectification leaves all-zero cannot be normalised; it keeps its `fallback`
    row (the weights before the update) so that no feature unit dies. Without a fallback such a
    row raises ValueError.
    """
    W = np.maximum(W, 0.0)
    norms = np.linalg.norm(W, axis=1)
    dead = norms == 0.0
    if dead.any():
        if fallback is None:
            raise ValueError("a feature weight row is all zero after rectification")
        W[dead] = fallback[dead]
        norms[dead] = np.linalg.norm(W[dead], axis=1)
    return W / norms[:, None]


def rate_factor(episode: int, decay_start: int, decay_trials: int, lr_final: float) -> float:
    """Multiplier of both learning rates in learning episode `episode` (0-based): 1 before
    `decay_start`, then linear down to `lr_final`, reached at episode decay_start + decay_trials."""
    if lr_final == 1.0 or episode < decay_start:
        return 1.0
    progress = 1.0 if decay_trials <= 0 else min(1.0, (episode - decay_start) / decay_trials)
    return 1.0 - (1.0 - lr_final) * progress


def sample_action(probs: np.ndarray, rng: np.random.Generator) -> int:
    """Draw an action index from `probs` (inverse CDF; cheaper than rng.choice)."""
    cumulative = np.cumsum(probs)
    index = int(np.searchsorted(cumulative, rng.random() * cumulative[-1], side="right"))
    return min(index, probs.shape[0] - 1)


# ---------------------------------------------------------------------------------------------
# The learner.


class DockingAgent:
    """SARSA with a learned softmax feature layer (Sec. 3.3.1), one transition at a time.

    Per step: s' = features(W, I'); a' ~ softmax(beta_a Q s'); v' = Q_a' . s' (0 if terminated).
    The pending transition (I, a) is valued with the *current* weights, v = Q_a . features(W, I),
    so that the update is delta times the gradient of the current estimate (Eq. 3.11); then
    Q += lr_q dQ (Eq. 3.7), W += lr_w dW (Eq. 3.16 or local Eq. 3.8), W rectified and normalised.
    On truncation (the 25-step limit, not a real end of the task) the agent still bootstraps
    from v' of the final observation. With `learning = False` no weight changes and actions
    are drawn with beta_a_test.
    """

    def __init__(self, config: DockingConfig, seed: int = 0) -> None:
        if not isinstance(config, DockingConfig):
            raise ValueError(f"config must be a DockingConfig, got {type(config).__name__}")
        self.config = config
        self.learning = True
        self.rng = np.random.default_rng(seed)
        c = config
        W0 = self.rng.uniform(1.0 - c.w_init_spread, 1.0, (c.n_features, c.n_inputs))
        self.W = rectify_normalize(W0)
        self.Q = self.rng.uniform(0.0, c.q_init_scale, (c.n_actions, c.n_features))
        self._pending_input = np.zeros(c.n_inputs)
        self._pending_action = -1  # -1: no episode in progress
        self.trace_Q = np.zeros_like(self.Q)  # eligibility of each (action, feature) for Q
        self.episodes_learned = 0  # episodes begun with learning on: the clock of the rate decay
        self.last_delta = 0.0  # for diagnostics only

    # -- protocol --------------------------------------------------------------------------

    def begin_episode(self, obs: np.ndarray) -> int:
        I = self._check_obs(obs)
        action = self._act(I)  # a previous unfinished episode is dropped, as by abort_episode
        self._pending_input = I
        self.trace_Q[:] = 0.0  # traces never cross an episode boundary
        self._pending_action = action
        if self.learning:
            self.episodes_learned += 1
        return action

    def step(self, reward: float, obs: np.ndarray, terminated: bool, truncated: bool) -> int | None:
        if self._pending_action < 0:
            raise ValueError("step() called with no episode in progress; call begin_episode first")
        reward = float(reward)
        if not np.isfinite(reward):
            raise ValueError(f"reward must be finite, got {reward!r}")
        I_next = self._check_obs(obs)
        if terminated:
            next_action, v_next = None, 0.0
        else:
            s_next = features(self.W, I_next, self.config.beta_s)
            next_action = self._draw(s_next)
            v_next = value(self.Q, s_next, next_action)
        if self.learning:
            self._learn(self._pending_input, self._pending_action, reward, v_next)
            if self.config.mirror_actions:
                self._learn_mirrored(reward, I_next, next_action)
        if terminated or truncated:
            self._pending_action = -1
            return None
        self._pending_input = I_next
        self._pending_action = next_action
        return next_action

    def abort_episode(self) -> None:
        self._pending_action = -1

    def state_dict(self) -> StateDict:
        return {
            "W": self.W.copy(),
            "Q": self.Q.copy(),
            "pending_input": self._pending_input.copy(),
            "pending_action": np.array([self._pending_action], dtype=np.int64),
            "trace_Q": self.trace_Q.copy(),
            "episodes_learned": np.array([self.episodes_learned], dtype=np.int64),
            "rng_state": rng_state(self.rng),
        }

    def load_state_dict(self, state: StateDict) -> None:
        if "trace_Q" not in state:  # a checkpoint from before the traces existed: no trace pending
            state = {**state, "trace_Q": np.zeros_like(self.Q)}
        if "episodes_learned" not in state:  # from before the rate decay: its clock starts again
            state = {**state, "episodes_learned": np.array([0], dtype=np.int64)}
        check_state_dict(self.state_dict(), state)
        W = np.asarray(state["W"], dtype=np.float64)
        Q = np.asarray(state["Q"], dtype=np.float64)
        pending_action = int(np.asarray(state["pending_action"])[0])
        if not (np.all(np.isfinite(W)) and np.all(np.isfinite(Q))):
            raise ValueError("state W and Q must be finite")
        if np.any(W < 0) or not np.allclose(np.linalg.norm(W, axis=1), 1.0):
            raise ValueError("state W must be non-negative with rows of length 1")
        if not -1 <= pending_action < self.config.n_actions:
            raise ValueError(f"state pending_action {pending_action} out of range")
        episodes_learned = int(np.asarray(state["episodes_learned"])[0])
        if episodes_learned < 0:
            raise ValueError(f"state episodes_learned {episodes_learned} is negative")
        load_rng_state(self.rng, state["rng_state"])
        self.W, self.Q = W.copy(), Q.copy()
        self._pending_input = np.asarray(state["pending_input"], dtype=np.float64).copy()
        self._pending_action = pending_action
        self.trace_Q = np.asarray(state["trace_Q"], dtype=np.float64).copy()
        self.episodes_learned = episodes_learned

    def hyperparameters(self) -> dict[str, Any]:
        return asdict(self.config)

    # -- helpers ---------------------------------------------------------------------------

    def init_features_from_views(self, views: np.ndarray, iterations: int = 20) -> int:
        """Start the feature units on prototypes of real views (beyond the thesis).

        The thesis starts W at random; here W's rows become `view_prototypes` of `views` (e.g.
        inputs rendered at random poses over the start region), so that each of the units wins
        for one region of view space from the first trial and the TD rule only has to refine
        them. Rows beyond the number of distinct views keep their random start. Returns the
        number of rows set. Uses the agent's generator, so it is reproducible from the seed.
        """
        views = np.asarray(views, dtype=np.float64)
        if views.ndim != 2 or views.shape[1] != self.config.n_inputs:
            raise ValueError(f"views must have shape (n, {self.config.n_inputs}), got {views.shape}")
        prototypes = view_prototypes(views, self.config.n_features, self.rng, iterations)
        self.W[: prototypes.shape[0]] = prototypes
        return int(prototypes.shape[0])

    def greedy_action(self, obs: np.ndarray) -> int:
        """The action with the largest h_i (the beta_a -> infinity limit); no state change."""
        s = features(self.W, self._check_obs(obs), self.config.beta_s)
        return int(np.argmax(self.Q @ s))

    def _check_obs(self, obs: np.ndarray) -> np.ndarray:
        I = np.asarray(obs, dtype=np.float64)
        if I.shape != (self.config.n_inputs,):
            raise ValueError(f"observation shape {I.shape}, expected ({self.config.n_inputs},)")
        if not np.isfinite(I).all():
            raise ValueError("observation contains NaN or inf")
        if self.config.normalize_input:
            norm = float(np.linalg.norm(I))
            if norm > 0.0:
                I = I / norm  # h_j = cos(W_j, I): W rows have length 1 as well
        return I

    def _draw(self, s: np.ndarray) -> int:
        beta_a = self.config.beta_a_train if self.learning else self.config.beta_a_test
        return sample_action(action_probs(self.Q, s, beta_a), self.rng)

    def _act(self, I: np.ndarray) -> int:
        return self._draw(features(self.W, I, self.config.beta_s))

    def _learn_mirrored(self, reward: float, I_next: np.ndarray, next_action: int | None) -> None:
        """The one-step update of the pending transition's mirror image (see DockingConfig)."""
        c = self.config
        I = mirror_input(self._pending_input, c.image_width)
        action = c.mirror_actions[self._pending_action]
        v_next = 0.0
        if next_action is not None:
            s_next = features(self.W, mirror_input(I_next, c.image_width), c.beta_s)
            v_next = value(self.Q, s_next, c.mirror_actions[next_action])
        self._learn(I, action, reward, v_next, traces=False)

    def _learn(self, I: np.ndarray, action: int, reward: float, v_next: float, traces: bool = True) -> None:
        c = self.config
        factor = rate_factor(self.episodes_learned - 1, c.lr_decay_start, c.lr_decay_trials, c.lr_final)
        lr_q, lr_w = c.lr_q * factor, c.lr_w * factor
        s = features(self.W, I, c.beta_s)
        v = value(self.Q, s, action)
        delta = td_error(reward, v_next, v, c.gamma)  # Eq. 3.6
        if traces:
            self.last_delta = delta
        # Both W rules are outer products row_coefficient_j * I_n; build only the coefficients.
        if c.rule == "nonlocal":  # Eq. 3.16, with Q before its update
            row_coefficient = delta * s * (self.Q[action] - self.Q[action] @ s)
        else:  # Eq. 3.8 without the bracket
            row_coefficient = delta * s
        if c.trace_lambda > 0.0 and traces:
            # SARSA(lambda) (beyond the thesis): earlier (action, state) pairs of this episode
            # share delta, decayed by (gamma lambda) per step, so a reward reaches the far states
            # of a 20-step walk within one trial instead of one step back per trial. Replacing
            # traces, softened for the softmax state: the current state's traces of every action
            # are cleared in proportion to s before the chosen action's is set.
            self.trace_Q *= c.gamma * c.trace_lambda
            self.trace_Q *= 1.0 - s
            self.trace_Q[action] += s
            self.Q += lr_q * delta * self.trace_Q  # Eq. 3.7 with the trace in place of a_i s_j
        else:
            self.Q[action] += lr_q * delta * s  # Eq. 3.7 (only the chosen action's row is non-zero)
        self._update_W(lr_w * row_coefficient, I)

    def _update_W(self, row_coefficient: np.ndarray, I: np.ndarray) -> None:
        """W += outer(row_coefficient, I), then rectify_normalize, touching only rows that move.

        Same result as `rectify_normalize(W + outer(...), fallback=W)`: with beta_s = 100 most
        s_j are ~1e-30, and a change below 1e-16 per weight is lost to float64 rounding of
        weights ~1/sqrt(320) anyway, so those rows are skipped (keeps a step at tens of us).
        """
        rows = np.flatnonzero(np.abs(row_coefficient) * I.max(initial=0.0) > 1e-16)
        if rows.size == 0:
            return
        old = self.W[rows]
        moved = old + np.outer(row_coefficient[rows], I)
        np.maximum(moved, 0.0, out=moved)
        norms = np.sqrt(np.einsum("ij,ij->i", moved, moved))
        dead = norms == 0.0  # rectification zeroed the whole row: keep the old one
        if dead.any():
            moved[dead], norms[dead] = old[dead], 1.0
        self.W[rows] = moved / norms[:, None]
