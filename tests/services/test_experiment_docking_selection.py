"""Rate decay and best-check selection for the complex docking scenario (beyond the thesis)."""

from __future__ import annotations

import numpy as np
import pytest

from services.experiments.docking import DockingRun, run_docking
from services.experiments.docking_selection import BestPolicy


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
    failures = result["test_failures"]
    assert len(failures) == 2 - result["test_successes"]
    assert all(len(f["start"]) == 3 and len(f["end"]) == 3 for f in failures)
    best = max(c["success_rate"] for c in checks)
    assert result["selected_trial"] == max(c["trial"] for c in checks if c["success_rate"] == best)
    config = result["config"]  # the decay runs from full size to the last training trial
    assert (config["lr_final"], config["lr_decay_start"], config["lr_decay_trials"]) == (0.0, 6, 5)
    with pytest.raises(ValueError, match="lr_final"):
        DockingRun(scenario="complex", lr_final=2.0)
