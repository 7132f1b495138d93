"""A few-trial brick recording, the three categorization experiments in miniature, the task kind,
and POST /classify through the running stack."""

from __future__ import annotations

import json

import numpy as np
import pytest

from services.settings_models import resolve

from tests.conftest import wait_until


FAST_TRIAL = {"move_seconds": 0.25, "pause_seconds": 0.25, "settle_seconds": 0.2}  # shortened to save time


def fast_record_dataset():
    """record_dataset with the movements and pauses of a trial shortened to 0.25 s."""
    from dataclasses import replace
    from functools import partial

    from experiments.rnnpb.dataset import record_dataset
    from sim.bricks import TrialConfig

    return partial(record_dataset, config=replace(TrialConfig(), **FAST_TRIAL))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One trial per brick (8 short trials, `enact dataset bricks` with a fast trial) for training and
    another recording (seed 1000, the dev recording of seed 0) to classify, then Exp. 1, 2 and 3 with
    a short training."""
    from experiments.rnnpb import categorization as exp
    from experiments.rnnpb.settings import BricksDatasetProtocol, CategorizeProtocol

    root = tmp_path_factory.mktemp("categorize")
    dataset = root / "bricks.npz"
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(exp, "record_dataset", fast_record_dataset())
        exp.record_bricks(BricksDatasetProtocol(trials_per_category=1, seed=0, out=dataset))
        exp.record_bricks(BricksDatasetProtocol(trials_per_category=1, seed=1000,
                                                out=root / "bricks-dataset-seed1000.npz"))
    out = root / "results"
    protocols = {k: CategorizeProtocol(exp=k, dataset=dataset, seed=0, max_epochs=150, out=out, noise_repeats=1,
                                       save_classifier=out / "slim" / "brick.safetensors" if k == 1 else None)
                 for k in (1, 2, 3)}
    results = {k: exp.run(p, echo=lambda *_: None) for k, p in protocols.items()}
    return dataset, out, results, protocols


def test_dataset_file_holds_the_documented_arrays(recorded):
    from experiments.rnnpb.dataset import load_dataset
    from sim.brick_vision import scale_hu
    from sim.bricks import scale_torque

    dataset, _, _, _ = recorded
    data = load_dataset(dataset)
    assert data["series"].shape == (8, 14, 2)
    assert sorted(data["labels"]) == sorted(f"{w}-{s}" for w in ("light", "heavy")
                                            for s in ("circle", "star", "rectangle", "triangle"))
    assert data["hu1"].shape == (8, 14) and data["torque"].shape == (8, 14)
    # the series are the raw Hu moments and torques through the fixed maps of docs/bricks.md
    np.testing.assert_allclose(data["series"][:, :, 0], scale_hu(data["hu1"]), atol=1e-6)
    np.testing.assert_allclose(data["series"][:, :, 1], scale_torque(data["torque"]), atol=1e-6)
    assert data["meta"]["seed"] == 0 and data["meta"]["physics_steps"] > 8 * 14 * 100
    assert data["meta"]["trial_config"]["move_seconds"] == 0.25
    assert data["meta"]["protocol"] == {"trials_per_category": 1, "seed": 0, "out": str(dataset)}
    assert data["trial_seeds"].tolist() == list(range(8))  # seed * 1_000_000 + i


def test_load_dataset_refuses_other_files(tmp_path):
    from experiments.rnnpb.dataset import load_dataset

    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(ValueError):
        load_dataset(other)
    with pytest.raises(ValueError):
        load_dataset(tmp_path / "missing.npz")


def _misclassified(predicted, true):
    return [{"trial": i, "true": t, "predicted": p} for i, (p, t) in enumerate(zip(predicted, true)) if p != t]


def test_experiments_write_json_and_figures(recorded):
    from sklearn.svm import SVC

    from experiments.rnnpb.rules import EXP2_CANDIDATES

    from agent.categorization import classify_nearest

    _, out, results, protocols = recorded
    one = json.loads((out / "categorize-exp1.json").read_text())
    for key in ("error_rate", "mlp_error_rate", "svc_error_rate", "denoise_accuracy", "imagery_mse"):
        assert key in one
    for k in (1, 2, 3):
        assert json.loads((out / f"categorize-exp{k}.json").read_text())["protocol"] == \
            protocols[k].model_dump(mode="json")
    assert one["n_trials"] == 8 and len(one["prototype_pbs"]) == 8
    # Exp. 1's thesis rule, trial by trial: the nearest stored prototype PB labels each recognised PB
    references = {k: np.array(v) for k, v in one["prototype_pbs"].items()}
    assert one["predicted"] == classify_nearest(np.array(one["trial_pbs"]), references)
    assert one["misclassified"] == _misclassified(one["predicted"], one["trial_labels"])
    assert one["error_rate"] == len(one["misclassified"]) / 8
    # out of sample: the trials classified are the dev recording's, every fit the training recording's
    assert (one["test_set"], one["test_seed"]) == ("dev", None)
    assert one["test_dataset_meta"]["seed"] == 1000 and one["dataset_meta"]["seed"] == 0
    assert set(one["in_sample_methods"]) == {"open_loop", "closed_loop"}
    assert {"mlp_params", "svc_params", "mlp_prototypes_error_rate", "svc_prototypes_error_rate"} <= set(one)
    two = json.loads((out / "categorize-exp2.json").read_text())
    assert two["trained"] == ["light-circle", "heavy-triangle"]
    # Exp. 2: the centroids are the mean recognised PBs of each category's *training* trials, and the
    # nearest labels each test trial
    fit_pbs, fit_true = np.array(two["train_trial_pbs"]), np.array(two["train_trial_labels"])
    for label, centre in two["centroids"].items():
        np.testing.assert_allclose(centre, fit_pbs[fit_true == label].mean(axis=0))
    pbs = np.array(two["trial_pbs"])
    assert not np.allclose(pbs, fit_pbs)  # another recording's trials
    assert two["predicted"] == classify_nearest(pbs, {k: np.array(v) for k, v in two["centroids"].items()})
    assert two["misclassified"] == _misclassified(two["predicted"], two["trial_labels"])
    assert two["error_rate"] == len(two["misclassified"]) / 8
    rules = {"pb_distance", "imagery", "imagery_weighted"}
    exp2_extra = {"imagined_centroid_weighted"} | set(EXP2_CANDIDATES)  # the candidates C0-C4 too
    for result, extra, ours in ((one, {"imagery_mahalanobis"}, "imagery_weighted"),
                                (two, exp2_extra, "imagined_observed_mahalanobis")):
        # both recognition modes x every distance; the headline entries agree
        assert set(result["methods"]) == {"open_loop", "closed_loop"}
        assert all(set(r) == rules | extra for r in result["methods"].values())
        assert result["methods"]["open_loop"]["pb_distance"] == result["error_rate"]
        assert result["methods"]["closed_loop"]["imagery"] == result["closed_loop_imagery_error_rate"]
        assert result["methods"]["closed_loop"][ours] == result["ours_error_rate"]
        assert len(result["closed_loop_trial_pbs"]) == 8
    assert two["ours_rule"] == "closed_loop/imagined_observed_mahalanobis"  # the default (chosen on dev)
    assert set(two["imagery_precision_shrinkage"]) == {"open_loop", "closed_loop"}
    three = json.loads((out / "categorize-exp3.json").read_text())
    assert set(three["conditions"]) == {"vision", "both"} and three["repeats"] == 1
    for level in three["conditions"]["both"]:  # a linear SVM's training accuracy on that level's PBs
        assert len(level["pbs"]) == 2 * 1  # two trained prototypes, `noise_repeats` series each
        y = [three["trained"].index(name) for name in level["labels"]]
        assert level["linear_separability"] == SVC(kernel="linear", C=1e6).fit(level["pbs"], y).score(level["pbs"], y)
    for name in ("exp1-pb-space", "exp1-retrieval", "exp1-recognition", "prototypes", "exp2-pb-space",
                 "exp2-generation", "exp3-noise-vision", "exp3-noise-both", "exp1-pb-space-closed-loop",
                 "exp2-pb-space-closed-loop"):
        png = out / f"categorize-{name}.png"
        assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert (out / "categorize-classifier.safetensors").exists()


def test_exp2_rule_names_ours_and_the_candidates_are_fitted_on_the_training_recording(recorded, tmp_path):
    """--exp2-rule picks which candidate is ours; C4 (imagined + observed series, standardised, pooled
    Ledoit-Wolf) labels the dev trials as fit_gaussian_categories on the training trials does."""
    from agent.rnnpb.imagery import classify_gaussian, fit_gaussian_categories, imagined_series_features
    from experiments.rnnpb import categorization as exp
    from experiments.rnnpb.dataset import load_dataset
    from agent.rnnpb import RNNPB, RNNPBConfig
    from agent.categorization import BRICK_RNNPB_SETTINGS
    from safetensors.numpy import load_file

    dataset, _, _, protocols = recorded
    protocol = protocols[2].model_copy(update={"out": tmp_path, "baselines": False})
    assert protocol.exp2_rule == "imagined_observed_mahalanobis"  # the default
    result = exp.run(protocol, echo=lambda *_: None)
    assert result["ours_rule"] == "closed_loop/imagined_observed_mahalanobis"
    assert result["ours_error_rate"] == result["methods"]["closed_loop"]["imagined_observed_mahalanobis"]
    assert "svc_error_rate" not in result and result["protocol"]["baselines"] is False
    # by hand, from the saved network and the two recordings
    train, test = load_dataset(dataset), load_dataset(protocol.test_dataset)
    net = RNNPB(RNNPBConfig(convergence_mse=1e-5, recognition_closed_loop=True, **BRICK_RNNPB_SETTINGS))
    net.load_state_dict(load_file(str(tmp_path / "categorize-exp2-network.safetensors")))

    def features(data):
        pbs = net.recognize_many(data["series"]).pb
        return np.hstack([imagined_series_features(net, pbs, data["series"][:, 0]),
                          data["series"][:, 1:].reshape(len(pbs), -1)])

    model = fit_gaussian_categories(features(train), train["labels"], standardise=True)
    assert _misclassified(classify_gaussian(features(test), model), test["labels"].tolist()) == \
        result["ours_misclassified"]


def test_saved_classifier_loads_and_refuses_bad_series(recorded):
    from experiments.rnnpb.dataset import load_dataset
    from services.settings_models import SettingsError
    from services.tasks.categorization import KIND
    from services.tasks.categorization.classifier import load_classifier
    from services.tasks.categorization.settings import CategorizationSettings

    dataset, out, results, _ = recorded
    classifier = load_classifier(out / "categorize-classifier.safetensors")
    series = load_dataset(dataset)["series"][0]
    answer = KIND.classify(classifier, {"series": series.T.tolist()})
    direct = classifier.classify(series)  # the wire layout (2 lists of 14) is the (14, 2) series transposed
    assert answer["source"] == "series" and answer["label"] == direct["label"]
    assert answer["pb"] == pytest.approx(direct["pb"], abs=1e-12) and set(answer["distances"]) == set(results[1]["labels"])
    with pytest.raises(ValueError):
        KIND.classify(classifier, {"series": [[0.0] * 13, [0.0] * 13]})
    with pytest.raises(ValueError):
        load_classifier(dataset)  # not a classifier
    with pytest.raises(SettingsError, match="brick"):
        resolve(CategorizationSettings, {"brick": "heavy-cube"})
    assert CategorizationSettings().brick is None


def test_quick_learner_uses_the_shipped_noise_free_prototypes():
    from services.tasks.categorization import KIND
    from services.tasks.categorization.classifier import noise_free_prototypes
    from services.tasks.categorization.settings import CategorizationSettings

    shipped, recorded = noise_free_prototypes(), noise_free_prototypes(record=True)
    for label in shipped:
        np.testing.assert_allclose(shipped[label], recorded[label], atol=2e-3, err_msg=label)
    learner = KIND.make_agent(CategorizationSettings(model="quick", prototype_epochs=200), 0).learner
    assert len(learner.labels) == 8
    learner.begin_episode(np.zeros(2))
    for sample in shipped["heavy-rectangle"][:3]:
        assert learner.step(0.0, sample, False, False) == 0
    assert learner.latest["samples"] == 3 and not learner.latest["complete"]


def test_slim_classifier_file_classifies_like_the_full_one(recorded, tmp_path):
    from experiments.rnnpb.dataset import load_dataset
    from services.tasks.categorization.classifier import load_classifier

    dataset, out, results, _ = recorded
    slim_path = out / "slim" / "brick.safetensors"
    full, slim = load_classifier(out / "categorize-classifier.safetensors"), load_classifier(slim_path)
    assert slim_path.stat().st_size < 8_000 < (out / "categorize-classifier.safetensors").stat().st_size
    for series in load_dataset(dataset)["series"]:
        a, b = full.classify(series), slim.classify(series)
        assert a["label"] == b["label"] and a["pb"] == pytest.approx(b["pb"], abs=1e-12)
    sidecar = json.loads(slim_path.with_suffix(".json").read_text())
    assert sidecar["measured_on_dataset"] == results[1]["saved_classifier"] and sidecar["network_seed"] == 0
    assert "--save-classifier" in sidecar["command"] and len(sidecar["prototypes"]) == 8
    from experiments.rnnpb.classifier import weights_checksum
    from experiments.rnnpb.dataset import dataset_checksum
    from experiments.rnnpb.settings import CategorizeProtocol

    # the sidecar names the recordings it was fitted on and measured on, and the weights it holds
    assert sidecar["dataset_sha256"] == dataset_checksum(load_dataset(dataset))
    assert sidecar["test_dataset_sha256"] == dataset_checksum(load_dataset(dataset.parent / "bricks-dataset-seed1000.npz"))
    assert sidecar["measured_on_dataset"]["weights_sha256"] == weights_checksum(slim_path)
    assert sidecar["measured_on_dataset"]["n_trials"] == 8 and sidecar["measured_on_dataset"]["in_sample"]["n_trials"] == 8

    with pytest.raises(ValueError, match="--exp 1"):
        CategorizeProtocol(exp=2, dataset=dataset, out=tmp_path, save_classifier=slim_path)


def test_the_classifier_file_rebuilds_bit_for_bit_from_its_command(recorded, tmp_path):
    """The same command on the same recordings writes the same weights (the shipped file's promise)."""
    from experiments.rnnpb import categorization as exp
    from experiments.rnnpb.classifier import weights_checksum

    dataset, out, _, protocols = recorded
    again = protocols[1].model_copy(update={"out": tmp_path, "save_classifier": tmp_path / "brick.safetensors"})
    exp.run(again, echo=lambda *_: None)
    first = json.loads((out / "slim" / "brick.json").read_text())
    rebuilt = json.loads((tmp_path / "brick.json").read_text())
    assert weights_checksum(tmp_path / "brick.safetensors") == first["measured_on_dataset"]["weights_sha256"]
    assert rebuilt["dataset_sha256"] == first["dataset_sha256"]


def test_the_shipped_classifier_names_its_recordings_and_weights():
    from experiments.rnnpb.classifier import weights_checksum
    from services.tasks.categorization.classifier import DEFAULT_MODEL

    sidecar = json.loads(DEFAULT_MODEL.with_suffix(".json").read_text())
    assert sidecar["command"].startswith("enact experiment categorize --exp 1 --seed 0 --dataset-seed 0")
    assert len(sidecar["dataset_sha256"]) == 64 and len(sidecar["test_dataset_sha256"]) == 64
    assert sidecar["measured_on_dataset"]["weights_sha256"] == weights_checksum(DEFAULT_MODEL)


def test_default_learner_is_the_shipped_classifier_and_labels_its_prototypes():
    from services.tasks.categorization import KIND
    from services.tasks.categorization.classifier import DEFAULT_MODEL, noise_free_prototypes
    from services.tasks.categorization.settings import CategorizationSettings

    sidecar = json.loads(DEFAULT_MODEL.with_suffix(".json").read_text())
    assert DEFAULT_MODEL.stat().st_size < 10_000 and sidecar["measured_on_dataset"]["n_trials"] == 80
    learner = KIND.make_agent(CategorizationSettings(), 0).learner
    thesis = KIND.make_agent(CategorizationSettings(distance="pb", closed_loop=False), 0).learner
    assert thesis.config.distance == "pb" and not thesis.network.config.recognition_closed_loop
    np.testing.assert_array_equal(thesis.network.params, learner.network.params)  # the same network, another rule
    assert learner.config.distance == "imagery" and learner.network.config.recognition_closed_loop
    assert not np.allclose(learner.imagery_weights, 1.0)  # the weighted imagery distance
    for label, prototype in sidecar["prototypes"].items():  # the prototypes it stored (80 recorded trials)
        assert learner.classify(np.asarray(prototype))["label"] == label
    for label, prototype in noise_free_prototypes().items():  # the simulator's noise-free bricks
        assert learner.classify(prototype)["label"] == label
    learner.begin_episode(np.zeros(2))  # and it recognises online
    for sample in noise_free_prototypes()["light-star"]:
        learner.step(0.0, sample, False, False)
    assert learner.latest["complete"] and learner.latest["label"] == "light-star"


def test_categorize_check_measures_the_default_classifier(recorded):
    from experiments.rnnpb.dataset import load_dataset
    from experiments.rnnpb.classifier import check_classifier
    from services.tasks.categorization import KIND
    from services.settings_models import SettingsError
    from services.tasks.categorization.settings import CategorizationSettings

    dataset, out, _, _ = recorded
    report = check_classifier(dataset)
    data = load_dataset(dataset)
    learner = KIND.make_agent(CategorizationSettings(), 0).learner
    wrong = [i for i, s in enumerate(data["series"]) if learner.classify(s)["label"] != data["labels"][i]]
    assert report["model"] == "default" and report["preset"] == "enact" and report["n_trials"] == 8
    assert report["misclassified"] == wrong and report["error_rate"] == len(wrong) / 8
    assert report["online_error_rate"] == len(report["online_misclassified"]) / 8 and report["online_ms_per_trial"] > 0
    thesis = check_classifier(dataset, preset="thesis")
    assert thesis["settings"]["distance"] == "pb" and thesis["preset"] == "thesis"
    # a stored classifier is named by its id in the model directory, never by a path
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("ENACT_MODEL_DIR", str(out / "slim"))
        other = check_classifier(dataset, "brick")
    assert other["model"] == "brick" and other["n_trials"] == 8
    with pytest.raises(SettingsError):
        check_classifier(dataset, str(out / "slim" / "brick.safetensors"))


def test_the_prototype_figure_has_a_legend_entry_for_its_band_and_its_span_and_names_the_recording(
        recorded, tmp_path, figures):
    from experiments.rnnpb import figures as figs
    from experiments.rnnpb.categorization import _prototypes
    from experiments.rnnpb.dataset import load_dataset
    from tests.experiments.conftest import legend_labels

    data = load_dataset(recorded[0])
    labels, protos = _prototypes(data)
    figs.prototypes(tmp_path / "prototypes.png", data, labels, protos, run="the recording of seed 0, 8 trials")
    proprioception, vision = figures["prototypes.png"].axes
    assert legend_labels(proprioception) == ["±2 SD of the single trials", "light (mean)", "heavy (mean)",
                                             "lifting and lowering"]
    assert legend_labels(vision)[0] == "±2 SD of the single trials" and "lifting and lowering" in legend_labels(vision)
    assert all("dimensionless" in ax.get_ylabel() for ax in (proprioception, vision)) and vision.get_xlabel()
    assert "(the recording of seed 0, 8 trials)" in proprioception.get_title()


@pytest.fixture()
def cli():
    import typer
    from typer.testing import CliRunner

    from experiments import CommandGroups
    from experiments.rnnpb.categorization import register

    groups = CommandGroups(experiment=typer.Typer(), dataset=typer.Typer())
    register(groups)
    root = typer.Typer()  # as experiments/cli.py mounts them: `enact experiment ...`, `enact dataset ...`
    root.add_typer(groups.experiment, name="experiment")
    root.add_typer(groups.dataset, name="dataset")
    runner = CliRunner()
    return lambda group, *args: runner.invoke(root, [group, *(str(a) for a in args)])


def test_cli_flags_reach_the_protocols_and_the_outputs(recorded, cli, tmp_path, monkeypatch, figures):
    import shutil

    from experiments.rnnpb import categorization as exp
    from experiments.rnnpb.dataset import load_dataset

    dataset, out, _, _ = recorded
    monkeypatch.setattr(exp, "record_dataset", fast_record_dataset())
    recorded_here = tmp_path / "seed-2.npz"
    made = cli("dataset", "bricks", "--trials-per-category", 1, "--seed", 2, "--out", recorded_here)
    assert made.exit_code == 0, made.output
    data = load_dataset(recorded_here)
    assert data["meta"]["protocol"] == {"trials_per_category": 1, "seed": 2, "out": str(recorded_here)}
    assert data["trial_seeds"].tolist() == [2_000_000 + i for i in range(8)] and len(data["labels"]) == 8

    # Exp. 3 on the Exp. 2 network of the fixture: the flags reach the protocol and the run
    shutil.copy(out / "categorize-exp2-network.safetensors", tmp_path)
    noisy = cli("experiment", "categorize", "--exp", 3, "--dataset", dataset, "--out", tmp_path,
                "--noise-repeats", 1, "--seed", 4)
    assert noisy.exit_code == 0, noisy.output
    three = json.loads((tmp_path / "categorize-exp3.json").read_text())
    assert three["protocol"] == {"exp": 3, "dataset": str(dataset), "dataset_seed": 0, "test_seed": None, "seed": 4,
                                 "max_epochs": 300_000, "out": str(tmp_path), "noise_repeats": 1,
                                 "save_classifier": None, "baselines": True,
                                 "exp2_rule": "imagined_observed_mahalanobis"}
    assert three["repeats"] == 1 and three["seed"] == 4
    assert all(len(level["pbs"]) == 2 for levels in three["conditions"].values() for level in levels)
    for condition in ("vision", "both"):  # the title names the run: the network's and the recording's seeds
        assert "network seed 4, trained on the recording of seed 0, 1 noisy copies" in \
            figures[f"categorize-exp3-noise-{condition}.png"].axes[0].get_title()

    check = cli("experiment", "categorize-check", "--dataset", dataset, "--preset", "thesis")
    assert check.exit_code == 0, check.output
    report = json.loads(check.stdout)
    assert report["protocol"] == {"dataset": str(dataset), "model": None, "preset": "thesis"}
    assert report["preset"] == "thesis" and report["settings"]["distance"] == "pb" and report["n_trials"] == 8
    # progress on stderr (plain lines when not a terminal): 8 trials whole, 8 online, success: right label
    right = 16 - len(report["misclassified"]) - len(report["online_misclassified"])
    assert check.stderr.splitlines()[-1].startswith(
        f"categorize-check default classifier on {dataset.name}: whole, then online (success: right label): "
        f"16/16 trials (100 %), success {right}/16 ")
    assert check.stderr.splitlines()[-1].endswith(", online")  # it writes no file, so names none


@pytest.mark.parametrize("group,args,field", [
    ("dataset", ["bricks", "--trials-per-category", "0"], "trials_per_category"),
    ("dataset", ["bricks", "--seed", "-1"], "seed"),
    ("experiment", ["categorize"], "exp"),
    ("experiment", ["categorize", "--exp", "4"], "exp"),
    ("experiment", ["categorize", "--exp", "1", "--max-epochs", "0"], "max_epochs"),
    ("experiment", ["categorize", "--exp", "3", "--noise-repeats", "0"], "noise_repeats"),
    ("experiment", ["categorize", "--exp", "2", "--save-classifier", "c.safetensors"], "--save-classifier"),
    ("experiment", ["categorize", "--exp", "1", "--test-seed", "0"], "training recording"),
    ("experiment", ["categorize-check", "--preset", "fancy"], "preset"),
    ("experiment", ["categorize-check", "--model", ""], "model"),
])
def test_cli_refuses_out_of_range_values_with_a_usage_error(cli, tmp_path, group, args, field):
    target = ["--out", tmp_path / "bricks.npz"] if group == "dataset" else \
        (["--out", tmp_path] if args[0] == "categorize" else ["--dataset", tmp_path / "missing.npz"])
    result = cli(group, *args, *target)
    assert result.exit_code == 2 and field in result.output, result.output
    assert list(tmp_path.iterdir()) == []  # nothing was recorded or run


def test_missing_or_damaged_default_classifier_gives_a_clear_error(tmp_path, monkeypatch):
    from safetensors.numpy import save_file

    from services.tasks.categorization import KIND
    from services.tasks.categorization import agent as categorization_agent
    from services.tasks.categorization.classifier import DEFAULT_MODEL, load_classifier
    from services.tasks.categorization.settings import CategorizationSettings

    monkeypatch.setattr(categorization_agent, "DEFAULT_MODEL", tmp_path / "missing.safetensors")
    with pytest.raises(ValueError, match="default brick classifier cannot be loaded.*no classifier file.*--save-classifier"):
        KIND.make_agent(CategorizationSettings(), 0)
    corrupt = tmp_path / "corrupt.safetensors"
    corrupt.write_bytes(DEFAULT_MODEL.read_bytes()[:200])
    monkeypatch.setattr(categorization_agent, "DEFAULT_MODEL", corrupt)
    with pytest.raises(ValueError, match="default brick classifier cannot be loaded.*not a safetensors file"):
        KIND.make_agent(CategorizationSettings(), 0)
    with safe_open_numpy(DEFAULT_MODEL) as (tensors, meta):
        save_file({k: v for k, v in tensors.items() if k != "reference_pbs"}, str(tmp_path / "cut.safetensors"), meta)
        save_file({**tensors, "rnnpb.params": tensors["rnnpb.params"][:10]}, str(tmp_path / "short.safetensors"), meta)
    with pytest.raises(ValueError, match="damaged brick classifier.*reference_pbs"):
        load_classifier(tmp_path / "cut.safetensors")
    with pytest.raises(ValueError, match="damaged brick classifier"):
        load_classifier(tmp_path / "short.safetensors")


class safe_open_numpy:
    """Context manager: the tensors and metadata of a safetensors file."""

    def __init__(self, path):
        self.path = path

    def __enter__(self):
        from safetensors import safe_open

        with safe_open(str(self.path), framework="numpy") as handle:
            return {k: handle.get_tensor(k) for k in handle.keys()}, handle.metadata()

    def __exit__(self, *exc):
        return False


def test_classify_through_http(recorded, client, stack, monkeypatch):
    dataset, out, _, _ = recorded
    from experiments.rnnpb.dataset import load_dataset

    series = load_dataset(dataset)["series"]
    model = str(out / "categorize-classifier.safetensors")
    monkeypatch.setenv("ENACT_MODEL_DIR", str(out))  # the stored classifier's id: its file name in the model directory
    response = client.post("/tasks", json={"kind": "categorization", "robot_id": "nao-c",
                                           "params": {"brick": "heavy-star", "model": "categorize-classifier",
                                                      "distance": "pb"}})
    assert response.status_code == 201, response.text
    answer = client.post("/classify", json={"series": series[3].T.tolist()})
    assert answer.status_code == 200, answer.text
    body = answer.json()
    from services.tasks.categorization.classifier import load_classifier

    here = load_classifier(model, distance="pb")
    direct = here.classify(series[3])  # the same file and rule, in this process: the same recognition and label
    assert body["label"] == direct["label"] and body["pb"] == pytest.approx(direct["pb"], abs=1e-9)
    assert body["distances"] == pytest.approx(direct["distances"], abs=1e-9)
    short = client.post("/classify", json={"series": [[0.0] * 13, [0.0] * 13]})
    assert short.status_code == 422
    # the robot's trial streams in; its online recognition answers for the robot
    held = wait_until(lambda: (r := client.post("/classify", json={"robot_id": "nao-c"})).status_code == 200 and r,
                      timeout=90, what="an online recognition of the robot's brick")
    online = held.json()
    assert online["source"] == "robot"
    # the robot's answer is the nearest stored PB to the PB it recognised, recomputed here
    by_hand = {k: float(np.linalg.norm(np.asarray(online["pb"]) - ref)) for k, ref in here.references.items()}
    assert online["distances"] == pytest.approx(by_hand, abs=1e-9)
    assert online["label"] == min(by_hand, key=by_hand.get)
