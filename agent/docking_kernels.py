"""Compiled (numba) steps of the docking learner (thesis Ch. 3, Sec. 3.3.1).

`DockingAgent` spends a step on a few dozen numpy calls over arrays of 4-100 numbers, so at 4
feature units nearly all of its ~200 us went to call overhead. These kernels do the same
arithmetic in one call each:

* `act`: s = features(W, I) (Eq. 3.1-3.2), a ~ softmax(beta_a Q s) (Eq. 3.3-3.4) by inverse CDF
  on the caller's uniform draw `u`, and v = Q_a . s (Eq. 3.5);
* `value_of`: v = Q_a . features(W, I) for a given action;
* `learn`: one SARSA update of Q and W (Eq. 3.6, 3.7, 3.8 / 3.16, traces if asked), then W's
  moved rows rectified and normalised, exactly as `DockingAgent._learn_reference`.

They repeat the reference's operations in its order, so on one machine the results are the same
to the last bit (tests/agent/test_docking_kernels.py checks it): dot products go through the
same BLAS calls as numpy's `@`, `exp` through the same libm, a sum follows numpy's pairwise
summation, and a row's squared length follows numpy's `einsum("ij,ij->i")` (two lanes, eight
numbers per round). Every figure measured with the numpy path therefore stands.

Status codes of `learn` (the caller turns them into `agent.base.Diverged`; nothing is written
unless the status is OK): OK, DELTA_NOT_FINITE, W_NOT_FINITE, UPDATE_NOT_FINITE.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

OK, DELTA_NOT_FINITE, W_NOT_FINITE, UPDATE_NOT_FINITE = 0, 1, 2, 3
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
def act(W, Q, I, beta_s, beta_a, u):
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
def value_of(W, Q, I, beta_s, action):
    """v = Q_a . features(W, I) (Eq. 3.5)."""
    return np.dot(Q[action], _features(W, I, beta_s))


@njit(cache=True)
def learn(W, Q, trace_Q, I, action, reward, v_next, gamma, lr_q, lr_w, beta_s, nonlocal_rule,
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
    return OK, delta, v


@njit(cache=True)
def all_finite(W, Q, trace_Q):
    """W, Q and the traces hold no NaN or inf (DockingAgent.weights_finite, in ~1 us)."""
    for a in (W, Q, trace_Q):
        for x in a.flat:
            if not math.isfinite(x):
                return False
    return True


@njit(cache=True)
def checked_input(I, normalize):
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
def mirrored(I, width):
    """The flat image I (rows of `width` pixels) mirrored left-right (agent.docking.mirror_input)."""
    out = np.empty_like(I)
    for row in range(I.shape[0] // width):
        start = row * width
        for column in range(width):
            out[start + column] = I[start + width - 1 - column]
    return out


def warm_up() -> None:
    """Compile every kernel for the argument types DockingAgent passes (or load them from numba's
    cache, a few ms): a cold compile takes 5-15 s, which must not fall on a robot's first step."""
    W = np.full((2, 4), 0.5)
    Q = np.zeros((3, 2))
    I = np.ones(4)
    act(W, Q, I, 100.0, 10.0, 0.5)
    value_of(W, Q, I, 100.0, 1)
    for nonlocal_rule in (True, False):
        learn(W.copy(), Q.copy(), np.zeros_like(Q), I, 0, 0.0, 0.0, 0.9, 0.1, 0.1, 100.0, nonlocal_rule, False, 0.0)
    all_finite(W, Q, Q)
    for normalize in (True, False):
        checked_input(I, normalize)
    mirrored(I, 2)
