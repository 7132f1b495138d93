"""Prototypes, nearest-PB classification, centroids and the baselines' feature prep (agent/categorize.py)."""

import numpy as np
import pytest

from agent import categorize as cat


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
    pred = cat.baseline_predictions(np.stack([protos[k] for k in names]), names, series, seed=0)
    assert cat.error_rate(pred["svc"], labels) == 0.0
    assert len(pred["mlp"]) == len(labels)
