"""Rate decay and best-check selection for the complex docking scenario (beyond the thesis)."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.docking.run import DockingProtocol, run_docking
from services.tasks.docking.settings import DockingSettings
from experiments.docking.selection import BestPolicy, success_se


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
    assert selector.restore(agent) == {"trial": 1200, "success_rate": 0.8, "n": 100}
    assert np.all(agent.W == 1200) and np.all(agent.Q == -1200)
    assert BestPolicy(10, 10, 20).restore(agent) is None
    with pytest.raises(ValueError):
        BestPolicy(0, 10, 20)
    with pytest.raises(ValueError):
        BestPolicy(10, 10, 20, tolerance_se=-1.0)


def test_success_se_is_the_binomial_one_and_nonzero_for_a_perfect_check():
    assert success_se(0.5, 100) == pytest.approx(0.05, rel=1e-3)
    assert success_se(1.0, 100) == pytest.approx(np.sqrt((102 / 104) * (2 / 104) / 100))
    assert success_se(1.0, 100) > 0


def test_tolerance_picks_the_latest_check_within_that_many_standard_errors_of_the_best():
    rates = [(1000, 0.95), (1100, 1.00), (1200, 0.99), (1300, 0.97), (1400, 0.99), (1500, 0.96)]

    def chosen(tolerance_se):
        selector = BestPolicy(100, 1000, 1500, tolerance_se)
        for trial, rate in rates:
            selector.offer(trial, rate, np.full((1, 1), trial), np.zeros((1, 1)), n=100)
        assert selector.best["trial"] == 1100
        return selector.checks[selector.chosen_index()]["trial"]

    # one SE of a perfect check on 100 starts is ~0.014: 0.99 is inside it, 0.97 and 0.96 are not
    assert chosen(0.0) == 1100
    assert chosen(1.0) == 1400
    assert chosen(4.5) == 1500  # 4.5 SE ~ 0.062: 0.97 and 0.96 are inside, the last check wins


def test_saved_checks_hold_every_checks_weights(tmp_path):
    selector = BestPolicy(1, 1, 2)
    selector.offer(1, 0.5, np.ones((2, 3)), np.zeros((4, 2)), n=10)
    selector.offer(2, 0.7, 2 * np.ones((2, 3)), np.ones((4, 2)), n=10)
    selector.save(tmp_path / "checks.npz")
    with np.load(tmp_path / "checks.npz") as saved:
        assert saved["trial"].tolist() == [1, 2] and saved["success_rate"].tolist() == [0.5, 0.7]
        assert np.all(saved["W1"] == 2) and np.all(saved["Q0"] == 0) and saved["W0"].dtype == np.float32


def test_complex_run_checks_from_full_size_and_tests_the_selected_weights(tmp_path):
    settings = DockingSettings(scenario="complex", normalize_input=True, curriculum_trials=6, eval_every=0)
    protocol = DockingProtocol(seed=1, train_trials=12, test_trials=2, select_best=2, select_every=3, out=tmp_path)
    result = run_docking(settings, protocol, preset={"name": "test"})
    checks = result["validation"]
    assert [c["trial"] for c in checks] == [6, 9, 12]  # full size after 6 of 12 trials
    with np.load(tmp_path / "docking-complex-checks.npz") as saved:  # each check's value scale is its Q's
        assert [c["value_scale"] for c in checks] == pytest.approx([saved[f"Q{k}"].max(0).mean() for k in range(3)],
                                                                   rel=1e-6)
    assert all(c["train_beta_a"] == settings.beta_a_train for c in checks)
    assert result["test_failure_summary"]["failures"] == len(result["test_failures"])
    assert result["validation_trials"] == 6
    failures = result["test_failures"]
    assert len(failures) == 2 - result["test_successes"]
    assert all(len(f["start"]) == 3 and len(f["end"]) == 3 for f in failures)
    best = max(c["success_rate"] for c in checks)
    assert result["selected_trial"] == max(c["trial"] for c in checks if c["success_rate"] == best)
    assert result["best_check_trial"] == result["selected_trial"]
    assert (tmp_path / "docking-complex-checks.npz").exists()
    with pytest.raises(ValueError, match="select_tolerance"):
        DockingProtocol(select_tolerance=-1.0)
