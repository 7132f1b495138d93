"""Docking by vision: a two-layer network that learns features and actions from one TD error.

Thesis Ch. 3, Sec. 3.3 (after Weber and Triesch, 2009). The input I (320 = 32x10 pixels) drives a
softmax feature layer s through the feature weights W; s drives the action layer through the action
weights Q; one action is drawn by softmax. The SARSA prediction error delta trains Q (Eq. 3.7) and,
"even when no reward is given", W (Eq. 3.8 / 3.16). After every update W is rectified to be
non-negative and each feature unit's weight vector is normalised to length 1, so that a unit that
wins for one input does not also win for all others.

Pure: arrays in, arrays out. The module-level functions are the thesis's equations one by one (the
tests check them against torch autograd); `DockingAgent` strings them together behind the
`agent.base.OnlineLearner` protocol. `DockingConfig` holds the hyper-parameters a user sets, with
the thesis's values as defaults; the sizes (inputs, actions) and the action symmetry come from the
world and are constructor arguments.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from numba import njit
from pydantic import BaseModel, ConfigDict, Field

from agent.base import Diverged, StateDict, check_state_dict, load_rng_state, rng_state


class DockingConfig(BaseModel):
    """Hyper-parameters of the docking network. Defaults are the thesis's values (Sec. 3.3.1).

    The thesis states Eq. 3.7 and 3.8 as proportionalities and gives no learning rates. lr_q = 0.1
    makes the Q update a tabular SARSA step when s is near one-hot. lr_w = 1.0 is applied to
    Eq. 3.16 without the factor beta_s that the exact gradient carries (dv/dW = beta_s * Eq. 3.16),
    so it is a gradient step of 0.01 on v. W starts uniform in [1 - w_init_spread, 1), then each
    row is normalised (spread 1 is plain U(0, 1)); Q starts uniform in [0, q_init_scale): a small
    positive start lets the non-local rule move W before Q has learned anything, since its bracket
    (Q_ij - sum_k Q_ik s_k) is zero for Q = 0. docs/results.md measures the choices beyond the
    thesis (the fields marked so).
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, strict=True)

    n_features: int = Field(4, ge=1, le=1024, description="feature units j of the softmax layer (Sec. 3.3.1; "
                            "the thesis: 4 in the simple scenario, 36 in the complex one)")
    beta_s: float = Field(100.0, gt=0, le=1e4, description="inverse temperature of the feature softmax "
                          "(Eq. 3.2; the thesis: 100, winner-take-all-like)")
    beta_a_train: float = Field(2.0, gt=0, le=1e4, description="inverse temperature of the action softmax "
                                "while learning (Eq. 3.4; the thesis: 2, to explore)")
    beta_a_test: float = Field(100.0, gt=0, le=1e6, description="inverse temperature of the action softmax with "
                               "learning off and in evaluation episodes (the thesis: 100)")
    gamma: float = Field(0.9, ge=0, le=1, description="discount factor (Eq. 3.6; the thesis: 0.9)")
    lr_q: float = Field(0.1, ge=0, le=10, description="learning rate of the action weights Q (Eq. 3.7)")
    lr_w: float = Field(1.0, ge=0, le=100, description="learning rate of the feature weights W (Eq. 3.8 / 3.16, "
                        "without the factor beta_s)")
    rule: Literal["nonlocal", "local"] = Field("nonlocal", description="feature rule: Eq. 3.16 (non-local, the "
                                               "thesis's for the complex scenario) or Eq. 3.8 without its bracket")
    w_init_spread: float = Field(1.0, gt=0, le=1, description="W starts U(1 - spread, 1) before each row is "
                                 "normalised; 1 is U(0, 1). A small spread makes untrained units respond alike, "
                                 "so fresh units can capture new views")
    q_init_scale: float = Field(0.01, ge=0, le=1, description="Q starts U(0, q_init_scale)")
    normalize_input: bool = Field(False, description="beyond the thesis: I scaled to length 1 before Eq. 3.1, so "
                                  "h_j = cos(W_j, I) and the far, faint landmark competes as sharply as the near one")
    trace_lambda: float = Field(0.0, ge=0, le=1, description="beyond the thesis if > 0: SARSA(lambda) traces for "
                                "Q (replacing, softened for the softmax state s); 0 is the thesis's one-step SARSA")
    lr_final: float = Field(1.0, ge=0, le=1, description="beyond the thesis if < 1: after lr_decay_start learning "
                            "episodes both rates fall linearly to this fraction over lr_decay_trials episodes, then "
                            "stay (stochastic-approximation step sizes let the greedy policy settle)")
    beta_a_final: float | None = Field(None, gt=0, le=1e4, description="beyond the thesis if set: beta_a_train "
                                       "rises geometrically to this value on the rate decay's clock (lr_decay_start, "
                                       "lr_decay_trials). SARSA learns the values of the policy it follows, so a fixed "
                                       "temperature whose values shrink explores more and more; a policy that turns "
                                       "greedy in the limit does not")
    lr_decay_start: int = Field(0, ge=0, le=10**9, description="learning episodes before the rate decay begins")
    lr_decay_trials: int = Field(0, ge=0, le=10**9, description="learning episodes over which the rates fall to "
                                 "lr_final (0: at once)")
    mirror: bool = Field(False, description="beyond the thesis: the world is left-right symmetric, so every "
                         "transition is also learned mirrored (input columns reversed, each action replaced by "
                         "its mirror image, e.g. left <-> right)")
    warmup_episodes: int = Field(0, ge=0, le=100_000, description="beyond the thesis if > 0: in the first this many "
                                 "learning episodes the network explores without learning and keeps every input; "
                                 "then W's rows start on spherical k-means prototypes of those inputs, so each unit "
                                 "wins for one region of view space from the first learning episode (a task keeps "
                                 "at most 20,000 views: warmup_episodes x (max_steps + 1), and that times "
                                 "n_features at most 5,000,000)")


# ---------------------------------------------------------------------------------------------
# The equations, one function each.


def softmax(h: np.ndarray, beta: float) -> np.ndarray:
    """exp(beta h_j) / sum_k exp(beta h_k), shifted by max(h) so beta = 100 cannot overflow."""
    # libm's exp, the one the compiled kernels call, not numpy's: on a CPU with AVX-512 numpy
    # switches to its own exp, which differs from libm's by one ulp on about 5 % of inputs.
    shifted = beta * (h - h.max())
    z = np.fromiter(map(math.exp, shifted.tolist()), float, shifted.size)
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


def decay_progress(episode: int, decay_start: int, decay_trials: int) -> float:
    """How far learning episode `episode` (0-based) is along the decay clock: 0 before `decay_start`,
    then linear up to 1, reached at episode decay_start + decay_trials. The rates and the training
    temperature both follow this one clock."""
    if episode < decay_start:
        return 0.0
    return 1.0 if decay_trials <= 0 else min(1.0, (episode - decay_start) / decay_trials)


def rate_factor(episode: int, decay_start: int, decay_trials: int, lr_final: float) -> float:
    """Multiplier of both learning rates in learning episode `episode` (0-based): 1 before
    `decay_start`, then linear down to `lr_final`, reached at episode decay_start + decay_trials."""
    if lr_final == 1.0:
        return 1.0
    return 1.0 - (1.0 - lr_final) * decay_progress(episode, decay_start, decay_trials)


def training_beta(episode: int, decay_start: int, decay_trials: int, beta_a_train: float,
                  beta_a_final: float | None) -> float:
    """Inverse temperature of the action softmax while learning, in learning episode `episode`:
    beta_a_train, then (with beta_a_final) rising geometrically to beta_a_final on the decay clock,
    so that the policy turns greedy in the limit while the rates fall (GLIE, Singh et al. 2000)."""
    if beta_a_final is None or beta_a_final == beta_a_train:
        return beta_a_train
    progress = decay_progress(episode, decay_start, decay_trials)
    return beta_a_train * (beta_a_final / beta_a_train) ** progress


def sample_action(probs: np.ndarray, rng: np.random.Generator) -> int:
    """Draw an action index from `probs` (inverse CDF; cheaper than rng.choice)."""
    cumulative = np.cumsum(probs)
    index = int(np.searchsorted(cumulative, rng.random() * cumulative[-1], side="right"))
    return min(index, probs.shape[0] - 1)


# ---------------------------------------------------------------------------------------------
# Feature units started on real views, and the mirror image of a view.


def mirror_input(I: np.ndarray, width: int) -> np.ndarray:
    """The flat image I (rows of `width` pixels, row by row) mirrored left-right."""
    return I.reshape(-1, width)[:, ::-1].reshape(-1)


def view_prototypes(views: np.ndarray, k: int, rng: np.random.Generator, iterations: int = 20) -> np.ndarray:
    """k non-negative unit-length prototypes of `views` by spherical k-means.

    Views are scaled to length 1 (all-zero views are dropped), seeded by k-means++ on the cosine
    distance 1 - cos, then each prototype is moved to the normalised mean of the views it wins
    (largest cosine, i.e. the unit that would win the softmax of Eq. 3.2 for that view). A
    prototype that wins no view keeps its place. Returns (m, n_inputs) with m = min(k, number of
    distinct non-zero views).
    """
    views = np.asarray(views, dtype=np.float64)
    if views.ndim != 2 or not np.isfinite(views).all() or (views < 0).any():
        raise ValueError("views must be a finite, non-negative 2-D array (one view per row)")
    if int(k) < 1 or int(iterations) < 0:
        raise ValueError(f"k must be >= 1 and iterations >= 0, got {k}, {iterations}")
    norms = np.linalg.norm(views, axis=1)
    unit = np.unique(views[norms > 0] / norms[norms > 0, None], axis=0)
    if unit.shape[0] == 0:
        raise ValueError("views are all zero: nothing to build prototypes from")
    k = min(int(k), unit.shape[0])
    chosen = [int(rng.integers(unit.shape[0]))]
    distance = 1.0 - unit @ unit[chosen[0]]
    for _ in range(1, k):  # k-means++: next seed drawn in proportion to the squared distance
        weights = np.maximum(distance, 0.0) ** 2
        chosen.append(int(rng.choice(unit.shape[0], p=weights / weights.sum())) if weights.sum() > 0
                      else int(rng.integers(unit.shape[0])))
        distance = np.minimum(distance, 1.0 - unit @ unit[chosen[-1]])
    prototypes = unit[chosen].copy()
    for _ in range(int(iterations)):
        winner = np.argmax(unit @ prototypes.T, axis=1)
        for j in range(k):
            members = unit[winner == j]
            if members.shape[0]:
                mean = members.sum(axis=0)
                prototypes[j] = mean / np.linalg.norm(mean)
    return prototypes


def check_mirror_actions(mirror_actions: tuple[int, ...], n_actions: int) -> tuple[int, ...]:
    """`mirror_actions` as a tuple; ValueError unless it is a permutation of the actions that is its
    own inverse (a swap of pairs)."""
    try:
        mirror = tuple(int(a) for a in mirror_actions)
    except (TypeError, ValueError):
        raise ValueError(f"mirror_actions must be a sequence of action indices, got {mirror_actions!r}") from None
    if sorted(mirror) != list(range(n_actions)):
        raise ValueError(f"mirror_actions must be a permutation of 0..{n_actions - 1}, got {mirror!r}")
    if any(mirror[mirror[a]] != a for a in range(n_actions)):
        raise ValueError(f"mirror_actions must be its own inverse (a swap of pairs), got {mirror!r}")
    return mirror


# ---------------------------------------------------------------------------------------------
# The same steps compiled (numba), one call each.
#
# DockingAgent spends a step on a few dozen numpy calls over arrays of 4-1,280 numbers, so at 4
# feature units nearly all of its ~200 us went to call overhead. These kernels repeat the numpy
# path's operations in its order, so on one machine the results are the same to the last bit
# (tests/agent/test_docking_compiled.py checks it): dot products go through the same BLAS calls as
# numpy's `@`, `exp` is libm's on both paths (softmax), a sum follows numpy's pairwise summation, and a row's
# squared length numpy's `einsum("ij,ij->i")` (two lanes, eight numbers per round). Every figure
# measured with the numpy path therefore stands.
#
# * compiled_act: s = features(W, I), a ~ softmax(beta_a Q s) by inverse CDF on the caller's
#   uniform draw u, and v = Q_a . s (Eq. 3.1-3.5);
# * compiled_value: v = Q_a . features(W, I) for a given action;
# * compiled_learn: DockingAgent._learn_reference's update in place, returning (status, delta, v);
#   nothing is written unless the status is LEARNED (the caller raises Diverged otherwise).

LEARNED, DELTA_NOT_FINITE, W_NOT_FINITE, UPDATE_NOT_FINITE = 0, 1, 2, 3
_SKIP = 1e-16  # a row whose change is below this per weight is skipped (DockingAgent._moved_W)


@njit(cache=True)
def _block_sum(a, start, n):
    """sum(a[start:start + n]) for n <= 128, in numpy's order (eight partial sums)."""
    if n < 8:
        total = 0.0
        for i in range(start, start + n):
            total += a[i]
        return total
    r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
    r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
    i = 8
    while i < n - n % 8:
        k = start + i
        r0 += a[k]
        r1 += a[k + 1]
        r2 += a[k + 2]
        r3 += a[k + 3]
        r4 += a[k + 4]
        r5 += a[k + 5]
        r6 += a[k + 6]
        r7 += a[k + 7]
        i += 8
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        total += a[start + i]
        i += 1
    return total


@njit(cache=True)
def _pairwise_sum(a, start, n):
    """sum(a[start:start + n]) in numpy's order: a sum of more than 128 numbers is split in two
    halves (the first a multiple of 8) whose sums are added. A cached numba function must not call
    itself, so the recursion runs on an explicit stack (post-order: both halves, then their sum)."""
    depth = 128  # two entries wait per level of halving: room for any n an int64 can count
    node_start, node_count = np.empty(depth, np.int64), np.empty(depth, np.int64)
    node_split = np.zeros(depth, np.bool_)  # True: both halves are summed, add them
    values = np.empty(depth)
    nodes, sums = 1, 0
    node_start[0], node_count[0] = start, n
    while nodes:
        nodes -= 1
        s, m = node_start[nodes], node_count[nodes]
        if node_split[nodes]:
            node_split[nodes] = False
            sums -= 1
            values[sums - 1] = values[sums - 1] + values[sums]  # left + right
        elif m <= 128:
            values[sums] = _block_sum(a, s, m)
            sums += 1
        else:
            half = m // 2 - (m // 2) % 8
            node_start[nodes], node_count[nodes], node_split[nodes] = s, m, True
            node_start[nodes + 1], node_count[nodes + 1] = s + half, m - half  # the right half, second
            node_start[nodes + 2], node_count[nodes + 2] = s, half  # the left half, first
            nodes += 3
    return values[0]


@njit(cache=True)
def _squared_length(row):
    """sum(row * row) in the order of numpy's einsum("ij,ij->i") for float64 (two lanes, four
    multiply-adds per lane and round, the last term first)."""
    n = row.shape[0]
    lane0, lane1 = 0.0, 0.0
    i = 0
    while n - i >= 8:
        t0 = row[i + 6] * row[i + 6] + lane0
        t1 = row[i + 7] * row[i + 7] + lane1
        t0 = row[i + 4] * row[i + 4] + t0
        t1 = row[i + 5] * row[i + 5] + t1
        t0 = row[i + 2] * row[i + 2] + t0
        t1 = row[i + 3] * row[i + 3] + t1
        lane0 = row[i] * row[i] + t0
        lane1 = row[i + 1] * row[i + 1] + t1
        i += 8
    while i < n:  # the tail, two at a time, the missing second number read as zero
        lane0 = row[i] * row[i] + lane0
        lane1 = (row[i + 1] * row[i + 1] if i + 1 < n else 0.0) + lane1
        i += 2
    return 0.0 + (lane0 + lane1)


@njit(cache=True)
def _softmax(h, beta):
    """exp(beta (h - max h)) / sum (agent.docking.softmax)."""
    largest = h[0]
    for k in range(1, h.shape[0]):
        if h[k] > largest or math.isnan(h[k]):
            largest = h[k]
    z = np.empty_like(h)
    for k in range(h.shape[0]):
        z[k] = math.exp(beta * (h[k] - largest))
    total = _pairwise_sum(z, 0, z.shape[0])
    for k in range(z.shape[0]):
        z[k] = z[k] / total
    return z


@njit(cache=True)
def _features(W, I, beta_s):
    return _softmax(np.dot(W, I), beta_s)  # Eq. 3.1, 3.2


@njit(cache=True)
def compiled_act(W, Q, I, beta_s, beta_a, u):
    """(a, v): the action drawn for input I with the uniform number u, and v = Q_a . s."""
    s = _features(W, I, beta_s)
    probs = _softmax(np.dot(Q, s), beta_a)  # Eq. 3.3, 3.4
    cumulative = np.empty_like(probs)  # agent.docking.sample_action: inverse CDF
    running = 0.0
    for k in range(probs.shape[0]):
        running = running + probs[k] if k else probs[0]
        cumulative[k] = running
    x = u * cumulative[-1]
    index = 0
    while index < cumulative.shape[0] and cumulative[index] <= x:  # searchsorted, side="right"
        index += 1
    action = min(index, probs.shape[0] - 1)
    return action, np.dot(Q[action], s)  # Eq. 3.5


@njit(cache=True)
def compiled_value(W, Q, I, beta_s, action):
    """v = Q_a . features(W, I) (Eq. 3.5)."""
    return np.dot(Q[action], _features(W, I, beta_s))


@njit(cache=True)
def compiled_learn(W, Q, trace_Q, I, action, reward, v_next, gamma, lr_q, lr_w, beta_s, nonlocal_rule,
          use_traces, trace_decay):
    """One update of the pending transition (I, action), in place. Returns (status, delta, v)."""
    s = _features(W, I, beta_s)
    v = np.dot(Q[action], s)
    delta = reward + gamma * v_next - v  # Eq. 3.6
    if not math.isfinite(delta):
        return DELTA_NOT_FINITE, delta, v
    n_features, n_inputs = W.shape
    step_w = np.empty(n_features)  # lr_w times the row coefficient of the outer product
    for j in range(n_features):
        if nonlocal_rule:  # Eq. 3.16, with Q before its update
            step_w[j] = lr_w * ((delta * s[j]) * (Q[action, j] - v))
        else:  # Eq. 3.8 without the bracket
            step_w[j] = lr_w * (delta * s[j])
    scale = lr_q * delta
    if use_traces:  # replacing traces, softened for the softmax state (DockingAgent._learn_reference)
        trace = trace_Q * trace_decay
        for i in range(Q.shape[0]):
            for j in range(n_features):
                trace[i, j] *= 1.0 - s[j]
        for j in range(n_features):
            trace[action, j] += s[j]
        new_Q = Q + scale * trace  # Eq. 3.7 with the trace in place of a_i s_j
    else:
        trace = trace_Q
        new_Q = Q.copy()
        for j in range(n_features):
            new_Q[action, j] += scale * s[j]  # Eq. 3.7
    largest_input = 0.0
    for n in range(n_inputs):
        if I[n] > largest_input:
            largest_input = I[n]
    rows = np.empty(n_features, np.int64)
    moving = 0
    for j in range(n_features):
        if abs(step_w[j]) * largest_input > _SKIP:
            rows[moving] = j
            moving += 1
    moved = np.empty((moving, n_inputs))
    for r in range(moving):
        j = rows[r]
        for n in range(n_inputs):
            x = W[j, n] + step_w[j] * I[n]
            moved[r, n] = x if (x > 0.0 or math.isnan(x)) else 0.0  # np.maximum(x, 0.0)
    norms = np.empty(moving)
    finite = True
    for r in range(moving):
        norms[r] = math.sqrt(_squared_length(moved[r]))
        finite = finite and math.isfinite(norms[r])
        for n in range(n_inputs):
            finite = finite and math.isfinite(moved[r, n])
    if not finite:  # inf / inf would be NaN in W
        return W_NOT_FINITE, delta, v
    for r in range(moving):
        if norms[r] == 0.0:  # rectification zeroed the whole row: keep the old one
            moved[r, :] = W[rows[r], :]
            norms[r] = 1.0
        for n in range(n_inputs):
            moved[r, n] = moved[r, n] / norms[r]
            finite = finite and math.isfinite(moved[r, n])
    for i in range(Q.shape[0]):
        for j in range(n_features):
            finite = finite and math.isfinite(new_Q[i, j])
    if not finite:
        return UPDATE_NOT_FINITE, delta, v
    if use_traces:
        trace_Q[:, :] = trace
    Q[:, :] = new_Q
    for r in range(moving):
        W[rows[r], :] = moved[r, :]
    return LEARNED, delta, v


@njit(cache=True)
def compiled_all_finite(W, Q, trace_Q):
    """W, Q and the traces hold no NaN or inf (DockingAgent.weights_finite, in ~1 us)."""
    for a in (W, Q, trace_Q):
        for x in a.flat:
            if not math.isfinite(x):
                return False
    return True


@njit(cache=True)
def compiled_checked_input(I, normalize):
    """(ok, I'): False if I holds a NaN or inf; else I, scaled to length 1 when `normalize` and
    not all zero (the length as np.linalg.norm: the square root of numpy's dot product)."""
    for x in I:
        if not math.isfinite(x):
            return False, I
    if not normalize:
        return True, I
    norm = math.sqrt(np.dot(I, I))
    if norm > 0.0:
        return True, I / norm
    return True, I


@njit(cache=True)
def compiled_mirror(I, width):
    """The flat image I (rows of `width` pixels) mirrored left-right (agent.docking.mirror_input)."""
    out = np.empty_like(I)
    for row in range(I.shape[0] // width):
        start = row * width
        for column in range(width):
            out[start + column] = I[start + width - 1 - column]
    return out


def warm_up_compiled() -> None:
    """Compile every kernel for the argument types DockingAgent passes (or load them from numba's
    cache): a cold compile took 12.8 s on the 2-core dev VM, which must not fall on a robot's first step."""
    W = np.full((2, 4), 0.5)
    Q = np.zeros((3, 2))
    I = np.ones(4)
    compiled_act(W, Q, I, 100.0, 10.0, 0.5)
    compiled_value(W, Q, I, 100.0, 1)
    for nonlocal_rule in (True, False):
        compiled_learn(W.copy(), Q.copy(), np.zeros_like(Q), I, 0, 0.0, 0.0, 0.9, 0.1, 0.1, 100.0, nonlocal_rule, False, 0.0)
    compiled_all_finite(W, Q, Q)
    for normalize in (True, False):
        compiled_checked_input(I, normalize)
    compiled_mirror(I, 2)


# ---------------------------------------------------------------------------------------------
# The learner.


class DockingAgent:
    """SARSA with a learned softmax feature layer (Sec. 3.3.1), one transition at a time.

    Per step: s' = features(W, I'); a' ~ softmax(beta_a Q s'); v' = Q_a' . s' (0 if terminated).
    The pending transition (I, a) is valued with the *current* weights, v = Q_a . features(W, I),
    so that the update is delta times the gradient of the current estimate (Eq. 3.11); then
    Q += lr_q dQ (Eq. 3.7), W += lr_w dW (Eq. 3.16 or local Eq. 3.8), W rectified and normalised.
    On truncation (the 25-step limit, not a real end of the task) the agent still bootstraps
    from v' of the final observation. With `learning = False` no weight changes and actions are
    drawn with beta_a_test from a random stream of their own, so that evaluation episodes never
    change what training does.

    `n_inputs`, `n_actions`, `image_width` (columns of the flat input, for the mirror) and
    `mirror_actions` (the mirror image of each action; needed with config.mirror) come from the world.
    """

    def __init__(self, config: DockingConfig, seed: int = 0, *, n_inputs: int = 320, n_actions: int = 4,
                 image_width: int = 32, mirror_actions: tuple[int, ...] = (), compiled: bool = True) -> None:
        if not isinstance(config, DockingConfig):
            raise ValueError(f"config must be a DockingConfig, got {type(config).__name__}")
        for name, size in (("n_inputs", n_inputs), ("n_actions", n_actions), ("image_width", image_width)):
            if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
                raise ValueError(f"{name} must be a positive integer, got {size!r}")
        if n_actions < 2:
            raise ValueError(f"n_actions must be at least 2, got {n_actions}")
        self.mirror_actions = check_mirror_actions(mirror_actions, n_actions) if config.mirror else ()
        if config.mirror and n_inputs % image_width:
            raise ValueError(f"image_width must divide n_inputs = {n_inputs}, got {image_width}")
        self.config = config
        # The compiled steps (compiled_act, compiled_learn, ...) or the numpy reference: the same arithmetic,
        # bit for bit; the reference is kept readable and is what the kernels are tested against.
        self.compiled = bool(compiled)
        self.n_inputs, self.n_actions, self.image_width = int(n_inputs), int(n_actions), int(image_width)
        self.learning = True
        self.rng = np.random.default_rng(seed)  # weights, training actions, the warm-up's k-means
        self.eval_rng = np.random.default_rng([int(seed), 1])  # actions with learning off
        c = config
        W0 = self.rng.uniform(1.0 - c.w_init_spread, 1.0, (c.n_features, self.n_inputs))
        self.W = rectify_normalize(W0)
        self.Q = self.rng.uniform(0.0, c.q_init_scale, (self.n_actions, c.n_features))
        self._pending_input = np.zeros(self.n_inputs)
        self._pending_action = -1  # -1: no episode in progress
        self.trace_Q = np.zeros_like(self.Q)  # eligibility of each (action, feature) for Q
        self.episodes_learned = 0  # learning episodes after the warm-up: the clock of the rate decay
        self.warmup_left = int(c.warmup_episodes)  # warm-up episodes still to come
        self._warmup_views: list[np.ndarray] = []
        self._in_warmup_episode = False
        self.last_delta = 0.0  # for diagnostics only

    @property
    def warming_up(self) -> bool:
        """True while the warm-up collects views (config.warmup_episodes): nothing is learned."""
        return self.warmup_left > 0

    # -- protocol --------------------------------------------------------------------------

    def begin_episode(self, obs: np.ndarray) -> int:
        I = self._check_obs(obs)
        self._close_warmup_episode()  # an unfinished episode is dropped, as by abort_episode
        self._in_warmup_episode = self.learning and self.warming_up
        if self._in_warmup_episode:
            self._warmup_views.append(I)
        if self.learning and not self._in_warmup_episode:
            self.episodes_learned += 1  # before the first action: the episode's temperature is on its clock
        action = self._act(I)
        self._pending_input = I
        self.trace_Q[:] = 0.0  # traces never cross an episode boundary
        self._pending_action = action
        return action

    def step(self, reward: float, obs: np.ndarray, terminated: bool, truncated: bool, *,
             executed: int | None = None) -> int | None:
        if self._pending_action < 0:
            raise ValueError("step() called with no episode in progress; call begin_episode first")
        if executed is not None:  # a real-time robot ran another command than the last one returned
            if isinstance(executed, bool) or not isinstance(executed, (int, np.integer)) \
                    or not 0 <= executed < self.n_actions:
                raise ValueError(f"executed action must be in 0..{self.n_actions - 1}, got {executed!r}")
        reward = float(reward)
        if not np.isfinite(reward):
            raise ValueError(f"reward must be finite, got {reward!r}")
        I_next = self._check_obs(obs)
        if executed is not None:
            self._pending_action = int(executed)  # the transition is learned with what was done
        if self._in_warmup_episode:
            self._warmup_views.append(I_next)
        if terminated:
            next_action, v_next = None, 0.0
        else:
            next_action, v_next = self._act_valued(I_next)
        if self.learning and not self._in_warmup_episode:
            self._learn(self._pending_input, self._pending_action, reward, v_next)
            if self.mirror_actions:
                self._learn_mirrored(reward, I_next, next_action)
        if terminated or truncated:
            self._pending_action = -1
            self._close_warmup_episode()
            return None
        self._pending_input = I_next
        self._pending_action = next_action
        return next_action

    def abort_episode(self) -> None:
        self._pending_action = -1
        self._close_warmup_episode()

    def state_dict(self) -> StateDict:
        return {
            "W": self.W.copy(),
            "Q": self.Q.copy(),
            "pending_input": self._pending_input.copy(),
            "pending_action": np.array([self._pending_action], dtype=np.int64),
            "trace_Q": self.trace_Q.copy(),
            "episodes_learned": np.array([self.episodes_learned], dtype=np.int64),
            "warmup_left": np.array([self.warmup_left], dtype=np.int64),
            "warmup_views": np.array(self._warmup_views, dtype=np.float32).reshape(-1, self.n_inputs),
            "rng_state": rng_state(self.rng),
            "eval_rng_state": rng_state(self.eval_rng),
        }

    def load_state_dict(self, state: StateDict) -> None:
        state = dict(state)
        # States written before traces, the rate decay, the warm-up or the evaluation stream existed:
        # no trace pending, the decay clock at 0, no warm-up left, an evaluation stream from the seed's.
        state.setdefault("trace_Q", np.zeros_like(self.Q))
        state.setdefault("episodes_learned", np.array([0], dtype=np.int64))
        state.setdefault("warmup_left", np.array([0], dtype=np.int64))
        state.setdefault("eval_rng_state", rng_state(self.eval_rng))
        views = np.asarray(state.pop("warmup_views", np.zeros((0, self.n_inputs), np.float32)))
        if views.ndim != 2 or views.shape[1] != self.n_inputs or views.dtype != np.float32:
            raise ValueError(f"state 'warmup_views': expected float32 (n, {self.n_inputs}), got {views.dtype} {views.shape}")
        expected = self.state_dict()
        del expected["warmup_views"]
        check_state_dict(expected, state)
        W = np.asarray(state["W"], dtype=np.float64)
        Q = np.asarray(state["Q"], dtype=np.float64)
        pending_action = int(np.asarray(state["pending_action"])[0])
        if not (np.all(np.isfinite(W)) and np.all(np.isfinite(Q)) and np.all(np.isfinite(views))):
            raise ValueError("state W, Q and warmup_views must be finite")
        if np.any(W < 0) or not np.allclose(np.linalg.norm(W, axis=1), 1.0):
            raise ValueError("state W must be non-negative with rows of length 1")
        if not -1 <= pending_action < self.n_actions:
            raise ValueError(f"state pending_action {pending_action} out of range")
        episodes_learned = int(np.asarray(state["episodes_learned"])[0])
        warmup_left = int(np.asarray(state["warmup_left"])[0])
        if episodes_learned < 0 or warmup_left < 0:
            raise ValueError(f"state episodes_learned {episodes_learned} / warmup_left {warmup_left} is negative")
        load_rng_state(self.rng, state["rng_state"])
        load_rng_state(self.eval_rng, state["eval_rng_state"])
        self.W, self.Q = W.copy(), Q.copy()
        self._pending_input = np.asarray(state["pending_input"], dtype=np.float64).copy()
        self._pending_action = pending_action
        self.trace_Q = np.asarray(state["trace_Q"], dtype=np.float64).copy()
        self.episodes_learned, self.warmup_left = episodes_learned, warmup_left
        self._warmup_views = [row.astype(np.float64) for row in views]
        self._in_warmup_episode = False

    def weights_finite(self) -> bool:
        """W, Q and the traces are finite (a few microseconds: checked after every learning step)."""
        if self.compiled:
            return bool(compiled_all_finite(self.W, self.Q, self.trace_Q))
        return bool(np.isfinite(self.W).all() and np.isfinite(self.Q).all() and np.isfinite(self.trace_Q).all())

    def hyperparameters(self) -> dict[str, Any]:
        return {**self.config.model_dump(), "n_inputs": self.n_inputs, "n_actions": self.n_actions,
                "image_width": self.image_width, "mirror_actions": list(self.mirror_actions)}

    # -- helpers ---------------------------------------------------------------------------

    def init_features_from_views(self, views: np.ndarray, iterations: int = 20) -> int:
        """Start the feature units on prototypes of real views (beyond the thesis).

        W's rows become `view_prototypes` of `views`, so that each unit wins for one region of view
        space from the start and the TD rule only has to refine them. Rows beyond the number of
        distinct views keep their random start. Returns the number of rows set. Uses the agent's
        generator, so it is reproducible from the seed.
        """
        views = np.asarray(views, dtype=np.float64)
        if views.ndim != 2 or views.shape[1] != self.n_inputs:
            raise ValueError(f"views must have shape (n, {self.n_inputs}), got {views.shape}")
        prototypes = view_prototypes(views, self.config.n_features, self.rng, iterations)
        self.W[: prototypes.shape[0]] = prototypes
        return int(prototypes.shape[0])

    def greedy_action(self, obs: np.ndarray) -> int:
        """The action with the largest h_i (the beta_a -> infinity limit); no state change."""
        s = features(self.W, self._check_obs(obs), self.config.beta_s)
        return int(np.argmax(self.Q @ s))

    def _close_warmup_episode(self) -> None:
        """End of a warm-up episode: count it, and after the last one start W on the views."""
        if not self._in_warmup_episode:
            return
        self._in_warmup_episode = False
        self.warmup_left -= 1
        if self.warmup_left == 0:
            views, self._warmup_views = np.array(self._warmup_views), []
            if np.any(views > 0):  # a robot that never saw the landmark keeps the random start
                self.init_features_from_views(views)

    def _check_obs(self, obs: np.ndarray) -> np.ndarray:
        I = np.ascontiguousarray(obs, dtype=np.float64)  # (the kernels take contiguous arrays)
        if I.shape != (self.n_inputs,):
            raise ValueError(f"observation shape {I.shape}, expected ({self.n_inputs},)")
        if self.compiled:
            finite, I = compiled_checked_input(I, self.config.normalize_input)
            if not finite:
                raise ValueError("observation contains NaN or inf")
            return I
        if not np.isfinite(I).all():
            raise ValueError("observation contains NaN or inf")
        if self.config.normalize_input:
            norm = float(np.linalg.norm(I))
            if norm > 0.0:
                I = I / norm  # h_j = cos(W_j, I): W rows have length 1 as well
        return I

    @property
    def beta_a(self) -> float:
        """The action softmax's inverse temperature now: the training one (on its schedule) while
        learning, beta_a_test otherwise."""
        c = self.config
        if not self.learning:
            return c.beta_a_test
        return training_beta(max(self.episodes_learned - 1, 0), c.lr_decay_start, c.lr_decay_trials,
                             c.beta_a_train, c.beta_a_final)

    def _draw(self, s: np.ndarray) -> int:
        return sample_action(action_probs(self.Q, s, self.beta_a), self.rng if self.learning else self.eval_rng)

    def _act_valued(self, I: np.ndarray) -> tuple[int, float]:
        """The action drawn for input I and its value v = Q_a . s (Eq. 3.1-3.5)."""
        c = self.config
        if not self.compiled:
            s = features(self.W, I, c.beta_s)
            action = self._draw(s)
            return action, value(self.Q, s, action)
        rng = self.rng if self.learning else self.eval_rng
        action, v = compiled_act(self.W, self.Q, I, c.beta_s, self.beta_a, rng.random())
        return int(action), float(v)

    def _act(self, I: np.ndarray) -> int:
        return self._act_valued(I)[0]

    def _learn_mirrored(self, reward: float, I_next: np.ndarray, next_action: int | None) -> None:
        """The one-step update of the pending transition's mirror image (config.mirror)."""
        c, width = self.config, self.image_width
        mirror = compiled_mirror if self.compiled else mirror_input
        I = mirror(self._pending_input, width)
        action = self.mirror_actions[self._pending_action]
        v_next = 0.0
        if next_action is not None:
            I_next_mirrored, next_mirrored = mirror(I_next, width), self.mirror_actions[next_action]
            if self.compiled:
                v_next = float(compiled_value(self.W, self.Q, I_next_mirrored, c.beta_s, next_mirrored))
            else:
                v_next = value(self.Q, features(self.W, I_next_mirrored, c.beta_s), next_mirrored)
        self._learn(I, action, reward, v_next, traces=False)

    def _learn(self, I: np.ndarray, action: int, reward: float, v_next: float, traces: bool = True) -> None:
        if not self.compiled:
            return self._learn_reference(I, action, reward, v_next, traces)
        c = self.config
        factor = rate_factor(self.episodes_learned - 1, c.lr_decay_start, c.lr_decay_trials, c.lr_final)
        use_traces = c.trace_lambda > 0.0 and traces
        status, delta, v = compiled_learn(self.W, self.Q, self.trace_Q, I, int(action), float(reward), float(v_next),
                                         c.gamma, c.lr_q * factor, c.lr_w * factor, c.beta_s, c.rule == "nonlocal",
                                         use_traces, c.gamma * c.trace_lambda)
        if status == DELTA_NOT_FINITE:
            raise Diverged(f"prediction error delta = {delta!r} (reward {reward!r}, v {v!r}, v' {v_next!r})")
        if status == W_NOT_FINITE:
            raise Diverged("the update of W is non-finite")
        if status == UPDATE_NOT_FINITE:
            raise Diverged("the update of Q or W is non-finite")
        if traces:
            self.last_delta = delta

    def _learn_reference(self, I: np.ndarray, action: int, reward: float, v_next: float, traces: bool = True) -> None:
        """The update in numpy, equation by equation; `compiled_learn` repeats it."""
        c = self.config
        factor = rate_factor(self.episodes_learned - 1, c.lr_decay_start, c.lr_decay_trials, c.lr_final)
        lr_q, lr_w = c.lr_q * factor, c.lr_w * factor
        s = features(self.W, I, c.beta_s)
        v = value(self.Q, s, action)
        delta = td_error(reward, v_next, v, c.gamma)  # Eq. 3.6
        if not math.isfinite(delta):  # before any weight moves: the task restores and stops learning
            raise Diverged(f"prediction error delta = {delta!r} (reward {reward!r}, v {v!r}, v' {v_next!r})")
        if traces:
            self.last_delta = delta
        # Both W rules are outer products row_coefficient_j * I_n; build only the coefficients.
        if c.rule == "nonlocal":  # Eq. 3.16, with Q before its update
            row_coefficient = delta * s * (self.Q[action] - self.Q[action] @ s)
        else:  # Eq. 3.8 without the bracket
            row_coefficient = delta * s
        if c.trace_lambda > 0.0 and traces:
            # SARSA(lambda): earlier (action, state) pairs of this episode share delta, decayed by
            # (gamma lambda) per step, so a reward reaches the far states of a 20-step walk within
            # one trial. Replacing traces, softened for the softmax state: the current state's
            # traces of every action are cleared in proportion to s before the chosen one is set.
            trace = self.trace_Q * (c.gamma * c.trace_lambda)
            trace *= 1.0 - s
            trace[action] += s
            new_Q = self.Q + lr_q * delta * trace  # Eq. 3.7 with the trace in place of a_i s_j
        else:
            trace = None
            new_Q = self.Q.copy()
            new_Q[action] += lr_q * delta * s  # Eq. 3.7 (only the chosen action's row is non-zero)
        rows, new_rows = self._moved_W(lr_w * row_coefficient, I)
        # Everything is computed before anything is written, so a non-finite update leaves the
        # weights as they were (the task then restores its last good copy and stops learning).
        if not (np.isfinite(new_Q).all() and np.isfinite(new_rows).all()):
            raise Diverged("the update of Q or W is non-finite")
        if trace is not None:
            self.trace_Q[:] = trace
        self.Q[:] = new_Q
        if rows.size:
            self.W[rows] = new_rows

    def _moved_W(self, row_coefficient: np.ndarray, I: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rows of W that move and their new values: W += outer(row_coefficient, I), then
        rectify_normalize, touching only rows that move.

        Same result as `rectify_normalize(W + outer(...), fallback=W)`: with beta_s = 100 most
        s_j are ~1e-30, and a change below 1e-16 per weight is lost to float64 rounding of
        weights ~1/sqrt(320) anyway, so those rows are skipped (keeps a step at tens of us).
        """
        rows = np.flatnonzero(np.abs(row_coefficient) * I.max(initial=0.0) > 1e-16)
        if rows.size == 0:
            return rows, self.W[:0]
        old = self.W[rows]
        moved = old + np.outer(row_coefficient[rows], I)
        np.maximum(moved, 0.0, out=moved)
        norms = np.sqrt(np.einsum("ij,ij->i", moved, moved))
        if not (np.isfinite(norms).all() and np.isfinite(moved).all()):  # inf / inf would be NaN in W
            raise Diverged("the update of W is non-finite")
        dead = norms == 0.0  # rectification zeroed the whole row: keep the old one
        if dead.any():
            moved[dead], norms[dead] = old[dead], 1.0
        return rows, moved / norms[:, None]
