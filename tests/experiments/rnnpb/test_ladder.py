"""`enact experiment categorize-ladder`: the thesis's rule to ours, rung by rung, over data sets."""

from __future__ import annotations

import json

import pytest

from experiments.rnnpb import categorization
from experiments.rnnpb.ladder import RUNGS, CategorizeLadderProtocol, run_ladder, run_protocols


def _run_json(protocol, offset: int) -> dict:
    """A run's JSON as `categorize` writes it: every rule's and baseline's error on 80 held-out trials."""
    methods = {mode: {rule: (offset + i + 4 * (mode == "open_loop")) / 80
                      for i, rule in enumerate(("pb_distance", "imagery", "imagery_weighted",
                                                "imagined_centroid_weighted", "imagined_centroid_mahalanobis"))}
               for mode in ("open_loop", "closed_loop")}
    return {"protocol": protocol.model_dump(mode="json"), "dataset_meta": {"seed": protocol.dataset_seed},
            "methods": methods, "trial_labels": ["x"] * 80, "mlp_error_rate": 0.0625, "svc_error_rate": 0.05,
            "mlp_prototypes_error_rate": 0.4, "svc_prototypes_error_rate": 0.05 + offset / 80,
            "ours_rule": "closed_loop/imagined_centroid_mahalanobis", "test_seed": protocol.test_seed}


def _write(protocol, data) -> None:
    protocol.out.mkdir(parents=True, exist_ok=True)
    (protocol.out / f"categorize-exp{protocol.exp}-heldout{protocol.test_seed}.json").write_text(json.dumps(data))


def test_each_data_set_is_tested_on_its_own_held_out_recording():
    protocols = run_protocols(CategorizeLadderProtocol(exp=2, test_seed=500, seeds=3, out="o", datasets="d"))
    assert [(p.dataset_seed, p.seed, p.test_seed) for p in protocols] == [(0, 0, 500), (1, 1, 501), (2, 2, 502)]
    assert [str(p.dataset) for p in protocols] == ["d/bricks-dataset.npz", "d/bricks-dataset-seed1.npz",
                                                   "d/bricks-dataset-seed2.npz"]
    assert [str(p.test_dataset) for p in protocols] == [f"d/bricks-dataset-seed{500 + s}.npz" for s in range(3)]
    assert {str(p.out) for p in protocols} == {"o/exp2-s0", "o/exp2-s1", "o/exp2-s2"}


def test_the_ladder_reuses_matching_runs_runs_the_others_and_tabulates_every_rung(tmp_path, monkeypatch):
    ladder = CategorizeLadderProtocol(exp=2, test_seed=500, seeds=3, out=tmp_path / "out", datasets=tmp_path,
                                      exp2_rule="imagined_centroid_mahalanobis")  # the last rung: no rung added
    protocols = run_protocols(ladder)
    _write(protocols[0], _run_json(protocols[0], 0))
    _write(protocols[1], _run_json(protocols[1], 1))
    stale = _run_json(protocols[2], 2)
    stale["protocol"]["max_epochs"] = 10  # another run in data set 2's folder
    _write(protocols[2], stale)
    ran = []

    def fake_run(protocol, echo):
        ran.append(protocol)
        return _run_json(protocol, 2)

    monkeypatch.setattr(categorization, "run", fake_run)
    summary = run_ladder(ladder, echo=lambda line: None)
    assert ran == [protocols[2]]
    rungs = [row for row in summary["rungs"] if row["rung"] is not None]
    assert [(row["mode"], row["rule"]) for row in rungs] == [(m, r) for m, r, _ in RUNGS[2]]
    assert rungs[0]["errors"] == [4, 5, 6]  # open-loop pb distance: offset + 0 + 4
    assert rungs[-1]["errors"] == [4, 5, 6] and rungs[-1]["mean_error_rate"] == pytest.approx(5 / 80)
    svc_prototypes = [row for row in summary["rungs"] if row.get("baseline") == "svc_prototypes_error_rate"][0]
    assert svc_prototypes["errors"] == [4, 5, 6]
    assert summary["test_seeds"] == [500, 501, 502] and summary["ours_rule"] == "closed_loop/imagined_centroid_mahalanobis"
    table = (tmp_path / "out" / "categorize-ladder-exp2-heldout500.md").read_text()
    assert "| 0 | the thesis's rule" in table and "| 4/80 | 5/80 | 6/80 | 6.25 % |" in table
    assert summary["commands"][1] == (f"enact experiment categorize --exp 2 --seed 1 --dataset-seed 1 --dataset "
                                      f"{tmp_path}/bricks-dataset-seed1.npz --test-seed 501 "
                                      "--exp2-rule imagined_centroid_mahalanobis")


def test_without_a_test_seed_the_ladder_tests_each_data_set_on_its_dev_recording(tmp_path, monkeypatch):
    ladder = CategorizeLadderProtocol(exp=2, seeds=2, out=tmp_path / "out", datasets=tmp_path, baselines=False,
                                      exp2_rule="imagined_centroid_mahalanobis")
    protocols = run_protocols(ladder)
    assert [(p.test_set, p.test_dataset_seed, p.baselines) for p in protocols] == [("dev", 1000, False),
                                                                                   ("dev", 1001, False)]
    ran = []

    def fake_run(protocol, echo):
        ran.append(protocol)
        data = _run_json(protocol, protocol.dataset_seed)
        for key in ("mlp_error_rate", "svc_error_rate", "mlp_prototypes_error_rate", "svc_prototypes_error_rate"):
            del data[key]  # --no-baselines
        return data

    monkeypatch.setattr(categorization, "run", fake_run)
    summary = run_ladder(ladder, echo=lambda line: None)
    assert ran == protocols and summary["test_set"] == "dev" and summary["test_seeds"] == [1000, 1001]
    assert all(row["rung"] is not None for row in summary["rungs"])  # no baseline rows
    assert summary["rungs"][0]["errors"] == [4, 5]
    assert (tmp_path / "out" / "categorize-ladder-exp2-dev.md").exists()
    assert summary["commands"][0].endswith("--dataset-seed 0 --dataset " f"{tmp_path}/bricks-dataset.npz --no-baselines "
                                           "--exp2-rule imagined_centroid_mahalanobis")


def test_an_exp2_rule_other_than_the_last_rung_is_ours_and_every_candidate_gets_a_row(tmp_path, monkeypatch):
    from experiments.rnnpb.rules import EXP2_CANDIDATES

    ladder = CategorizeLadderProtocol(exp=2, test_seed=700, seeds=2, out=tmp_path / "out", datasets=tmp_path,
                                      exp2_rule="imagined_centroid_gaussian")
    protocols = run_protocols(ladder)
    assert all(p.exp2_rule == "imagined_centroid_gaussian" for p in protocols)

    def fake_run(protocol, echo):
        data = _run_json(protocol, protocol.dataset_seed)
        for i, rule in enumerate(EXP2_CANDIDATES):  # C0 keeps its error; C1.. get 10 + i + s of 80
            if rule != "imagined_centroid_mahalanobis":
                data["methods"]["closed_loop"][rule] = (10 + i + protocol.dataset_seed) / 80
        data["ours_rule"] = f"closed_loop/{protocol.exp2_rule}"
        return data

    monkeypatch.setattr(categorization, "run", fake_run)
    summary = run_ladder(ladder, echo=lambda line: None)
    rungs = [row for row in summary["rungs"] if row["rung"] is not None]
    assert len(rungs) == len(RUNGS[2]) + 1 and rungs[-1]["rule"] == "imagined_centroid_gaussian"
    assert rungs[-1]["errors"] == [12, 13] and summary["ours_rule"] == "closed_loop/imagined_centroid_gaussian"
    candidates = {row["candidate"]: row["errors"] for row in summary["rungs"] if "candidate" in row}
    assert list(candidates) == list(EXP2_CANDIDATES)
    assert candidates["imagined_centroid_mahalanobis"] == [4, 5] and candidates["imagined_observed_mahalanobis"] == [14, 15]
    assert summary["commands"][1].endswith("--test-seed 701 --exp2-rule imagined_centroid_gaussian")
    assert "| candidate | candidate C2:" in summary["table"]
