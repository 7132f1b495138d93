"""`enact dataset bricks` and `enact experiment categorize --exp 1|2|3` (thesis Sec. 5.3-5.4, Ch. 6).

dataset bricks: records `--trials-per-category` (10) trials of each of the eight bricks with the
PyBullet Nao (sim/bricks.py) to an .npz file (format in docs/bricks.md). Trial i is seeded with
seed * 1_000_000 + i, so a data set is reproducible from its seed.

experiment categorize (reads the data set, records it first if the file is missing):
* --exp 1 (Sec. 5.4.2): the RNNPB stores the eight prototypes (convergence 1e-6); each of the 80
  single trials is recognised (independently, from PB = 0) and labelled by the nearest prototype
  PB. Side by side: the thesis's MLP 28-14-1 and SVC (default parameters), trained on the
  prototypes. Retrieval (Fig. 5.12 left), recognition of the prototypes fed consecutively
  (Fig. 5.13), Ch. 6 de-noising of the 80 trials and imagery of every label. Writes the trained
  classifier for the `categorization` task kind.
* --exp 2 (Sec. 5.4.3): the RNNPB stores only the light circle and the heavy triangle
  (convergence 1e-5); all 80 trials are recognised, the centroid of each category's PBs is
  formed and every trial is labelled by the nearest centroid. Generation of the heavy star from
  its centroid PB (Fig. 5.12 right).
* --exp 3 (Sec. 5.4.4): the network of Exp. 2; uniform noise U(-a, a) of increasing a is added to
  the vision of the two trained prototypes only, or to both modalities; the PBs of the noisy
  series, their linear separability and the de-noised series.

Beyond the thesis, Exp. 1 and 2 also recognise every trial in closed loop (recognition by
generation, agent/rnnpb/recognition.py) and label it by the imagery distance as well as by the PB
distance (agent/categorization.py); `methods` in the JSON holds every error rate (open_loop /
closed_loop x pb_distance / imagery / its weighted and Mahalanobis forms); `error_rate` stays the
thesis's rule (open-loop recognition, Euclidean PB distance), `ours_error_rate` is ours: in
Exp. 1 the weighted imagery distance to the stored prototypes, in Exp. 2 (`ours_rule`, `--exp2-rule`)
one of the candidates of rules.EXP2_CANDIDATES, by default (OURS_EXP2, chosen on the dev recordings:
docs/notes/2026-12-25-exp2-rule.md) the Mahalanobis distance, under a pooled Ledoit-Wolf covariance, to
each category's mean of the imagined series beside the observed one (docs/bricks.md).

`--exp 1 --save-classifier PATH` also writes the slim classifier file a `categorization` task
loads by default (services/tasks/categorization/models/, experiments/rnnpb/classifier.py);
`enact experiment categorize-check` measures a task's classifier on a recorded data set.

Every command's flags are generated from its protocol (experiments/rnnpb/settings.py:
`BricksDatasetProtocol`, `CategorizeProtocol`, `CategorizeCheckProtocol`), and every output records
it under "protocol" (the data set in its `meta`). Figures go next to the JSON as PNG
(experiments/rnnpb/figures.py); the data set code is in experiments/rnnpb/dataset.py.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import typer

from services.settings_models import model_command, resolve

from .dataset import load_dataset, record_dataset, save_dataset
from .rules import DEFAULT_EXP2_RULE, _closed_loop_twin, _denoise, _denoise_scores, _errors, _exp2_rules, _mse, _wrong
from .settings import BricksDatasetProtocol, CategorizeCheckProtocol, CategorizeProtocol

EXP2_TRAINED = ("light-circle", "heavy-triangle")
# Exp. 2's rule (ours; docs/bricks.md), the default of --exp2-rule: closed-loop recognition, then one of
# the candidates of rules.EXP2_CANDIDATES (docs/notes/2026-12-25-exp2-rule.md)
OURS_EXP2 = DEFAULT_EXP2_RULE
NOISE_LEVELS = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5)


def _network(convergence: float, seed: int):
    from agent.categorization import BRICK_RNNPB_SETTINGS
    from agent.rnnpb import RNNPB, RNNPBConfig

    return RNNPB(RNNPBConfig(convergence_mse=convergence, **BRICK_RNNPB_SETTINGS), seed=seed)


def _prototypes(data) -> tuple[list[str], np.ndarray]:
    from agent.categorization import make_prototypes
    from sim.brick_shapes import LABELS

    protos = make_prototypes(data["series"], data["shapes"], data["weights"])
    labels = [k for k in LABELS if k in protos]
    return labels, np.stack([protos[k] for k in labels])


def _train(net, sequences: np.ndarray, max_epochs: int) -> dict[str, Any]:
    from services.progress import Progress

    start = time.perf_counter()
    target = net.config.convergence_mse
    with Progress(f"RNNPB training, {len(sequences)} sequences", max_epochs, unit="epochs",
                  show_success=False) as shown:
        result = net.train(sequences, max_epochs=max_epochs, history_every=10,
                           on_step=lambda step, _done, mse: shown.update(step, note=f"MSE {mse:.2e} (stops below {target:g})"))
        shown.update(result.steps, note=f"{'converged' if result.converged else 'stopped'} at MSE "
                                        f"{float(result.final_mse.mean()):.2e}")
    return {"result": result, "summary": {
        "epochs": result.steps, "converged": result.converged, "final_mse": float(result.final_mse.mean()),
        "convergence_mse": net.config.convergence_mse, "max_epochs": max_epochs,
        "wall_seconds": time.perf_counter() - start}}


def _recognise(net, series: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    start = time.perf_counter()
    batch = net.recognize_many(series)
    return batch.pb, batch.steps, batch.converged, time.perf_counter() - start


def _exp1_rules(net, references, stored_firsts, fit, subject) -> dict[str, dict[str, list[str]]]:
    """Exp. 1: the labels of the trials of `subject` by every rule, open and closed loop; whatever a rule
    fits (the imagery weights and precision) comes from the trials of `fit`."""
    from agent.categorization import classify_nearest
    from agent.rnnpb.imagery import classify_by_imagery, imagery_precision, imagery_weights

    predictions = {}
    for mode in ("open_loop", "closed_loop"):
        fit_pbs, pbs = fit[mode], subject[mode]
        weights = imagery_weights(net, fit_pbs, fit["firsts"], fit["labels"])
        precision = imagery_precision(net, fit_pbs, fit["firsts"], fit["labels"])[0]
        firsts = subject["firsts"]
        predictions[mode] = {
            "pb_distance": classify_nearest(pbs, references),
            "imagery": classify_by_imagery(net, pbs, firsts, references, stored_firsts),
            "imagery_weighted": classify_by_imagery(net, pbs, firsts, references, stored_firsts, weights=weights),
            "imagery_mahalanobis": classify_by_imagery(net, pbs, firsts, references, stored_firsts,
                                                       precision=precision)}
    return predictions


def _recognised(net, closed, data) -> dict[str, Any]:
    """The PBs of a recording's trials, recognised open and closed loop, with what the rules need."""
    pbs, steps, settled, wall = _recognise(net, data["series"])
    cl_pbs, cl_steps, cl_settled, cl_wall = _recognise(closed, data["series"])
    return {"open_loop": pbs, "closed_loop": cl_pbs, "firsts": data["series"][:, 0], "labels": data["labels"],
            "steps": steps, "settled": settled, "wall": wall, "cl_steps": cl_steps, "cl_settled": cl_settled,
            "cl_wall": cl_wall}


def _baselines(train, test, labels, protos, seed: int) -> dict[str, Any]:
    """The MLP and SVC side by side: trained on every training trial with swept hyper-parameters (the
    comparison on ours's data), and, as the thesis did, on the eight prototypes with defaults."""
    from agent.categorization import baseline_predictions, error_rate, swept_baseline_predictions

    swept = swept_baseline_predictions(train["series"], train["labels"], test["series"], seed)
    thesis = baseline_predictions(protos, labels, test["series"], seed)
    return {"mlp_error_rate": error_rate(swept["mlp"], test["labels"]),
            "svc_error_rate": error_rate(swept["svc"], test["labels"]),
            "mlp_params": swept["mlp_params"], "svc_params": swept["svc_params"],
            "mlp_prototypes_error_rate": error_rate(thesis["mlp"], test["labels"]),
            "svc_prototypes_error_rate": error_rate(thesis["svc"], test["labels"])}


def _run_name(seed: int, train, test=None) -> str:
    """What run a figure shows, for its title: the network's seed and the recordings' seeds."""
    recordings = f"trained on the recording of seed {train['meta'].get('seed')}"
    if test is not None:
        recordings += f", tested on that of seed {test['meta'].get('seed')}"
    return f"network seed {seed}, {recordings}"


def run_exp1(train, test, seed: int, max_epochs: int, out: Path, save_classifier_path: Path | None = None,
             baselines: bool = True) -> dict[str, Any]:
    """Exp. 1 out of sample: the network stores the prototypes of the `train` recording and every rule
    fits its weights there; the trials of the `test` recording are classified."""
    from agent.categorization import BrickClassifier, ClassifierConfig, error_rate
    from agent.rnnpb.imagery import imagery_weights
    from experiments.rnnpb import figures as figs
    from services.tasks.categorization.classifier import save_classifier

    labels, protos = _prototypes(train)
    net = _network(1e-6, seed)
    training = _train(net, protos, max_epochs)
    references = dict(zip(labels, net.stored_pb))
    closed = _closed_loop_twin(net)
    fit, subject = _recognised(net, closed, train), _recognised(net, closed, test)
    stored_firsts = dict(zip(labels, net.stored_first_inputs))
    predictions = _exp1_rules(net, references, stored_firsts, fit, subject)
    in_sample = _exp1_rules(net, references, stored_firsts, fit, fit)
    true = test["labels"]
    predicted, ours = predictions["open_loop"]["pb_distance"], predictions["closed_loop"]["imagery_weighted"]
    # Fig. 5.13: the prototypes fed one after the other, PB carried over (continuous recognition)
    net.reset_recognition()
    continuous = [net.recognize(p) for p in protos]
    # Ch. 6: de-noising of every test trial, imagery of every label
    denoised_index, denoised = _denoise(net, subject["open_loop"])
    proto_of = {k: protos[i] for i, k in enumerate(labels)}
    denoising = {f"{mode}_{rule}": _denoise_scores(net, subject[mode], test["series"], true, rule, labels, proto_of)
                 for mode in ("open_loop", "closed_loop") for rule in ("pb", "imagery")}
    imagery = {k: net.imagine(references[k], 14) for k in labels}
    star = labels.index("heavy-star")
    retrieved = net.retrieve(star, 14)
    # The task kind's classifier file is ours: closed-loop recognition, the imagery distance weighted by
    # the spread of the training recording's imaginations
    weights = imagery_weights(net, fit["closed_loop"], fit["firsts"], fit["labels"])
    classifier = BrickClassifier(closed, references, ClassifierConfig(distance="imagery"), imagery_weights=weights)
    save_classifier(out / "categorize-classifier.safetensors", classifier)
    shipped = None
    if save_classifier_path is not None:  # the slim file a task loads by default (services/tasks/categorization/models/)
        from .classifier import save_default_classifier

        shipped = save_default_classifier(classifier, save_classifier_path, train, test, seed, training["summary"],
                                          dict(zip(labels, protos)))
    wrong = [i for i, (p, t) in enumerate(zip(predicted, true)) if p != t]
    run = _run_name(seed, train, test)
    figs.pb_space(out / "categorize-exp1-pb-space.png",
                  f"Exp. 1: all eight prototypes trained (Fig. 5.11), test trials\n({run})",
                  subject["open_loop"], true, predicted, references)
    figs.pb_space(out / "categorize-exp1-pb-space-closed-loop.png",
                  f"Exp. 1, closed-loop recognition, labels by weighted imagery distance, test trials\n({run})",
                  subject["closed_loop"], true, ours, references)
    figs.retrieval(out / "categorize-exp1-retrieval.png", f"Retrieval of the heavy star (Fig. 5.12 left)\n({run})",
                   protos[star], retrieved)
    figs.recognition(out / "categorize-exp1-recognition.png", labels, continuous, run=run)
    figs.prototypes(out / "categorize-prototypes.png", train, labels, protos,
                    run=f"the recording of seed {train['meta'].get('seed')}, {len(train['labels'])} trials")
    return {
        "experiment": 1, "n_trials": len(predicted), "labels": labels, "training": training["summary"],
        "error_rate": error_rate(predicted, true),
        "closed_loop_imagery_error_rate": error_rate(predictions["closed_loop"]["imagery"], true),
        "ours_error_rate": error_rate(ours, true),
        "methods": _errors(predictions, true),
        "in_sample_methods": _errors(in_sample, train["labels"]),
        "closed_loop_imagery_misclassified": _wrong(predictions["closed_loop"]["imagery"], true),
        "ours_misclassified": _wrong(ours, true),
        "imagery_weights_closed_loop": weights.tolist(),
        "closed_loop_recognition_steps_mean": float(np.mean(subject["cl_steps"])),
        "closed_loop_recognition_unsettled": int(np.sum(~subject["cl_settled"])),
        "closed_loop_recognition_wall_seconds": subject["cl_wall"],
        "closed_loop_trial_pbs": subject["closed_loop"].tolist(),
        **(_baselines(train, test, labels, protos, seed) if baselines else {}),
        "misclassified": [{"trial": i, "true": str(true[i]), "predicted": predicted[i]} for i in wrong],
        "prototype_pbs": {k: [float(v) for v in references[k]] for k in labels},
        "recognition_steps_mean": float(np.mean(subject["steps"])), "recognition_steps_max": int(np.max(subject["steps"])),
        "recognition_unsettled": int(np.sum(~subject["settled"])), "recognition_wall_seconds": subject["wall"],
        "continuous_recognition_steps": [r.steps for r in continuous],
        "retrieval_mse_heavy_star": _mse(retrieved, protos[star]),
        "imagery_mse": {k: _mse(imagery[k], proto_of[k]) for k in labels},
        "denoise_accuracy": float(np.mean([labels[i] == t for i, t in zip(denoised_index, true)])),
        "denoise_mse_noisy": float(np.mean([_mse(x, proto_of[t]) for x, t in zip(test["series"], true)])),
        "denoise_mse_clean": float(np.mean([_mse(c, proto_of[t]) for c, t in zip(denoised, true)])),
        "denoising": denoising,
        "trial_pbs": subject["open_loop"].tolist(), "trial_labels": true.tolist(), "predicted": predicted,
        "thesis": {"error_rate": 0.05, "mlp_error_rate": 0.468, "svc_error_rate": 0.0},
        "saved_classifier": shipped,
    }


def _exp2_network(data, seed: int, max_epochs: int, out: Path, retrain: bool = True):
    """Train (or load) the network of Exp. 2 on the light circle and heavy triangle prototypes."""
    from safetensors.numpy import load_file, save_file

    labels, protos = _prototypes(data)
    trained = np.stack([protos[labels.index(k)] for k in EXP2_TRAINED])
    net = _network(1e-5, seed)
    path = out / "categorize-exp2-network.safetensors"
    if not retrain and path.exists():
        net.load_state_dict(load_file(str(path)))
        return net, None, labels, protos
    training = _train(net, trained, max_epochs)
    save_file({k: np.ascontiguousarray(v) for k, v in net.state_dict().items()}, str(path))
    return net, training["summary"], labels, protos


def run_exp2(train, test, seed: int, max_epochs: int, out: Path, baselines: bool = True,
             rule: str = OURS_EXP2) -> dict[str, Any]:
    """Exp. 2 out of sample: the network stores the light circle and heavy triangle of the `train`
    recording; every category's centre (centroid PB, mean imagined series, its precision and weights)
    comes from the training trials; the trials of the `test` recording are classified."""
    from agent.categorization import centroids, classify_nearest, error_rate
    from experiments.rnnpb import figures as figs

    net, training, labels, protos = _exp2_network(train, seed, max_epochs, out)
    closed = _closed_loop_twin(net)
    fit, subject = _recognised(net, closed, train), _recognised(net, closed, test)
    true, fit_true = test["labels"], train["labels"]
    trained_refs = dict(zip(EXP2_TRAINED, net.stored_pb))
    two = np.isin(true, EXP2_TRAINED)
    two_error = error_rate(classify_nearest(subject["open_loop"][two], trained_refs), true[two])
    everyone = np.ones(len(fit_true), dtype=bool)
    predictions, in_sample, shrinkage = {}, {}, {}
    for mode in ("open_loop", "closed_loop"):
        predictions[mode], shrinkage[mode] = _exp2_rules(net, fit_true, fit["firsts"], subject[mode], subject["firsts"],
                                                         fit[mode], everyone, train["series"], test["series"])
        in_sample[mode] = _exp2_rules(net, fit_true, fit["firsts"], fit[mode], fit["firsts"], fit[mode], everyone,
                                      train["series"], train["series"])[0]
    ours = predictions["closed_loop"][rule]
    centres = centroids(fit["open_loop"], fit_true)
    predicted = predictions["open_loop"]["pb_distance"]
    star = labels.index("heavy-star")
    generated = net.generate(centres["heavy-star"], 14, protos[star][0])
    run = _run_name(seed, train, test)
    figs.pb_space(out / "categorize-exp2-pb-space.png",
                  f"Exp. 2: only light circle and heavy triangle trained (Fig. 5.14), test trials\n({run})",
                  subject["open_loop"], true, predicted, trained_refs, centres=centres)
    figs.pb_space(out / "categorize-exp2-pb-space-closed-loop.png",
                  f"Exp. 2, closed loop, labels by {rule}, test trials\n({run})",
                  subject["closed_loop"], true, ours, trained_refs, centres=centroids(fit["closed_loop"], fit_true))
    figs.retrieval(out / "categorize-exp2-generation.png",
                   f"Heavy star generated from its centroid PB, untrained (Fig. 5.12 right)\n({run})", protos[star],
                   generated)
    wrong = [i for i, (p, t) in enumerate(zip(predicted, true)) if p != t]
    return {
        "experiment": 2, "trained": list(EXP2_TRAINED), "training": training,
        "trained_pb_distance": float(np.linalg.norm(net.stored_pb[0] - net.stored_pb[1])),
        "trained_categories_error_rate": two_error,
        "error_rate": error_rate(predicted, true),
        "closed_loop_imagery_error_rate": error_rate(predictions["closed_loop"]["imagery"], true),
        "ours_rule": f"closed_loop/{rule}", "ours_error_rate": error_rate(ours, true),
        "imagery_precision_shrinkage": shrinkage,
        "methods": _errors(predictions, true), "in_sample_methods": _errors(in_sample, fit_true),
        **(_baselines(train, test, labels, protos, seed) if baselines else {}),
        "closed_loop_imagery_misclassified": _wrong(predictions["closed_loop"]["imagery"], true),
        "ours_misclassified": _wrong(ours, true),
        "diagonal_ours_misclassified": _wrong(predictions["closed_loop"]["imagined_centroid_weighted"], true),
        "closed_loop_recognition_steps_mean": float(np.mean(subject["cl_steps"])),
        "closed_loop_recognition_unsettled": int(np.sum(~subject["cl_settled"])),
        "closed_loop_recognition_wall_seconds": subject["cl_wall"],
        "closed_loop_trial_pbs": subject["closed_loop"].tolist(),
        "misclassified": [{"trial": i, "true": str(true[i]), "predicted": predicted[i]} for i in wrong],
        "centroids": {k: [float(v) for v in c] for k, c in centres.items()},
        "recognition_steps_mean": float(np.mean(subject["steps"])), "recognition_unsettled": int(np.sum(~subject["settled"])),
        "recognition_wall_seconds": subject["wall"],
        "generation_mse_heavy_star": _mse(generated, protos[star]),
        "trial_pbs": subject["open_loop"].tolist(), "trial_labels": true.tolist(), "predicted": predicted,
        "train_trial_pbs": fit["open_loop"].tolist(), "train_trial_labels": fit_true.tolist(),
        "thesis": {"error_rate": 0.025, "trained_pb_distance": 1.39, "exp1_pb_distance": 1.35},
    }


def run_exp3(data, seed: int, max_epochs: int, out: Path, repeats: int = 20) -> dict[str, Any]:
    from sklearn.svm import SVC

    from agent.categorization import classify_nearest
    from experiments.rnnpb import figures as figs

    net, training, labels, protos = _exp2_network(data, seed, max_epochs, out, retrain=False)
    rng = np.random.default_rng(seed)
    clean = {k: protos[labels.index(k)] for k in EXP2_TRAINED}
    refs = dict(zip(EXP2_TRAINED, net.stored_pb))
    closed = _closed_loop_twin(net)
    conditions: dict[str, Any] = {}
    for condition, channels in (("vision", [0]), ("both", [0, 1])):
        levels = []
        for level in NOISE_LEVELS:
            noisy, names = [], []
            for name in EXP2_TRAINED:
                for _ in range(repeats):
                    seq = clean[name].copy()
                    seq[:, channels] += rng.uniform(-level, level, size=(14, len(channels)))
                    noisy.append(seq)
                    names.append(name)
            noisy = np.stack(noisy)
            pbs = net.recognize_many(noisy).pb
            cl_pbs = closed.recognize_many(noisy).pb
            y = np.array([EXP2_TRAINED.index(n) for n in names])
            separable = SVC(kernel="linear", C=1e6).fit(pbs, y).score(pbs, y)
            nearest = np.mean(np.array(classify_nearest(pbs, refs)) == np.array(names))
            denoised_index, denoised = _denoise(net, pbs)
            levels.append({
                "level": level, "pbs": pbs.tolist(), "labels": names,
                "linear_separability": float(separable), "nearest_pb_accuracy": float(nearest),
                "mean_distance_to_trained_pb": float(np.mean([np.linalg.norm(p - refs[n]) for p, n in zip(pbs, names)])),
                "denoise_accuracy": float(np.mean([EXP2_TRAINED[i] == n for i, n in zip(denoised_index, names)])),
                "mse_noisy": float(np.mean([_mse(s, clean[n]) for s, n in zip(noisy, names)])),
                "mse_denoised": float(np.mean([_mse(c, clean[n]) for c, n in zip(denoised, names)])),
                "denoising": {f"{mode}_{rule}": _denoise_scores(net, p, noisy, names, rule, list(EXP2_TRAINED), clean)
                              for mode, p in (("open_loop", pbs), ("closed_loop", cl_pbs)) for rule in ("pb", "imagery")},
            })
        conditions[condition] = levels
        figure = "5.15" if condition == "vision" else "5.16"
        figs.noise(out / f"categorize-exp3-noise-{condition}.png",
                   f"Noise on {'vision only' if condition == 'vision' else 'both modalities'} (Fig. {figure})\n"
                   f"({_run_name(seed, data)}, {repeats} noisy copies per prototype and level)",
                   levels, refs)
    return {"experiment": 3, "trained": list(EXP2_TRAINED), "noise_levels": list(NOISE_LEVELS),
            "repeats": repeats, "conditions": conditions, "training": training}


def record_bricks(protocol: BricksDatasetProtocol, echo=None) -> dict[str, np.ndarray]:
    """Record the data set of `protocol` and write it to protocol.out; its meta holds the protocol."""
    data = record_dataset(protocol.trials_per_category, protocol.seed, echo,
                          protocol=protocol.model_dump(mode="json"))
    save_dataset(protocol.out, data)
    return data


def _recording(path: Path, seed: int, echo) -> dict[str, Any]:
    """The recording at `path`, recorded first (10 trials per brick with `seed`) if missing."""
    if not path.exists():
        echo(f"{path} not found: recording it (10 trials per brick, seed {seed})")
        record_bricks(BricksDatasetProtocol(seed=seed, out=path), echo)
    return load_dataset(path)


def run(protocol: CategorizeProtocol, echo=print) -> dict[str, Any]:
    """Run Exp. `protocol.exp`; writes <out>/categorize-exp<N>.json (with the protocol) and the figures."""
    import torch  # noqa: F401  (sklearn/torch threads: keep to one core on the shared machine)

    from agent.categorization import BRICK_RNNPB_SETTINGS

    torch.set_num_threads(1)
    from services.progress import written_since

    started_at = time.time()
    exp, seed, max_epochs, out = protocol.exp, protocol.seed, protocol.max_epochs, protocol.out
    out.mkdir(parents=True, exist_ok=True)
    train = _recording(protocol.dataset, protocol.dataset_seed, echo)
    start = time.perf_counter()
    tested = {}
    if exp == 3:
        result = run_exp3(train, seed, max_epochs, out, repeats=protocol.noise_repeats)
    else:
        test = _recording(protocol.test_dataset, protocol.test_dataset_seed, echo)
        if test["meta"].get("seed") == train["meta"].get("seed"):
            raise ValueError(f"the test recording {protocol.test_dataset} has the training recording's seed")
        result = (run_exp1(train, test, seed, max_epochs, out, protocol.save_classifier, protocol.baselines) if exp == 1
                  else run_exp2(train, test, seed, max_epochs, out, protocol.baselines, protocol.exp2_rule))
        tested = {"test_set": protocol.test_set, "test_seed": protocol.test_seed, "test_dataset": str(protocol.test_dataset),
                  "test_dataset_meta": test["meta"]}
    result.update({"protocol": protocol.model_dump(mode="json"), "seed": seed, "dataset": str(protocol.dataset),
                   "dataset_meta": train["meta"], **tested, "rnnpb_settings": BRICK_RNNPB_SETTINGS,
                   "wall_seconds": time.perf_counter() - start})
    path = out / (f"categorize-exp{exp}.json" if protocol.test_seed is None or exp == 3
                  else f"categorize-exp{exp}-heldout{protocol.test_seed}.json")
    path.write_text(json.dumps(result, indent=1))
    for written in written_since(out, started_at):
        echo(f"  wrote {written}")
    return result


SUMMARY = ("test_set", "test_seed", "error_rate", "ours_error_rate", "closed_loop_imagery_error_rate",
           "mlp_error_rate", "svc_error_rate", "mlp_prototypes_error_rate", "svc_prototypes_error_rate", "methods",
           "saved_classifier")


def _bricks_command(given: dict[str, Any]) -> None:
    protocol = resolve(BricksDatasetProtocol, given)
    data = record_bricks(protocol, typer.echo)
    meta = json.loads(str(data["meta"]))
    typer.echo(f"wrote {protocol.out}: {len(data['labels'])} trials, {meta['physics_steps']} physics steps, "
               f"{meta['wall_seconds']:.1f} s")


def _check_command(given: dict[str, Any]) -> None:
    from .classifier import check_classifier

    protocol = resolve(CategorizeCheckProtocol, given)
    report = check_classifier(protocol.dataset, protocol.model, protocol.preset)
    typer.echo(json.dumps({"protocol": protocol.model_dump(mode="json"), **report}))


def _categorize_command(given: dict[str, Any]) -> None:
    result = run(resolve(CategorizeProtocol, given), typer.echo)
    summary = {k: result[k] for k in SUMMARY if k in result}
    for condition, levels in result.get("conditions", {}).items():
        summary[f"{condition}_linear_separability"] = [lv["linear_separability"] for lv in levels]
    typer.echo(json.dumps(summary))


def register(groups) -> None:
    model_command(groups.dataset, "bricks", [BricksDatasetProtocol], _bricks_command,
                  "Record the brick data set with the simulated Nao (thesis Sec. 5.3.1).")
    model_command(groups.experiment, "categorize-check", [CategorizeCheckProtocol], _check_command,
                  "Error of the categorization task's classifier on a recorded data set, whole and online.")
    model_command(groups.experiment, "categorize", [CategorizeProtocol], _categorize_command,
                  "Categorize bricks with the RNNPB (thesis Sec. 5.4.2-5.4.4).")
