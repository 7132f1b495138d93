"""GatedCurriculum (services/tasks/docking.py): the start region grows only on recent success."""

from __future__ import annotations

import pytest

from services.tasks.docking import GatedCurriculum


def test_grows_only_after_a_window_of_success_and_judges_each_size_afresh():
    gate = GatedCurriculum(threshold=0.75, window=4, step=0.25)
    assert gate.difficulty == 0.0
    for success in (True, True, False, True):  # 3 of 4 = 0.75: enough
        gate.record(success)
    assert gate.difficulty == 0.25
    for success in (True, True, True):  # window not full at the new size yet
        gate.record(success)
    assert gate.difficulty == 0.25
    gate.record(False)  # 3 of 4 again
    assert gate.difficulty == 0.5
    for _ in range(12):
        gate.record(False)
    assert gate.difficulty == 0.5  # failures never grow it
    for _ in range(40):
        gate.record(True)
    assert gate.difficulty == 1.0  # capped


def test_sliding_window_and_linear_floor():
    gate = GatedCurriculum(threshold=1.0, window=3, step=0.5, floor_trials=10)
    gate.record(False)
    for _ in range(2):
        gate.record(True)
    assert gate.gated == 0.0  # F T T: not all three
    gate.record(True)  # T T T in the last three
    assert gate.gated == 0.5
    stalled = GatedCurriculum(threshold=1.0, window=3, step=0.5, floor_trials=10)
    for _ in range(5):
        stalled.record(False)
    assert stalled.difficulty == pytest.approx(0.5)  # the floor: 5 of 10 trials
    for _ in range(20):
        stalled.record(False)
    assert stalled.difficulty == 1.0


@pytest.mark.parametrize("kwargs", [dict(threshold=0.0), dict(threshold=1.5), dict(window=0),
                                    dict(step=0.0), dict(step=2.0), dict(floor_trials=-1)])
def test_bad_settings_raise(kwargs):
    with pytest.raises(ValueError):
        GatedCurriculum(**kwargs)
