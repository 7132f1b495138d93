"""Rate decay and best-check selection for the complex docking scenario (beyond the thesis)."""

from __future__ import annotations

import numpy as np
import pytest

from services.experiments.docking import DockingRun, run_docking
from services.experiments.docking_selection import BestPolicy, rate_factor


def test_rate_factor_is_constant_until_full_size_then_linear_to_the_final_fraction():
    factors = [rate_factor(t, 2000, 1000, 0.1) for t in range(2000)]
    assert factors[:1001] == [1.0] * 1001
    assert factors[-1] == pytest.approx(0.1)
    assert factors[1500] == pytest.approx(1.0 - 0.9 * 500 / 999)
    assert all(a >= b for a, b in zip(factors, factors[1:]))
    assert rate_factor(1999, 2000, 1000, 1.0) == 1.0  # the thesis's constant rates
    with pytest.raises(ValueError, match="lr_final"):
        rate_factor(0, 10, 0, 1.5)


def test_best_policy_keeps_a_copy_of_the_best_weights_and_prefers_the_later_of_ties():
    selector = BestPolicy(every=100, first_check=1000, last_trial=2050)
    assert [t for t in range(1, 2051) if selector.due(t)] == list(range(1000, 2001, 100)) + [2050]
    W, Q = np.zeros((2, 3)), np.zeros((4, 2))
    for trial, rate in [(1000, 0.5), (1100, 0.8), (1200, 0.8), (1300, 0.3)]:
        W[:], Q[:] = trial, -trial
        selector.offer(trial, rate, W, Q)
    W[:] = 7.0  # the live weights move on; the kept copy must not

    class Agent:
        pass

    agent = Agent()
    assert selector.restore(agent) == {"trial": 1200, "success_rate": 0.8}
    assert np.all(agent.W == 1200) and np.all(agent.Q == -1200)
    assert BestPolicy(10, 10, 20).restore(agent) is None
    with pytest.raises(ValueError):
        BestPolicy(0, 10, 20)


def test_complex_run_checks_from_full_size_and_tests_the_selected_weights(tmp_path):
    run = DockingRun(scenario="complex", seed=1, train_trials=12, test_trials=2, normalize_input=True,
                     select_best=2, select_every=3, lr_final=0.0, out=tmp_path)
    result = run_docking(run)
    checks = result["validation"]
    assert [c["trial"] for c in checks] == [6, 9, 12]  # full size after 6 of 12 trials
    assert result["validation_trials"] == 6
    best = max(c["success_rate"] for c in checks)
    assert result["selected_trial"] == max(c["trial"] for c in checks if c["success_rate"] == best)
    assert result["config"]["lr_q"] == 0.1  # the recorded config is the base one, not the decayed end
    with pytest.raises(ValueError, match="lr_final"):
        DockingRun(scenario="complex", lr_final=2.0)
