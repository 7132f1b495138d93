"""Prototypes, nearest-PB classification, centroids and the baselines' feature prep (agent/categorization.py)."""

import numpy as np
import pytest

from agent import categorization as cat
from agent.rnnpb import imagery


def _trials(rng, n_per=10):
    shapes = ["circle", "star", "rectangle", "triangle"]
    weights = ["light", "heavy"]
    series, s_list, w_list = [], [], []
    for wi, w in enumerate(weights):
        for si, s in enumerate(shapes):
            for _ in range(n_per):
                vision = 0.1 * si + 0.01 * rng.standard_normal(14)
                proprio = 0.3 * wi + 0.01 * rng.standard_normal(14)
                series.append(np.stack([vision, proprio], axis=-1))
                s_list.append(s)
                w_list.append(w)
    return np.asarray(series), s_list, w_list


def test_prototypes_pool_by_shape_and_by_weight():
    rng = np.random.default_rng(0)
    series, shapes, weights = _trials(rng)
    protos = cat.make_prototypes(series, shapes, weights)
    assert sorted(protos) == sorted(f"{w}-{s}" for w in ("light", "heavy") for s in ("circle", "star", "rectangle", "triangle"))
    shapes, weights = np.asarray(shapes), np.asarray(weights)
    # visual prototype of the star: mean over all 20 star trials, of both weights
    star_visual = series[shapes == "star", :, 0]
    assert star_visual.shape[0] == 20
    np.testing.assert_allclose(protos["light-star"][:, 0], star_visual.mean(axis=0))
    np.testing.assert_allclose(protos["heavy-star"][:, 0], star_visual.mean(axis=0))
    # proprioceptive prototype of heavy: mean over all 40 heavy trials
    heavy = series[weights == "heavy", :, 1]
    assert heavy.shape[0] == 40
    np.testing.assert_allclose(protos["heavy-circle"][:, 1], heavy.mean(axis=0))
    assert protos["heavy-circle"].shape == (14, 2)


def test_nearest_label_and_batch_classification_agree():
    refs = {"a": np.array([0.0, 0.0]), "b": np.array([1.0, 0.0]), "c": np.array([0.0, 1.0])}
    label, distances = cat.nearest_label(np.array([0.9, 0.2]), refs)
    assert label == "b"
    assert distances["a"] == pytest.approx(np.hypot(0.9, 0.2))
    pbs = np.array([[0.9, 0.2], [0.1, 0.1], [0.2, 0.8]])
    assert cat.classify_nearest(pbs, refs) == ["b", "a", "c"]
    assert cat.error_rate(["b", "a", "a"], ["b", "a", "c"]) == pytest.approx(1 / 3)


def test_centroids_are_label_means():
    pbs = np.array([[0.0, 0.0], [2.0, 0.0], [5.0, 5.0]])
    c = cat.centroids(pbs, ["x", "x", "y"])
    np.testing.assert_allclose(c["x"], [1.0, 0.0])
    np.testing.assert_allclose(c["y"], [5.0, 5.0])


def test_check_series_accepts_both_layouts_and_rejects_bad_input():
    wire = [list(np.linspace(-0.5, 0.5, 14)), list(np.zeros(14))]
    arr = cat.check_series(wire)
    assert arr.shape == (14, 2)
    np.testing.assert_allclose(arr[:, 0], wire[0])
    np.testing.assert_allclose(cat.check_series(arr), arr)
    with pytest.raises(ValueError, match="14"):
        cat.check_series([[0.0] * 13, [0.0] * 13])
    bad = [list(np.zeros(14)), list(np.zeros(14))]
    bad[1][3] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        cat.check_series(bad)
    with pytest.raises(ValueError):
        cat.check_series([["a"] * 14, [0.0] * 14])


def test_baseline_features_and_codes_round_trip():
    rng = np.random.default_rng(1)
    series = rng.standard_normal((3, 14, 2))
    feats = cat.baseline_features(series)
    assert feats.shape == (3, 28)
    np.testing.assert_allclose(feats[:, :14], series[:, :, 0])
    np.testing.assert_allclose(feats[:, 14:], series[:, :, 1])
    classes = ["a", "b", "c", "d"]
    codes = cat.label_codes(["d", "a", "c"], classes)
    np.testing.assert_allclose(codes, [1.0, -1.0, 1 / 3])
    assert cat.decode_codes(codes + 0.1, classes) == ["d", "a", "c"]
    with pytest.raises(ValueError):
        cat.label_codes(["z"], classes)


def test_baselines_separate_well_separated_classes():
    rng = np.random.default_rng(2)
    series, shapes, weights = _trials(rng)
    labels = [f"{w}-{s}" for s, w in zip(shapes, weights)]
    protos = cat.make_prototypes(series, shapes, weights)
    names = list(protos)
    train = np.stack([protos[k] for k in names])
    pred = cat.baseline_predictions(train, names, series, seed=0)
    assert cat.error_rate(pred["svc"], labels) == 0.0
    # An MLP fitted on 8 points generalises by luck of its seed (one of five seeds misses 21 of 80
    # with scikit-learn 1.9), so: every seed fits its own prototypes, and the median seed is near
    # perfect on the trials, where chance is 7/8.
    mlp_errors = []
    for seed in range(5):
        assert cat.error_rate(cat.baseline_predictions(train, names, train, seed=seed)["mlp"], names) == 0.0
        mlp_errors.append(cat.error_rate(cat.baseline_predictions(train, names, series, seed=seed)["mlp"], labels))
    assert np.median(mlp_errors) <= 0.05, mlp_errors


def test_swept_baselines_train_on_every_trial_and_choose_their_parameters_by_cross_validation():
    train_series, shapes, weights = _trials(np.random.default_rng(3), n_per=5)
    test_series, test_shapes, test_weights = _trials(np.random.default_rng(4), n_per=5)
    train_labels = [f"{w}-{s}" for s, w in zip(shapes, weights)]
    test_labels = [f"{w}-{s}" for s, w in zip(test_shapes, test_weights)]
    swept = cat.swept_baseline_predictions(train_series, train_labels, test_series, seed=0)
    assert cat.error_rate(swept["svc"], test_labels) <= 0.05 and cat.error_rate(swept["mlp"], test_labels) <= 0.1
    mlp, svc = swept["mlp_params"], swept["svc_params"]
    assert mlp["hidden"] in cat.MLP_GRID["hidden"] and mlp["alpha"] in cat.MLP_GRID["alpha"]
    assert svc["C"] in cat.SVC_GRID["C"] and svc["gamma"] in cat.SVC_GRID["gamma"]
    # the SVC's chosen parameters score what 5-fold cross-validation on the training trials gives them
    from sklearn.model_selection import StratifiedKFold, cross_val_score
    from sklearn.svm import SVC

    folds = StratifiedKFold(5, shuffle=True, random_state=0)
    score = cross_val_score(SVC(C=svc["C"], gamma=svc["gamma"]), cat.baseline_features(train_series),
                            train_labels, cv=folds).mean()
    assert svc["cv_accuracy"] == pytest.approx(score)
    # one trial of a class: nothing to cross-validate on, the thesis's defaults stand
    few = cat.swept_baseline_predictions(train_series[::5], train_labels[::5], test_series, seed=0)
    assert few["mlp_params"]["cv_accuracy"] is None and few["svc_params"] == {"C": 1.0, "gamma": "scale",
                                                                              "cv_accuracy": None}


# --- the online classifier ---------------------------------------------------------------------


def _tiny_classifier(seed=0, train=True):
    from agent.rnnpb import RNNPB, RNNPBConfig

    t = np.arange(14)
    sequences = np.stack([
        np.stack([0.4 * np.sin(0.8 * t), np.full(14, 0.3)], axis=-1),
        np.stack([-0.3 * np.cos(0.5 * t), np.full(14, -0.3)], axis=-1),
        np.stack([0.2 * np.sign(np.sin(1.3 * t)), 0.1 * np.sin(0.3 * t)], axis=-1),
    ])
    net = RNNPB(RNNPBConfig(n_hidden=10, convergence_mse=1e-4), seed=seed)
    labels = ["a", "b", "c"]
    if not train:
        return cat.BrickClassifier(net, {k: np.zeros(2) for k in labels}), sequences, labels
    result = net.train(sequences, max_epochs=1000)
    return cat.BrickClassifier(net, dict(zip(labels, result.pb))), sequences, labels


@pytest.fixture(scope="module")
def tiny():
    return _tiny_classifier()


def test_storage_recognition_and_retrieval_round_trip(tiny):
    classifier, sequences, labels = tiny
    for seq, label in zip(sequences, labels):
        answer = classifier.classify(seq)
        assert answer["label"] == label
        assert set(answer["distances"]) == set(labels) and len(answer["pb"]) == 2
        assert answer["recognition_steps"] >= 1
        assert min(answer["distances"], key=answer["distances"].get) == label
    # retrieval / imagery from the stored PB regenerates the stored sequence, not another one
    for index, (seq, label) in enumerate(zip(sequences, labels)):
        generated = classifier.network.generate(classifier.references[label], 14, seq[0])
        errors = np.mean((generated[None] - sequences) ** 2, axis=(1, 2))
        assert np.argmin(errors) == index and errors[index] < 0.02


def test_online_recognition_follows_the_stream(tiny):
    classifier, sequences, labels = tiny
    assert classifier.begin_episode(np.zeros(2)) == 0
    actions = [classifier.step(0.0, sample, k == 13, False) for k, sample in enumerate(sequences[1])]
    assert actions[:-1] == [0] * 13 and actions[-1] is None
    assert len(classifier.online_history) == 13  # one recognition per prefix of >= 2 samples
    assert classifier.latest["complete"] and classifier.latest["samples"] == 14
    assert classifier.latest["label"] == "b"
    with pytest.raises(RuntimeError):
        classifier.step(0.0, np.zeros(2), False, False)
    with pytest.raises(ValueError):
        classifier.begin_episode(np.array([np.nan, 0.0]))


def test_classifier_rejects_malformed_series(tiny):
    classifier, sequences, _ = tiny
    with pytest.raises(ValueError):
        classifier.classify(sequences[0][:13])
    bad = sequences[0].copy()
    bad[2, 1] = np.inf
    with pytest.raises(ValueError):
        classifier.classify(bad)


def test_classifier_state_dict_round_trip(tiny):
    classifier, sequences, labels = tiny
    state = classifier.state_dict()
    fresh, _, _ = _tiny_classifier(seed=5, train=False)  # other weights, nothing stored
    fresh.load_state_dict(state)
    for seq in sequences:
        a, b = classifier.classify(seq), fresh.classify(seq)
        assert a["label"] == b["label"]
        np.testing.assert_allclose(a["pb"], b["pb"])
    broken = dict(state)
    broken["reference_pbs"] = np.zeros((2, 2))
    with pytest.raises(ValueError):
        fresh.load_state_dict(broken)
    with pytest.raises(ValueError):
        fresh.load_state_dict({k: v for k, v in state.items() if k != "reference_pbs"})


def test_imagery_distance_compares_the_imagined_series(tiny):
    classifier, sequences, labels = tiny
    net, refs = classifier.network, classifier.references
    ref_pbs = np.stack([refs[k] for k in labels])
    firsts = sequences[:, 0]
    d = imagery.imagery_distances(net, ref_pbs, firsts, ref_pbs, firsts)
    assert d.shape == (3, 3)
    np.testing.assert_allclose(np.diag(d), 0.0, atol=1e-12)
    # by hand: generate both series, compare samples 1..13
    a, b = net.generate(ref_pbs[0], 14, firsts[0]), net.generate(ref_pbs[2], 14, firsts[2])
    assert d[0, 2] == pytest.approx(np.sqrt(np.sum((a[1:] - b[1:]) ** 2)))
    # recognised trials are labelled by the imagery of the stored PBs
    pbs = net.recognize_many(sequences).pb
    assert imagery.classify_by_imagery(net, pbs, firsts, refs, dict(zip(labels, firsts))) == labels
    with pytest.raises(ValueError, match="first input"):
        imagery.imagery_distances(net, ref_pbs, firsts[:2], ref_pbs, firsts)
    with pytest.raises(ValueError, match="same"):
        imagery.classify_by_imagery(net, pbs, firsts, refs, {"a": firsts[0]})


def test_classifier_with_the_imagery_distance(tiny):
    classifier, sequences, labels = tiny
    by_imagery = cat.BrickClassifier(classifier.network, classifier.references, cat.ClassifierConfig(distance="imagery"))
    np.testing.assert_array_equal(by_imagery.reference_first_inputs, classifier.network.stored_first_inputs)
    for seq, label in zip(sequences, labels):
        answer = by_imagery.classify(seq)
        pb = np.asarray(answer["pb"])[None]
        expected = imagery.imagery_distances(classifier.network, pb, seq[:1], by_imagery.reference_pbs,
                                             by_imagery.reference_first_inputs)[0]
        assert answer["label"] == label
        np.testing.assert_allclose([answer["distances"][k] for k in labels], expected)
    with pytest.raises(ValueError, match="first sample per reference"):
        cat.BrickClassifier(classifier.network, classifier.references, cat.ClassifierConfig(distance="imagery"),
                            reference_first_inputs=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="distance"):
        cat.ClassifierConfig(distance="cosine")


def recognised_noisy_copies(tiny, copies: int, seed: int):
    """`copies` noisy copies of each stored sequence, their labels, recognised PBs and first samples."""
    classifier, sequences, labels = tiny
    rng = np.random.default_rng(seed)
    trials = np.concatenate([sequences + 0.02 * rng.standard_normal(sequences.shape) for _ in range(copies)])
    return labels * copies, classifier.network.recognize_many(trials).pb, trials[:, 0]


def test_imagery_weights_are_the_inverse_spread_of_the_imagined_series(tiny):
    classifier, sequences, labels = tiny
    net = classifier.network
    names, pbs, firsts = recognised_noisy_copies(tiny, copies=4, seed=3)
    weights = imagery.imagery_weights(net, pbs, firsts, names)
    assert weights.shape == (13, 2) and weights.mean() == pytest.approx(1.0) and np.all(weights > 0)
    # by hand: variance of each imagined series around its label's mean imagined series
    imagined = net.generate(pbs, 14, firsts)[:, 1:]
    means = {k: imagined[np.asarray(names) == k].mean(axis=0) for k in labels}
    residual = imagined - np.stack([means[k] for k in names])
    inverse = 1 / (residual.var(axis=0) + 1e-6)
    np.testing.assert_allclose(weights, inverse / inverse.mean())
    # the weighted distance multiplies each squared difference by its weight
    ref_pbs = np.stack([classifier.references[k] for k in labels])
    d = imagery.imagery_distances(net, pbs[:2], firsts[:2], ref_pbs, sequences[:, 0], weights=weights)
    a, b = net.generate(pbs[1], 14, firsts[1]), net.generate(ref_pbs[2], 14, sequences[2, 0])
    assert d[1, 2] == pytest.approx(np.sqrt(np.sum((a[1:] - b[1:]) ** 2 * weights)))
    with pytest.raises(ValueError, match="imagery weights"):
        imagery.imagery_distances(net, pbs, firsts, ref_pbs, sequences[:, 0], weights=np.ones((14, 2)))
    with pytest.raises(ValueError, match="imagery weights"):
        imagery.imagery_distances(net, pbs, firsts, ref_pbs, sequences[:, 0], weights=-weights)
    with pytest.raises(ValueError, match="one label per PB"):
        imagery.imagery_weights(net, pbs, firsts, names[:-1])


def test_classifier_keeps_its_imagery_weights_in_its_state(tiny):
    classifier, sequences, labels = tiny
    weights = np.linspace(0.5, 1.5, 26).reshape(13, 2)
    weighted = cat.BrickClassifier(classifier.network, classifier.references, cat.ClassifierConfig(distance="imagery"),
                                   imagery_weights=weights)
    answer = weighted.classify(sequences[1])
    expected = imagery.imagery_distances(classifier.network, np.asarray(answer["pb"])[None], sequences[1][:1],
                                     weighted.reference_pbs, weighted.reference_first_inputs, weights=weights)[0]
    np.testing.assert_allclose([answer["distances"][k] for k in labels], expected)
    state = weighted.state_dict()
    fresh = cat.BrickClassifier(classifier.network, classifier.references, cat.ClassifierConfig(distance="imagery"))
    np.testing.assert_array_equal(fresh.imagery_weights, np.ones((13, 2)))
    fresh.load_state_dict(state)
    np.testing.assert_array_equal(fresh.imagery_weights, weights)
    del state["imagery_weights"]  # a state without weights: all 1, the unweighted distance
    fresh.load_state_dict(state)
    np.testing.assert_array_equal(fresh.imagery_weights, np.ones((13, 2)))
    with pytest.raises(ValueError, match="imagery weights"):
        cat.BrickClassifier(classifier.network, classifier.references, imagery_weights=np.ones((3, 2)))


def test_imagined_centroids_are_the_mean_imagined_series(tiny):
    classifier, sequences, labels = tiny
    net = classifier.network
    names, pbs, firsts = recognised_noisy_copies(tiny, copies=3, seed=4)
    centres = imagery.imagined_centroids(net, pbs, firsts, names)
    assert list(centres) == labels and centres[labels[0]].shape == (13, 2)
    mine = [i for i, k in enumerate(names) if k == labels[1]]
    by_hand = np.mean([net.generate(pbs[i], 14, firsts[i])[1:] for i in mine], axis=0)
    np.testing.assert_allclose(centres[labels[1]], by_hand)
    assert imagery.classify_by_imagined_centroids(net, pbs, firsts, centres) == names
    # a weight that counts only one sample and channel decides by that alone
    weights = np.full((13, 2), 1e-9)
    weights[5, 0] = 1.0
    imagined = net.generate(pbs, 14, firsts)[:, 1:]
    refs = np.stack([centres[k] for k in labels])
    expected = [labels[k] for k in np.argmin((imagined[:, None, 5, 0] - refs[None, :, 5, 0]) ** 2, axis=1)]
    assert imagery.classify_by_imagined_centroids(net, pbs, firsts, centres, weights) == expected
    with pytest.raises(ValueError, match="no category"):
        imagery.classify_by_imagined_centroids(net, pbs, firsts, {})
    with pytest.raises(ValueError, match="one label per PB"):
        imagery.imagined_centroids(net, pbs, firsts, names[:-1])


def _ledoit_wolf_by_hand(x: np.ndarray) -> tuple[np.ndarray, float]:
    """Ledoit & Wolf (2004) shrinkage towards mu * I for centred rows x (n, p), written out."""
    n, p = x.shape
    sample = x.T @ x / n
    mu = np.trace(sample) / p
    delta = np.sum((sample - mu * np.eye(p)) ** 2) / p  # ||S - mu I||^2, normalised by p
    beta = np.sum([np.sum((np.outer(r, r) - sample) ** 2) for r in x]) / n ** 2 / p
    shrinkage = min(beta, delta) / delta
    return (1 - shrinkage) * sample + shrinkage * mu * np.eye(p), shrinkage


def test_imagery_precision_is_the_shrunk_inverse_within_category_covariance(tiny):
    classifier, sequences, labels = tiny
    net = classifier.network
    names, pbs, firsts = recognised_noisy_copies(tiny, copies=4, seed=3)
    precision, shrinkage = imagery.imagery_precision(net, pbs, firsts, names)
    assert precision.shape == (26, 26) and 0 < shrinkage <= 1
    imagined = net.generate(pbs, 14, firsts)[:, 1:]
    means = {k: imagined[np.asarray(names) == k].mean(axis=0) for k in labels}
    residual = (imagined - np.stack([means[k] for k in names])).reshape(len(names), -1)
    covariance, by_hand = _ledoit_wolf_by_hand(residual - residual.mean(axis=0))
    assert shrinkage == pytest.approx(by_hand)
    np.testing.assert_allclose(precision @ (covariance + 1e-6 * np.eye(26)), np.eye(26), atol=1e-6)
    # the Mahalanobis form under a diagonal precision is the weighted distance
    weights = imagery.imagery_weights(net, pbs, firsts, names)
    ref_pbs = np.stack([classifier.references[k] for k in labels])
    np.testing.assert_allclose(
        imagery.imagery_distances(net, pbs, firsts, ref_pbs, sequences[:, 0], precision=np.diag(weights.reshape(-1))),
        imagery.imagery_distances(net, pbs, firsts, ref_pbs, sequences[:, 0], weights=weights))
    centres = imagery.imagined_centroids(net, pbs, firsts, names)
    d = imagery.imagery_distances(net, pbs, firsts, np.stack([classifier.references[k] for k in labels]),
                              sequences[:, 0], precision=precision)
    flat = imagined.reshape(len(names), -1)
    refs = net.generate(ref_pbs, 14, sequences[:, 0])[:, 1:].reshape(len(labels), -1)
    diff = flat[3] - refs[1]
    assert d[3, 1] == pytest.approx(np.sqrt(diff @ precision @ diff))
    assert imagery.classify_by_imagined_centroids(net, pbs, firsts, centres, precision=precision) == names
    with pytest.raises(ValueError, match="not both"):
        imagery.classify_by_imagined_centroids(net, pbs, firsts, centres, weights, precision)
    with pytest.raises(ValueError, match="symmetric"):
        imagery.classify_by_imagined_centroids(net, pbs, firsts, centres, precision=np.eye(25))
    with pytest.raises(ValueError, match="symmetric"):
        imagery.imagery_distances(net, pbs, firsts, ref_pbs, sequences[:, 0], precision=np.triu(np.ones((26, 26))))
    with pytest.raises(ValueError, match="one label per PB"):
        imagery.imagery_precision(net, pbs, firsts, names[:-1])


def test_pooled_ledoit_wolf_gaussian_categories_are_the_imagined_centroid_mahalanobis_rule(tiny):
    """Exp. 2's candidate machinery (fit_gaussian_categories) reproduces the rule it generalises: pooled,
    Ledoit-Wolf, unstandardised, on the imagined series = imagery_precision around imagined_centroids."""
    classifier, sequences, labels = tiny
    net = classifier.network
    names, pbs, firsts = recognised_noisy_copies(tiny, copies=4, seed=3)
    features = imagery.imagined_series_features(net, pbs, firsts)
    np.testing.assert_allclose(features, net.generate(pbs, 14, firsts)[:, 1:].reshape(len(pbs), -1))
    model = imagery.fit_gaussian_categories(features, names)
    precision, shrinkage = imagery.imagery_precision(net, pbs, firsts, names)
    centres = imagery.imagined_centroids(net, pbs, firsts, names)
    assert model.labels == tuple(centres) and model.shrinkage == pytest.approx((shrinkage,))
    for k, label in enumerate(model.labels):
        np.testing.assert_allclose(model.precisions[k], precision, rtol=1e-6, atol=1e-6 * np.abs(precision).max())
        np.testing.assert_allclose(model.means[k], centres[label].reshape(-1))
    noisy_names, noisy_pbs, noisy_firsts = recognised_noisy_copies(tiny, copies=2, seed=11)
    test_features = imagery.imagined_series_features(net, noisy_pbs, noisy_firsts)
    expected = imagery.classify_by_imagined_centroids(net, noisy_pbs, noisy_firsts, centres, precision=precision)
    assert imagery.classify_gaussian(test_features, model) == expected
    diff = test_features[2] - model.means[1]
    assert imagery.gaussian_scores(test_features, model)[2, 1] == pytest.approx(diff @ precision @ diff, rel=1e-6)


def _two_spreads(rng, n=200):
    """Category 'tight' around (0, 0) with sd 0.1, 'broad' around (2, 0) with sd 3."""
    tight = 0.1 * rng.standard_normal((n, 2))
    broad = np.array([2.0, 0.0]) + 3.0 * rng.standard_normal((n, 2))
    return np.vstack([tight, broad]), ["tight"] * n + ["broad"] * n


def test_per_category_gaussians_weigh_each_categorys_own_spread():
    x, names = _two_spreads(np.random.default_rng(0))
    pooled = imagery.fit_gaussian_categories(x, names)
    own = imagery.fit_gaussian_categories(x, names, pooled=False)
    probe = np.array([[0.8, 0.0], [0.02, -0.03]])  # 8 sd from 'tight', 0.4 sd from 'broad'; at 'tight'
    assert imagery.classify_gaussian(probe, pooled) == ["tight", "tight"]  # nearer mean under one spread
    assert imagery.classify_gaussian(probe, own) == ["broad", "tight"]
    assert len(own.shrinkage) == 2 and not np.allclose(own.precisions[0], own.precisions[1])
    # by hand: each category's Ledoit-Wolf covariance of its own centred trials, plus its log-determinant
    from sklearn.covariance import ledoit_wolf

    labels = np.asarray(names)
    for k, label in enumerate(own.labels):
        residual = x[labels == label] - x[labels == label].mean(axis=0)
        covariance = ledoit_wolf(residual)[0] + 1e-6 * np.eye(2)
        diff = probe[0] - x[labels == label].mean(axis=0)
        assert imagery.gaussian_scores(probe, own)[0, k] == pytest.approx(
            diff @ np.linalg.inv(covariance) @ diff + np.linalg.slogdet(covariance)[1])


def test_oas_and_standardised_gaussian_categories():
    from sklearn.covariance import oas

    rng = np.random.default_rng(1)
    x, names = _two_spreads(rng, n=30)
    x = np.hstack([x, 1000.0 * rng.standard_normal((60, 1))])  # a third value in other units
    labels = np.asarray(names)
    means = np.stack([x[labels == k].mean(axis=0) for k in ("tight", "broad")])
    residual = x - means[(labels == "broad").astype(int)]
    model = imagery.fit_gaussian_categories(x, names, estimator="oas", standardise=True)
    np.testing.assert_allclose(model.scale, np.sqrt(residual.var(axis=0) + 1e-6))
    np.testing.assert_allclose(model.means, means / model.scale)
    covariance, shrinkage = oas(residual / model.scale)
    assert model.shrinkage == pytest.approx((shrinkage,))
    np.testing.assert_allclose(model.precisions[0], np.linalg.inv(covariance + 1e-6 * np.eye(3)))
    # standardised, a value's units do not matter: the labels stay when it is rescaled
    rescaled = x * np.array([1.0, 1.0, 1e-3])
    again = imagery.fit_gaussian_categories(rescaled, names, estimator="oas", standardise=True)
    assert imagery.classify_gaussian(rescaled, again) == imagery.classify_gaussian(x, model)
    with pytest.raises(ValueError, match="estimator"):
        imagery.fit_gaussian_categories(x, names, estimator="empirical")
    with pytest.raises(ValueError, match="one label per"):
        imagery.fit_gaussian_categories(x, names[:-1])
    with pytest.raises(ValueError, match="values"):
        imagery.gaussian_scores(x[:, :2], model)
