"""`enact experiment docking-aliasing`: a finished run's failures beside their on-line twins."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments.docking.aliasing import AliasingProtocol, run_aliasing, step_action, twin_pose
from services.tasks.docking.settings import DockingSettings
from sim.docking import DockingEnv


def test_the_twin_is_on_the_line_and_shows_the_front_sign_at_the_same_column():
    env = DockingEnv(scenario="complex")
    try:
        env.reset(seed=0)
        for end in ((-0.48, 0.10, -0.22), (-0.55, -0.12, 0.25), (-0.40, 0.06, 0.05)):
            twin = twin_pose(*end)
            assert twin[0] == end[0] and twin[1] == 0.0
            columns = []
            for pose in (end, twin):
                env._set_pose(*pose)
                columns.append(env._project(env.landmark_points())[2, 1])  # the front sign's tip
            assert columns[0] == pytest.approx(columns[1], abs=1.0)  # a fifth of an input column (the camera sits ahead of the torso)
            env._set_pose(end[0], 0.0, end[2])  # the same heading on the line puts it elsewhere
            assert abs(env._project(env.landmark_points())[2, 1] - columns[0]) > 2
    finally:
        env.close()


@pytest.mark.parametrize("yaw", [0.0, 0.3, -2.0, 3.1])
def test_each_step_is_read_back_as_the_action_that_made_it(yaw):
    """The env's own steps, from headings near 0 and across +-pi, with its step noise."""
    env = DockingEnv(scenario="complex", turn_actions=True)
    try:
        env.reset(seed=1)
        for action, name in enumerate(("forward", "backward", "left", "right", "turn_left", "turn_right")):
            for k in range(5):
                env._set_pose(-1.2, 0.1 * k - 0.2, yaw)
                before = env._pose
                *_, info = env.step(action)
                assert step_action(before, info["pose"], env.forward_step, env.side_step) == name or name.startswith("turn")
                assert step_action(before, info["pose"], env.forward_step, env.side_step).startswith("turn") == name.startswith("turn")
    finally:
        env.close()


def _fake_run(tmp_path, failures, checks=True):
    """A finished run's files: its JSON and the checks of a small random network."""
    from agent.docking import DockingAgent, DockingConfig

    settings = DockingSettings(scenario="complex", turn_actions=True, n_features=8)
    agent = DockingAgent(settings.part(DockingConfig), 0, n_inputs=320, n_actions=6)
    tag = "docking-complex-turns"
    result = {"experiment": "docking", "tag": tag, "settings": settings.model_dump(mode="json"),
              "selected_trial": 200, "test_set": "dev", "test_seed": None, "seed": 0, "test_trials": 2,
              "test_successes": 0,
              "test_failures": [{"trial": k, "start": [-2.0, 0.0, 0.0], "end": list(end)} for k, end in enumerate(failures)]}
    (tmp_path / f"{tag}.json").write_text(json.dumps(result))
    if checks:
        np.savez(tmp_path / f"{tag}-checks.npz", trial=np.array([100, 200]), success_rate=np.array([0.5, 0.6]),
                 n=np.array([10, 10]), W0=agent.W * 0, Q0=agent.Q * 0, W1=agent.W.astype(np.float32),
                 Q1=agent.Q.astype(np.float32))
    return agent


def test_a_failure_on_the_line_is_its_own_twin_and_one_off_the_line_is_not(tmp_path, capsys):
    _fake_run(tmp_path, [(-0.45, 0.0, 0.0), (-0.48, 0.10, -0.2)])
    report = run_aliasing(AliasingProtocol(run=tmp_path, probe_trials=2))
    lines = capsys.readouterr().err.splitlines()  # progress: 2 twins + 2 x 2 probe episodes + 2 replayed
    assert lines[-2].startswith("docking-aliasing docking-complex-turns: twins, aliased probe, test replay: 8/8 episodes")
    assert lines[-1] == f"  wrote {tmp_path / 'docking-complex-turns-aliasing.json'}"
    same, off = report["twins"]
    assert same["twin"] == same["end"] and same["cosine"] == pytest.approx(1.0) and same["same_winner"]
    assert same["greedy_action"] == same["twin_greedy_action"]
    assert 0.3 < off["cosine"] < 0.98 and 0.3 < off["cosine_fine"] < 0.98  # the parallax shows at both sizes
    assert report["summary"]["failures"] == 2 and report["summary"]["same_winner"] >= 1
    assert report["aliased_probe"]["trials"] == 2 and report["selected_trial"] == 200
    replay = report["test_replay"]
    assert replay["failed"]["episodes"] + replay["docked"]["episodes"] == 2 == replay["failed"]["episodes"] \
        + replay["replayed_successes"]
    assert sum(replay["failed"]["action_shares"].values()) == pytest.approx(1.0)
    assert [len(t["poses"]) - 1 for t in replay["failed_traces"]] == [len(t["actions"]) for t in replay["failed_traces"]]
    assert len(replay["failed_traces"]) == replay["failed"]["episodes"]
    assert json.loads((tmp_path / "docking-complex-turns-aliasing.json").read_text()) == report


def test_a_run_without_checks_or_without_a_json_is_refused_by_name(tmp_path):
    _fake_run(tmp_path, [(-0.45, 0.05, -0.1)], checks=False)
    with pytest.raises(ValueError, match="select-best"):
        run_aliasing(AliasingProtocol(run=tmp_path, probe_trials=0))
    with pytest.raises(ValueError, match="0 docking run JSON"):
        (tmp_path / "empty").mkdir()
        run_aliasing(AliasingProtocol(run=tmp_path / "empty", probe_trials=0))
