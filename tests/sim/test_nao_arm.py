import numpy as np
import pytest

from sim.nao_arm import NaoArmGrid, NaoReachingEnv, execute_policy
from sim.reaching import GridGeometry


@pytest.fixture(scope="module")
def arm():
    grid = NaoArmGrid(3)
    yield grid
    grid.close()


def test_every_cell_reachable_and_fk_matches(arm):
    assert arm.reachable.all()
    for cell in range(9):
        assert arm.place_hand(cell) == cell
        assert np.linalg.norm(arm.hand_position() - arm.centre_of(cell)) < arm.tolerance


def test_change_position_is_a_relative_cartesian_move(arm):
    arm.place_hand(0)  # top-left
    before = arm.hand_position()
    assert arm.change_position(1, 2) == 5  # one row down, two columns right
    moved = arm.hand_position() - before
    assert np.allclose(moved, [0.0, -2 * arm.cell, -arm.cell], atol=arm.tolerance)
    assert arm.change_position(-2, 0) == -1  # above the grid: left


def test_correct_policy_reaches_every_pair():
    record = execute_policy(GridGeometry(2, 2).correct_action(), 2)
    assert record["pairs"] == 16 and record["success_rate"] == 1.0
    wrong = np.zeros((4, 4), dtype=np.int64)  # always the move (-1, -1)
    assert execute_policy(wrong, 2)["success_rate"] < 0.2
    with pytest.raises(ValueError):
        execute_policy(np.zeros((3, 3)), 2)


def test_nao_env_rewards():
    env = NaoReachingEnv(size=2)
    try:
        geo = env.geometry
        obs, _ = env.reset(seed=0, options={"hand_cell": 0, "object_cell": 3})
        assert obs.tolist() == [0, 0, 1, 1]
        obs, reward, terminated, _, info = env.step(int(geo.action_of(0, 1)))
        assert (reward, terminated, info["outcome"], obs.tolist()) == (0.0, False, "moved", [0, 1, 1, 1])
        _, reward, terminated, _, _ = env.step(int(geo.action_of(1, 0)))
        assert reward == 1.0 and terminated
        env.reset(options={"hand_cell": 0, "object_cell": 3})
        _, reward, terminated, _, info = env.step(int(geo.action_of(0, -1)))
        assert reward == pytest.approx(-0.1) and terminated and info["outcome"] == "left"
        with pytest.raises(ValueError):
            env.step(99)
    finally:
        env.close()


def test_bad_arguments():
    with pytest.raises(ValueError):
        NaoArmGrid(3, span=1.0)
    with pytest.raises(ValueError):
        NaoArmGrid(1)
