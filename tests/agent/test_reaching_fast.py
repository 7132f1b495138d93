"""The compiled reaching kernels against the torch learners, on the same random stream."""

import numpy as np
import pytest
import torch

from agent.reaching.common import AdaptiveRateConfig
from agent.reaching.cubic import CubicConfig, CubicQ
from agent.reaching.fast import FastCubic, FastUnified, train_fast_until_converged
from agent.reaching.unified import UnifiedConfig, UnifiedSigmaPi
from sim.reaching import BatchedReachingWorld

torch.set_num_threads(1)


def _reference_and_stream(learner_cls, config, size, runs, steps, seed):
    """Run the torch path `steps` iterations; return its start and end state and the stream it drew."""
    gen = torch.Generator().manual_seed(seed)
    world = BatchedReachingWorld(size, runs, generator=gen)
    cells, actions = world.geometry.cells, world.geometry.actions
    learner = learner_cls(cells, actions, runs, config, generator=gen)
    start = {k: v.clone() for k, v in vars(learner).items() if isinstance(v, torch.Tensor)}
    start_cells = (world.hand.clone(), world.object.clone())
    replay = torch.Generator()
    replay.set_state(gen.get_state())
    squared, successes = torch.zeros(runs), torch.zeros(runs)
    for _ in range(steps):
        reward, reached = world.step(learner.act(world.hand, world.object))
        delta = learner.learn(reward)
        squared += torch.where(reached, delta * delta, torch.zeros_like(delta))
        successes += reached.float()
    # the same draws, in the same order: softmax uniform (R, 1), then the two fresh cells (R,)
    uniforms, new_hand, new_obj = [], [], []
    for _ in range(steps):
        uniforms.append(torch.rand((runs, 1), generator=replay)[:, 0])
        new_hand.append(torch.randint(cells, (runs,), generator=replay))
        new_obj.append(torch.randint(cells, (runs,), generator=replay))
    stream = [torch.stack(x, dim=1).numpy() for x in (uniforms, new_hand, new_obj)]
    return world, learner, start, start_cells, stream, (squared, successes)


def _load(fast, start, start_cells):
    for name, tensor in start.items():
        if hasattr(fast, name) and name not in ("hand", "object"):
            setattr(fast, name, tensor.numpy().astype(np.float64))
    fast.hand, fast.object = (c.numpy().astype(np.int64) for c in start_cells)


@pytest.mark.parametrize("runs", [1, 3])
def test_cubic_kernel_matches_torch_path(runs):
    config = CubicConfig()
    world, ref, start, cells, stream, (squared, successes) = _reference_and_stream(CubicQ, config, 3, runs, 400, seed=runs)
    fast = FastCubic(world.next_cell.numpy(), runs, config, rng=np.random.default_rng(0))
    _load(fast, start, cells)
    fast.advance(*stream)
    assert not np.allclose(fast.Q, start["Q"].numpy())  # something was learned
    np.testing.assert_allclose(fast.Q, ref.Q.numpy(), atol=1e-6)
    np.testing.assert_array_equal(fast.hand, world.hand.numpy())
    np.testing.assert_array_equal(fast.object, world.object.numpy())
    np.testing.assert_array_equal(fast.successes, successes.numpy())
    np.testing.assert_allclose(fast.squared_error, squared.numpy(), rtol=1e-5)
    np.testing.assert_array_equal(fast.greedy(), ref.greedy().numpy())


@pytest.mark.parametrize("adaptive,local_rule,normalize_w,previous", [
    (True, False, False, "neuron"), (False, False, False, "neuron"), (True, True, False, "neuron"),
    (True, False, True, "neuron"), (True, False, False, "step"), (True, False, False, "global")])
def test_unified_kernel_matches_torch_path(adaptive, local_rule, normalize_w, previous):
    config = UnifiedConfig(adaptive=adaptive, local_rule=local_rule, w_rate=1.0, normalize_w=normalize_w,
                           rates=AdaptiveRateConfig(previous_error=previous))
    world, ref, start, cells, stream, (squared, successes) = _reference_and_stream(UnifiedSigmaPi, config, 2, 2, 300, seed=3)
    fast = FastUnified(world.next_cell.numpy(), 2, config, rng=np.random.default_rng(0))
    _load(fast, start, cells)
    fast.advance(*stream)
    for name in ("W", "Q", "eta", "previous_delta"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name).numpy(), atol=1e-5, err_msg=name)
    if adaptive:  # Eq. 4.11 moved the rates away from their start
        assert np.any(fast.eta != config.q_rate)
    np.testing.assert_array_equal(fast.hand, world.hand.numpy())
    np.testing.assert_array_equal(fast.successes, successes.numpy())
    np.testing.assert_array_equal(fast.greedy(), ref.greedy().numpy())
    if normalize_w:  # Sec. 3.3.1: non-negative, every unit at length 1 (the per-unit scales folded back in)
        assert fast.W.min() >= 0.0
        np.testing.assert_allclose(np.sqrt(np.square(fast.W).sum(axis=(1, 2))), 1.0, atol=1e-9)


def test_fast_training_converges_and_is_seeded():
    world = BatchedReachingWorld(2, 1, generator=torch.Generator().manual_seed(0))
    results = []
    for _ in range(2):
        learner = FastUnified(world.next_cell.numpy(), 4, UnifiedConfig(), rng=np.random.default_rng(5))
        results.append(train_fast_until_converged(learner, world.correct_action.numpy(),
                                                  max_iterations=100_000, check_every=500))
    assert bool(results[0].converged.all()) and float(results[0].error_rate.max()) == 0.0
    assert torch.equal(results[0].iterations, results[1].iterations)
    cubic = FastCubic(world.next_cell.numpy(), 4, CubicConfig(), rng=np.random.default_rng(1))
    res = train_fast_until_converged(cubic, world.correct_action.numpy(), max_iterations=20_000, check_every=100)
    assert bool(res.converged.all())


def test_bad_input_raises_value_error():
    next_cell = BatchedReachingWorld(2, 1, generator=torch.Generator()).next_cell.numpy()
    with pytest.raises(ValueError):
        FastCubic(next_cell, 0, CubicConfig(), rng=np.random.default_rng(0))
    with pytest.raises(ValueError):
        FastCubic(next_cell, 1, CubicConfig(), rng=0)
    learner = FastCubic(next_cell, 2, CubicConfig(), rng=np.random.default_rng(0))
    with pytest.raises(ValueError):
        learner.advance(np.zeros((1, 5)), np.zeros((1, 5)), np.zeros((1, 5)))
    with pytest.raises(ValueError):
        learner.advance(np.zeros((2, 5)), np.full((2, 5), 9), np.zeros((2, 5)))
    with pytest.raises(ValueError):
        train_fast_until_converged(learner, np.zeros((3, 3)), max_iterations=10, check_every=5)
