"""`enact experiment docking`: the task run in-process under the evaluation protocol, from its CLI."""

from __future__ import annotations

import json

import typer
from typer.testing import CliRunner

from experiments import CommandGroups
from experiments.docking.cli import register
from tests.experiments.conftest import titles


def make_app() -> typer.Typer:
    app, experiment, dataset = typer.Typer(), typer.Typer(), typer.Typer()
    app.add_typer(experiment, name="experiment")
    app.add_typer(dataset, name="dataset")
    register(CommandGroups(experiment=experiment, dataset=dataset))
    return app


def run(tmp_path, *args: str) -> dict:
    result = CliRunner().invoke(make_app(), ["experiment", "docking", *args, "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output + repr(result.exception)
    scenario = "complex" if "complex" in args else "simple"
    return json.loads((tmp_path / f"docking-{scenario}.json").read_text())


def test_a_short_simple_run_learns_to_dock_where_the_untrained_network_does_not(tmp_path, figures):
    common = ["--scenario", "simple", "--seed", "1", "--test-trials", "30", "--probe-trials", "5",
              "--eval-every", "20", "--eval-episodes", "5"]
    trained = run(tmp_path / "trained", *common, "--train-trials", "60", "--no-stop-when-perfect")
    untrained = run(tmp_path / "untrained", *common, "--train-trials", "0")
    assert trained["test_starts"] == untrained["test_starts"]  # the same fixed test starts
    assert untrained["test_success_rate"] <= 0.5 < 0.8 <= trained["test_success_rate"]
    assert trained["train_trials"] == 60 and trained["train_rewards"] > 20
    assert [b["trial"] for b in trained["greedy_blocks"]] == [20, 40]  # the task's own evaluation blocks
    for name in ("receptive-fields", "trajectories", "learning"):
        png = tmp_path / "trained" / f"docking-simple-{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        # each title names the run (the last one drawn under this name: the untrained one)
        assert "docking-simple (preset enact, seed 1, 0 training trials)" in titles(figures[png.name])


def test_flags_reach_the_settings_and_the_protocol_and_bad_ones_are_refused(tmp_path):
    data = run(tmp_path, "--scenario", "complex", "--preset", "thesis", "--seed", "2", "--train-trials", "3",
               "--test-trials", "2", "--close-starts", "1.0", "--mirror", "--landmark-depth", "0.4",
               "--roi-width", "0.8", "--normalize-input", "--eval-every", "0", "--warmup-episodes", "4")
    assert (data["warmup_episodes"], data["warmup_views"]) == (4, 8)  # a simulated look: its start and one step
    s = data["settings"]
    assert (s["close_starts"], s["mirror"], s["landmark_depth"], s["roi_width"], s["normalize_input"]) == \
        (1.0, True, 0.4, 0.8, True)
    assert s["n_features"] == 36 and data["hyperparameters"]["mirror_actions"] == [0, 1, 3, 2]
    assert data["protocol"]["seed"] == 2 and data["train_trials"] == 3 and data["test_trials"] == 2
    assert data["preset"]["name"] == "thesis" and data["greedy_blocks"] == []
    for bad in (["--close-starts", "1.5"], ["--roi-width", "0.1"], ["--scenario", "medium"], ["--preset", "nope"],
                ["--lr-final", "2"]):
        refused = CliRunner().invoke(make_app(), ["experiment", "docking", *bad, "--out", str(tmp_path / "bad")])
        assert refused.exit_code != 0
    assert not (tmp_path / "bad").exists()


def test_test_seed_tests_on_a_held_out_start_set_the_same_for_every_learner_seed(tmp_path):
    common = ["--scenario", "complex", "--preset", "thesis", "--train-trials", "0", "--test-trials", "6",
              "--eval-every", "0"]
    result = CliRunner().invoke(make_app(), ["experiment", "docking", *common, "--out", str(tmp_path / "dev")])
    assert result.exit_code == 0, result.output
    dev = json.loads((tmp_path / "dev" / "docking-complex.json").read_text())
    heldout = []
    for seed in (0, 1):
        out = tmp_path / f"heldout-{seed}"
        result = CliRunner().invoke(make_app(), ["experiment", "docking", *common, "--seed", str(seed),
                                                 "--test-seed", "123456789", "--out", str(out)])
        assert result.exit_code == 0, result.output
        heldout.append(json.loads((out / "docking-complex-heldout123456789.json").read_text()))
    assert (dev["test_set"], dev["test_seed"]) == ("dev", None)
    assert all((h["test_set"], h["test_seed"]) == ("heldout", 123456789) for h in heldout)
    assert heldout[0]["test_starts"] == heldout[1]["test_starts"]  # the set does not depend on the learner
    assert not set(map(tuple, heldout[0]["test_starts"])) & set(map(tuple, dev["test_starts"]))


def test_a_robot_whose_landmark_is_blue_learns_with_target_color_set_to_blue(tmp_path):
    """The world paints the landmark blue (`--landmark-color`), the agent keeps blue (`--target-color`,
    JSON as in POST /tasks): a short simple run docks as a red one does. Without target_color the same
    robot's input is all zero (tests/sim/test_target_color.py, tests/services/tasks/test_docking.py)."""
    data = run(tmp_path, "--scenario", "simple", "--seed", "1", "--test-trials", "20", "--probe-trials", "5",
               "--eval-every", "0", "--train-trials", "40", "--no-stop-when-perfect",
               "--landmark-color", "[0.04, 0.04, 0.9]", "--target-color", '{"hue_min": 228, "hue_max": 252}')
    s = data["settings"]
    assert s["landmark_color"] == [0.04, 0.04, 0.9]
    assert s["target_color"] == {"hue_min": 228.0, "hue_max": 252.0, "saturation_min": 0.65, "saturation_max": 1.0,
                                 "value_min": 0.55, "value_max": 1.0}
    assert data["test_success_rate"] >= 0.8  # the untrained network: <= 0.5 (the first test above)
    for bad in (["--target-color", "blue"], ["--target-color", '{"hue_min": 400}'],
                ["--landmark-color", "[0, 0]"]):
        refused = CliRunner().invoke(make_app(), ["experiment", "docking", *bad, "--out", str(tmp_path / "bad")])
        assert refused.exit_code != 0, bad
    assert not (tmp_path / "bad").exists()


def test_failure_summary_sorts_end_poses_against_the_docking_region():
    from types import SimpleNamespace

    from experiments.docking.run import failure_summary

    world = SimpleNamespace(dock_near=0.35, dock_far=0.55)
    ends = [(-0.30, 0.06, -0.2),   # walked past the region, landmark centred from the left: heading against offset
            (-0.45, -0.08, 0.05),  # at the region's depth, right of the line, turned left: against
            (-0.45, 0.08, 0.02),   # at depth, left of the line and turned left: with the offset
            (-0.90, 0.00, 0.0)]    # short of the region, on the line
    summary = failure_summary([{"trial": k, "start": None, "end": e} for k, e in enumerate(ends)], world)
    assert summary == {"failures": 4, "ended_closer_than_region": 1, "ended_at_region_depth": 2,
                       "ended_short_of_region": 1, "heading_against_offset": 2, "heading_over_0.1_rad": 1}
    assert failure_summary([], world)["failures"] == 0
