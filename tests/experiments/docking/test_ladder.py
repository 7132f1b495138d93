"""`enact experiment docking-ladder`: from the thesis preset to the enact preset, one deviation a rung."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from experiments.docking.ladder import LadderProtocol, load_ladder, run_protocol, rungs
from experiments.docking.run import DockingProtocol, tag
from services.settings_models import resolve
from services.tasks import get_kind
from services.tasks.docking.settings import DockingSettings
from services.tasks.presets import preset_entry
from tests.experiments.docking.test_run import make_app


@pytest.mark.parametrize("scenario", ["simple", "complex"])
def test_the_ladder_climbs_from_the_thesis_preset_to_the_enact_preset_one_group_at_a_time(scenario):
    kind = get_kind("docking")
    steps = rungs(scenario, 11)
    fixed = {"scenario": scenario, "test_seed": 11}
    thesis, enact = (preset_entry(kind, name, fixed) for name in ("thesis", "enact"))
    assert steps[0].settings == resolve(DockingSettings, thesis["settings"], fixed) and steps[0].added == {}
    assert steps[-1].settings == resolve(DockingSettings, enact["settings"], fixed)
    last = resolve(DockingProtocol, steps[-1].protocol)
    assert last.trials(scenario) == resolve(DockingProtocol, enact["protocol"]).trials(scenario)
    assert last.model_dump(exclude={"train_trials"}) == resolve(DockingProtocol, enact["protocol"]).model_dump(exclude={"train_trials"})
    for before, after in zip(steps, steps[1:]):
        changed = {k for k, v in after.settings.model_dump().items() if before.settings.model_dump()[k] != v}
        changed |= {k for k, v in after.protocol.items() if before.protocol.get(k) != v}
        assert changed and changed <= set(after.added), after.index  # only the rung's keys move, and some do
        values = {**after.settings.model_dump(), **after.protocol}
        assert all(values[k] == v for k, v in after.added.items())


def test_a_ladder_that_misses_or_repeats_a_deviation_is_refused():
    ladder = load_ladder()
    missing = {**ladder, "complex": ladder["complex"][:-1]}
    with pytest.raises(ValueError, match="lr_decay_start"):
        rungs("complex", None, missing)
    repeated = {**ladder, "simple": [*ladder["simple"], ["mirror"]]}
    with pytest.raises(ValueError, match="exactly once"):
        rungs("simple", None, repeated)


def _fake_run(settings, protocol, successes: int) -> None:
    """A run's JSON as `run_docking` writes it, for a rung this test does not train."""
    out = protocol.out
    out.mkdir(parents=True)
    train, test = protocol.trials(settings.scenario)
    (out / f"{tag(settings)}.json").write_text(json.dumps({
        "settings": settings.model_dump(mode="json"), "protocol": protocol.model_dump(mode="json"),
        "test_successes": successes, "test_trials": test, "train_trials": train}))


def test_the_ladder_runs_what_is_missing_reuses_what_matches_and_reruns_what_does_not(tmp_path):
    ladder = LadderProtocol(scenario="simple", test_seed=7, seeds=1, train_trials=2, test_trials=2, out=tmp_path)
    steps = rungs("simple", 7)
    for rung in steps[2:]:  # rungs 0 and 1 really run
        _fake_run(rung.settings, run_protocol(rung, 0, ladder), successes=rung.index % 3)
    stale = run_protocol(steps[3], 0, ladder)
    record = stale.out / f"{tag(steps[3].settings)}.json"
    data = json.loads(record.read_text())
    data["settings"]["beta_a_test"] = 2.0  # another run in rung 3's folder
    record.write_text(json.dumps(data))

    args = ["experiment", "docking-ladder", "--scenario", "simple", "--seeds", "1", "--test-seed", "7",
            "--train-trials", "2", "--test-trials", "2", "--out", str(tmp_path)]
    result = CliRunner().invoke(make_app(), args)
    assert result.exit_code == 0, result.output + repr(result.exception)
    reused = {line.split()[1] for line in result.output.splitlines() if "reused" in line}
    assert reused == {str(k) for k in range(2, 9)} - {"3"}
    summary = json.loads((tmp_path / "docking-ladder-simple-heldout7.json").read_text())
    assert [row["rung"] for row in summary["rungs"]] == list(range(9))
    assert [row["successes"] for row in summary["rungs"]][4:] == [[k % 3] for k in range(4, 9)]
    assert summary["test_set"] == "heldout" and summary["test_seed"] == 7
    real = json.loads((tmp_path / "simple-r1-s0" / "docking-simple-heldout7.json").read_text())
    assert real["settings"]["normalize_input"] is True and real["test_set"] == "heldout"
    assert real["train_trials"] <= 2 and real["test_trials"] == 2
    assert summary["rungs"][1]["successes"] == [real["test_successes"]]
    rerun = json.loads(record.read_text())
    assert rerun["settings"]["beta_a_test"] == 1000.0 and "test_starts" in rerun  # run again, for real
    assert "| 6 | `train_trials` 2000, `stop_when_perfect` false |" in summary["table"]
    assert summary["rungs"][8]["command"] == (
        "enact experiment docking --scenario simple --preset thesis --seed S --test-seed 7 --normalize-input "
        "--beta-a-train 10.0 --beta-a-test 1000.0 --w-init-spread 0.1 --mirror --train-trials 2 "
        "--no-stop-when-perfect --lr-final 0.1 --lr-decay-start 0 --lr-decay-trials 1999 --select-best 200 "
        "--select-every 50 --test-trials 2")


def test_the_ladder_needs_a_held_out_seed():
    result = CliRunner().invoke(make_app(), ["experiment", "docking-ladder", "--scenario", "simple"])
    assert result.exit_code != 0 and "test_seed" in result.output


def test_a_run_recorded_before_a_structured_setting_existed_is_reused_at_its_default(tmp_path):
    """target_color (a nested model) and landmark_color (a tuple) came after runs were recorded: a
    JSON without them matches while they hold their defaults, and not once one differs."""
    from experiments.docking.ladder import recorded_run

    ladder = LadderProtocol(scenario="simple", test_seed=7, seeds=1, train_trials=2, test_trials=2, out=tmp_path)
    rung = rungs("simple", 7)[2]
    protocol = run_protocol(rung, 0, ladder)
    _fake_run(rung.settings, protocol, successes=1)
    record = protocol.out / f"{tag(rung.settings)}.json"
    data = json.loads(record.read_text())
    for key in ("target_color", "landmark_color"):
        del data["settings"][key]  # as recorded before these settings existed
    record.write_text(json.dumps(data))
    assert recorded_run(rung.settings, protocol) is not None
    blue = rung.settings.model_copy(update={"landmark_color": (0.04, 0.04, 0.9)})
    assert recorded_run(blue, protocol) is None
