"""Elman RNN with parametric bias (thesis Sec. 5.2, Fig. 5.1): forward pass and hand-derived BPTT.

Every function here is batched over two leading axes so that one numpy call serves many
independent networks (`N`, e.g. the 100 runs of Table 5.2) and many sequences (`S`, each with a
PB vector of its own):

    params  (N, P)        one flat parameter vector per network, laid out by `ParamLayout`
    inputs  (S, L, I)     the L inputs x_0 .. x_{L-1} of each sequence (shared by all networks)
    pb      (N, S, B)     the PB vector of each sequence, in each network (already squashed, Eq. 5.2)

One time step (context c_t is a verbatim copy of the previous hidden state, c_0 = 0):

    h_t = f(W_in x_t + W_pb pb + W_ctx c_t + b_h),   c_{t+1} = h_t
    y_t = f(W_out h_t + b_out)                        the prediction of x_{t+1}

with f the scaled tanh of Eq. 5.7 for every unit, PB units included. The loss of one pass is
E = 1/2 * sum over sequences, time steps and outputs of (y_t - x_{t+1})^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

GAIN = 1.7159  # Eq. 5.7, LeCun et al. (1998)
SLOPE = 2.0 / 3.0


def activation(x: np.ndarray) -> np.ndarray:
    """Eq. 5.7: f(x) = 1.7159 * tanh(2/3 * x)."""
    return GAIN * np.tanh(SLOPE * x)


def activation_slope(y: np.ndarray) -> np.ndarray:
    """f'(x) written in terms of the output y = f(x): 2/3 * (1.7159 - y^2 / 1.7159)."""
    return SLOPE * (GAIN - y * y / GAIN)


def activation_inverse(y: np.ndarray) -> np.ndarray:
    """x with f(x) = y; used to turn a PB value into its internal value rho (Eq. 5.2)."""
    y = np.asarray(y, dtype=np.float64)
    if np.any(np.abs(y) >= GAIN):
        raise ValueError(f"PB values must lie strictly inside (-{GAIN}, {GAIN}), the range of Eq. 5.7")
    return np.arctanh(y / GAIN) / SLOPE


@dataclass(frozen=True)
class ParamLayout:
    """Where each weight matrix lives inside the flat parameter vector of one network."""

    n_input: int
    n_hidden: int
    n_pb: int

    @cached_property
    def shapes(self) -> dict[str, tuple[int, ...]]:
        i, h, b = self.n_input, self.n_hidden, self.n_pb
        return {
            "w_in": (h, i),  # input -> hidden
            "w_pb": (h, b),  # PB -> hidden
            "w_ctx": (h, h),  # context (previous hidden) -> hidden
            "b_h": (h,),
            "w_out": (i, h),  # hidden -> output (predicts the next input)
            "b_out": (i,),
        }

    @cached_property
    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, shape in self.shapes.items():
            size = math.prod(shape)
            out[name] = slice(start, start + size)
            start += size
        return out

    @cached_property
    def size(self) -> int:
        return sum(math.prod(s) for s in self.shapes.values())

    def fan_in(self) -> np.ndarray:
        """Fan-in of the unit each parameter feeds, for LeCun-style initialisation."""
        fan = np.empty(self.size)
        hidden_fan = self.n_input + self.n_pb + self.n_hidden + 1
        for name, sl in self.slices.items():
            fan[sl] = hidden_fan if name in ("w_in", "w_pb", "w_ctx", "b_h") else self.n_hidden + 1
        return fan

    def unpack(self, params: np.ndarray) -> dict[str, np.ndarray]:
        """Views (N, *shape) into params (N, P); writing to them writes to params."""
        if params.ndim != 2 or params.shape[1] != self.size:
            raise ValueError(f"params must have shape (N, {self.size}), got {params.shape}")
        n = params.shape[0]
        return {k: params[:, self.slices[k]].reshape(n, *s) for k, s in self.shapes.items()}

    def pack(self, parts: dict[str, np.ndarray]) -> np.ndarray:
        """Inverse of unpack: (N, *shape) arrays -> (N, P)."""
        n = next(iter(parts.values())).shape[0]
        return np.concatenate([parts[k].reshape(n, -1) for k in self.shapes], axis=1)


def init_params(layout: ParamLayout, n_networks: int, init_scale: float, rng: np.random.Generator) -> np.ndarray:
    """Uniform in +-init_scale / sqrt(fan_in) (LeCun et al. 1998, matching Eq. 5.7's gain)."""
    bound = init_scale / np.sqrt(layout.fan_in())
    return rng.uniform(-1.0, 1.0, size=(n_networks, layout.size)) * bound


@dataclass
class ForwardPass:
    """Everything the backward pass needs."""

    inputs: np.ndarray  # (S, L, I) given inputs, or (N, S, L, I) fed-back outputs in closed loop
    pb: np.ndarray  # (N, S, B)
    hidden: np.ndarray  # (N, S, L, H)
    outputs: np.ndarray  # (N, S, L, I)
    closed_loop: bool = False  # inputs[t + 1] is outputs[t]: BPTT also runs through the feedback


def forward(layout: ParamLayout, params: np.ndarray, inputs: np.ndarray, pb: np.ndarray) -> ForwardPass:
    """Open-loop (teacher-forced) pass: every x_t is given, y_t predicts x_{t+1}."""
    w = layout.unpack(params)
    n, s, _ = pb.shape
    steps = inputs.shape[1]
    # Input and PB drives do not depend on the recurrence: one matmul for all time steps.
    drive = np.matmul(inputs[None], w["w_in"].transpose(0, 2, 1)[:, None])  # (N, S, L, H)
    drive += (np.matmul(pb, w["w_pb"].transpose(0, 2, 1)) + w["b_h"][:, None, :])[:, :, None, :]
    w_ctx_t = w["w_ctx"].transpose(0, 2, 1)
    hidden = np.empty((n, s, steps, layout.n_hidden))
    h = np.zeros((n, s, layout.n_hidden))  # c_0 = 0
    for t in range(steps):
        h = activation(drive[:, :, t] + np.matmul(h, w_ctx_t))
        hidden[:, :, t] = h
    outputs = activation(np.matmul(hidden, w["w_out"].transpose(0, 2, 1)[:, None]) + w["b_out"][:, None, None, :])
    return ForwardPass(inputs=inputs, pb=pb, hidden=hidden, outputs=outputs)


def forward_closed_loop(
    layout: ParamLayout, params: np.ndarray, first_input: np.ndarray, pb: np.ndarray, steps: int
) -> ForwardPass:
    """Closed-loop pass (Sec. 5.2.2) kept for training: only x_0 (S, I) is given, y_t is x_{t+1}."""
    w = layout.unpack(params)
    n, s, _ = pb.shape
    inputs = np.empty((n, s, steps, layout.n_input))
    hidden = np.empty((n, s, steps, layout.n_hidden))
    outputs = np.empty((n, s, steps, layout.n_input))
    bias = np.matmul(pb, w["w_pb"].transpose(0, 2, 1)) + w["b_h"][:, None, :]
    w_in_t, w_ctx_t, w_out_t = (w[k].transpose(0, 2, 1) for k in ("w_in", "w_ctx", "w_out"))
    x = np.broadcast_to(first_input, (n, s, layout.n_input))
    h = np.zeros((n, s, layout.n_hidden))
    for t in range(steps):
        inputs[:, :, t] = x
        h = activation(np.matmul(x, w_in_t) + np.matmul(h, w_ctx_t) + bias)
        x = activation(np.matmul(h, w_out_t) + w["b_out"][:, None, :])
        hidden[:, :, t], outputs[:, :, t] = h, x
    return ForwardPass(inputs=inputs, pb=pb, hidden=hidden, outputs=outputs, closed_loop=True)


def backward(
    layout: ParamLayout, params: np.ndarray, fp: ForwardPass, targets: np.ndarray, weights: bool = True
) -> tuple[np.ndarray | None, np.ndarray]:
    """BPTT of E = 1/2 sum (y - target)^2.

    Returns (dE/dparams (N, P), dE/dpb (N, S, B) summed over time); with weights=False
    (recognition: weights frozen) the first is None and not computed. The PB error of Eq. 5.1,
    delta^PB summed over t, is -dE/dpb * f'(rho) (see `pb_delta`).
    """
    w = layout.unpack(params)
    n, s, steps, h_units = fp.hidden.shape
    output_slope = activation_slope(fp.outputs)
    hidden_slope = activation_slope(fp.hidden)
    delta_h = np.empty_like(fp.hidden)
    carry = np.zeros((n, s, h_units))  # dE/dh_t arriving through the context copy
    w_ctx = w["w_ctx"]
    if not fp.closed_loop:
        delta_out = (fp.outputs - targets[None]) * output_slope  # (N, S, L, I)
        from_output = np.matmul(delta_out, w["w_out"][:, None])  # (N, S, L, H)
        for t in range(steps - 1, -1, -1):
            d = (from_output[:, :, t] + carry) * hidden_slope[:, :, t]
            delta_h[:, :, t] = d
            carry = np.matmul(d, w_ctx)
    else:  # y_t also reaches the loss through x_{t+1} = y_t -> h_{t+1}
        delta_out = np.empty_like(fp.outputs)
        error = fp.outputs - targets[None]
        fed_back = np.zeros((n, s, layout.n_input))  # dE/dx_{t+1}
        w_in, w_out = w["w_in"], w["w_out"]
        for t in range(steps - 1, -1, -1):
            delta_out[:, :, t] = (error[:, :, t] + fed_back) * output_slope[:, :, t]
            d = (np.matmul(delta_out[:, :, t], w_out) + carry) * hidden_slope[:, :, t]
            delta_h[:, :, t] = d
            carry = np.matmul(d, w_ctx)
            fed_back = np.matmul(d, w_in)
    delta_h_sum = delta_h.sum(axis=2)  # (N, S, H): the PB is the same input at every step
    grad_pb = np.matmul(delta_h_sum, w["w_pb"])  # (N, S, B)
    if not weights:
        return None, grad_pb
    previous_hidden = np.concatenate([np.zeros((n, s, 1, h_units)), fp.hidden[:, :, :-1]], axis=2)

    flat_dh = delta_h.reshape(n, s * steps, h_units).transpose(0, 2, 1)  # (N, H, S*L)
    flat_do = delta_out.reshape(n, s * steps, -1).transpose(0, 2, 1)  # (N, I, S*L)
    grads = {
        "w_in": np.matmul(flat_dh, np.broadcast_to(fp.inputs, (n, s, steps, layout.n_input)).reshape(n, s * steps, -1)),
        "w_pb": np.matmul(delta_h_sum.transpose(0, 2, 1), fp.pb),
        "w_ctx": np.matmul(flat_dh, previous_hidden.reshape(n, s * steps, h_units)),
        "b_h": flat_dh.sum(axis=2),
        "w_out": np.matmul(flat_do, fp.hidden.reshape(n, s * steps, h_units)),
        "b_out": flat_do.sum(axis=2),
    }
    return layout.pack(grads), grad_pb


def pb_delta(grad_pb: np.ndarray, pb: np.ndarray) -> np.ndarray:
    """sum_t delta^PB_{i,t} of Eq. 5.1: the error back-propagated to rho, i.e. -dE/drho."""
    return -grad_pb * activation_slope(pb)


def sequence_mse(fp: ForwardPass, targets: np.ndarray) -> np.ndarray:
    """Mean squared prediction error per network and sequence, (N, S)."""
    return np.mean((fp.outputs - targets[None]) ** 2, axis=(2, 3))


def generate_closed_loop(
    layout: ParamLayout, params: np.ndarray, pb: np.ndarray, first_input: np.ndarray, length: int
) -> np.ndarray:
    """Retrieval (Sec. 5.2.2): PB clamped, y_t fed back as x_{t+1}.

    params (N, P), pb (N, S, B), first_input (S, I) -> sequences (N, S, length, I) whose first
    sample is first_input.
    """
    w = layout.unpack(params)
    n, s, _ = pb.shape
    out = np.empty((n, s, length, layout.n_input))
    x = np.broadcast_to(first_input, (n, s, layout.n_input)).astype(np.float64)
    out[:, :, 0] = x
    bias = np.matmul(pb, w["w_pb"].transpose(0, 2, 1)) + w["b_h"][:, None, :]
    w_in_t, w_ctx_t, w_out_t = (w[k].transpose(0, 2, 1) for k in ("w_in", "w_ctx", "w_out"))
    h = np.zeros((n, s, layout.n_hidden))
    for t in range(1, length):
        h = activation(np.matmul(x, w_in_t) + np.matmul(h, w_ctx_t) + bias)
        x = activation(np.matmul(h, w_out_t) + w["b_out"][:, None, :])
        out[:, :, t] = x
    return out
