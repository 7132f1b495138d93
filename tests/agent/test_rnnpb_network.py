"""BPTT and activation checks of agent/rnnpb/network.py against torch autograd."""

import numpy as np
import pytest
import torch

from agent.rnnpb.network import (
    GAIN,
    ParamLayout,
    activation,
    activation_inverse,
    activation_slope,
    backward,
    forward,
    forward_closed_loop,
    generate_closed_loop,
    init_params,
    pb_delta,
)

torch.set_num_threads(1)


def torch_loss(layout, params, inputs, targets, rho, closed_loop=False):
    """E = 1/2 sum (y - x_next)^2 of the RNNPB, written directly in torch for autograd."""
    f = lambda x: GAIN * torch.tanh(2.0 / 3.0 * x)  # noqa: E731
    loss = 0.0
    for n in range(params.shape[0]):
        w = {k: params[n, sl].reshape(layout.shapes[k]) for k, sl in layout.slices.items()}
        pb = f(rho[n])  # Eq. 5.2
        h = torch.zeros(inputs.shape[0], layout.n_hidden, dtype=torch.float64)
        x = inputs[:, 0]
        for t in range(inputs.shape[1]):
            if not closed_loop:
                x = inputs[:, t]
            h = f(x @ w["w_in"].T + pb @ w["w_pb"].T + h @ w["w_ctx"].T + w["b_h"])
            y = f(h @ w["w_out"].T + w["b_out"])
            x = y
            loss = loss + 0.5 * ((y - targets[:, t]) ** 2).sum()
    return loss


@pytest.mark.parametrize("n_networks,n_seq,n_input,n_pb", [(1, 1, 1, 1), (3, 2, 2, 2), (2, 4, 3, 1)])
def test_bptt_matches_autograd(n_networks, n_seq, n_input, n_pb):
    rng = np.random.default_rng(7)
    layout = ParamLayout(n_input, 6, n_pb)
    params = init_params(layout, n_networks, 1.5, rng)
    seqs = rng.uniform(-1, 1, size=(n_seq, 7, n_input))
    rho = rng.normal(size=(n_networks, n_seq, n_pb))
    inputs, targets = seqs[:, :-1], seqs[:, 1:]

    fp = forward(layout, params, inputs, activation(rho))
    grad, grad_pb = backward(layout, params, fp, targets)
    delta = pb_delta(grad_pb, activation(rho))

    p_t = torch.tensor(params, requires_grad=True)
    rho_t = torch.tensor(rho, requires_grad=True)
    loss = torch_loss(layout, p_t, torch.tensor(inputs), torch.tensor(targets), rho_t)
    loss.backward()
    np.testing.assert_allclose(grad, p_t.grad.numpy(), rtol=1e-9, atol=1e-12)
    # Eq. 5.1 adds gamma * sum_t delta^PB to rho: delta^PB is minus the loss gradient w.r.t. rho.
    np.testing.assert_allclose(delta, -rho_t.grad.numpy(), rtol=1e-9, atol=1e-12)
    # The PB-only backward (recognition) gives the same PB gradient.
    none, grad_pb_only = backward(layout, params, fp, targets, weights=False)
    assert none is None
    np.testing.assert_allclose(grad_pb_only, grad_pb)
    # The forward pass's loss equals the torch loss (open loop).
    ours = 0.5 * np.sum((fp.outputs - targets[None]) ** 2)
    assert ours == pytest.approx(loss.item(), rel=1e-12)


@pytest.mark.parametrize("n_networks,n_seq,n_input,n_pb", [(1, 1, 1, 1), (2, 3, 2, 2)])
def test_closed_loop_bptt_matches_autograd(n_networks, n_seq, n_input, n_pb):
    rng = np.random.default_rng(11)
    layout = ParamLayout(n_input, 5, n_pb)
    params = init_params(layout, n_networks, 1.5, rng)
    seqs = rng.uniform(-1, 1, size=(n_seq, 6, n_input))
    rho = rng.normal(size=(n_networks, n_seq, n_pb))
    fp = forward_closed_loop(layout, params, seqs[:, 0], activation(rho), 5)
    np.testing.assert_allclose(fp.outputs, generate_closed_loop(layout, params, activation(rho), seqs[:, 0], 6)[:, :, 1:])
    grad, grad_pb = backward(layout, params, fp, seqs[:, 1:])
    p_t = torch.tensor(params, requires_grad=True)
    rho_t = torch.tensor(rho, requires_grad=True)
    loss = torch_loss(layout, p_t, torch.tensor(seqs[:, :-1]), torch.tensor(seqs[:, 1:]), rho_t, closed_loop=True)
    loss.backward()
    np.testing.assert_allclose(grad, p_t.grad.numpy(), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(pb_delta(grad_pb, activation(rho)), -rho_t.grad.numpy(), rtol=1e-9, atol=1e-12)


def test_activation_is_eq_5_7_and_slope_and_inverse_are_consistent():
    x = np.linspace(-4, 4, 41)
    np.testing.assert_allclose(activation(x), 1.7159 * np.tanh(2.0 / 3.0 * x))
    eps = 1e-6
    numeric = (activation(x + eps) - activation(x - eps)) / (2 * eps)
    np.testing.assert_allclose(activation_slope(activation(x)), numeric, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(activation_inverse(activation(x)), x, atol=1e-9)
    with pytest.raises(ValueError):
        activation_inverse(np.array([1.8]))


def test_closed_loop_equals_open_loop_fed_with_its_own_outputs():
    rng = np.random.default_rng(3)
    layout = ParamLayout(2, 5, 2)
    params = init_params(layout, 2, 1.0, rng)
    pb = rng.uniform(-1, 1, size=(2, 3, 2))
    first = rng.uniform(-1, 1, size=(3, 2))
    gen = generate_closed_loop(layout, params, pb, first, 6)
    assert gen.shape == (2, 3, 6, 2)
    for n in range(2):
        fp = forward(layout, params[n : n + 1], gen[n, :, :-1], pb[n : n + 1])
        np.testing.assert_allclose(fp.outputs[0], gen[n, :, 1:], atol=1e-12)


def test_unpack_rejects_wrong_shape():
    layout = ParamLayout(2, 4, 2)
    with pytest.raises(ValueError, match="params must have shape"):
        layout.unpack(np.zeros((1, layout.size + 1)))
    parts = layout.unpack(np.arange(layout.size, dtype=float)[None])
    np.testing.assert_array_equal(layout.pack(parts)[0], np.arange(layout.size))
