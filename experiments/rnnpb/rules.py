"""Helpers of `enact experiment categorize` (experiments/rnnpb/categorization.py): error tables,
the closed-loop twin of a network, batched de-noising (Ch. 6), Exp. 2's labelling rules."""

from __future__ import annotations

from typing import Any

import numpy as np


def _denoise(net, pbs: np.ndarray, first_inputs: np.ndarray | None = None, rule: str = "pb"):
    """Ch. 6 de-noising, batched: RNNPB.denoise for series already recognised (their PBs given):
    the nearest stored sequence (by PB, or by imagery distance from each series' first sample),
    regenerated in closed loop from its stored PB."""
    index, _ = net.nearest_stored(pbs, first_inputs, 14, rule)
    clean = net.generate(net.stored_pb[index], 14, net.stored_first_inputs[index])
    return index, clean


def _closed_loop_twin(net):
    """The same trained network, recognising in closed loop (agent/rnnpb/recognition.py)."""
    from dataclasses import replace

    from agent.rnnpb import RNNPB

    twin = RNNPB(replace(net.config, recognition_closed_loop=True))
    twin.load_state_dict(net.state_dict())
    return twin


def _errors(predictions: dict[str, dict[str, list[str]]], true) -> dict[str, dict[str, float]]:
    from agent.categorization import error_rate

    return {mode: {rule: error_rate(p, true) for rule, p in rules.items()} for mode, rules in predictions.items()}


def _wrong(predicted, true) -> list[dict[str, Any]]:
    return [{"trial": i, "true": str(t), "predicted": p} for i, (p, t) in enumerate(zip(predicted, true)) if p != t]


def _mse(a, b) -> float:
    return float(np.mean((np.asarray(a) - np.asarray(b)) ** 2))


def _denoise_scores(net, pbs, series, true, rule: str, labels, clean_of) -> dict[str, float]:
    """Share of series de-noised to their own stored sequence, and the MSE to the clean one."""
    index, clean = _denoise(net, pbs, series[:, 0], rule)
    return {"accuracy": float(np.mean([labels[i] == t for i, t in zip(index, true)])),
            "mse_noisy": float(np.mean([_mse(s, clean_of[t]) for s, t in zip(series, true)])),
            "mse_denoised": float(np.mean([_mse(c, clean_of[t]) for c, t in zip(clean, true)]))}


# Exp. 2's candidate rules (docs/notes/2026-12-25-exp2-rule.md), all fitted on the training trials: name ->
# what it is. The first is the rule chosen before (2026-12-18); `--exp2-rule` picks "ours" among them.
EXP2_CANDIDATES = {
    "imagined_centroid_mahalanobis": "C0: Mahalanobis distance to the mean imagined series, pooled Ledoit-Wolf "
                                     "covariance of the imagined series",
    "imagined_centroid_mahalanobis_oas": "C1: C0 with the OAS shrinkage instead of Ledoit-Wolf",
    "imagined_centroid_gaussian": "C2: a Ledoit-Wolf covariance per category, with its log-determinant "
                                  "(quadratic discriminant on the imagined series)",
    "imagined_pb_mahalanobis": "C3: C0 on the imagined series and the PB, each value standardised",
    "imagined_observed_mahalanobis": "C4: C0 on the imagined series and the observed series, each value "
                                     "standardised",
}

# Chosen on the dev recordings (docs/notes/2026-12-25-exp2-rule.md): C4 erred 7 times in 400 dev trials, C0 9
DEFAULT_EXP2_RULE = "imagined_observed_mahalanobis"

def _exp2_candidates(net, true, fit_pbs, fit_series, subject, subject_series) -> dict[str, list[str]]:
    """The labels of the trials `subject` (their PBs; their series `subject_series`) by candidates C1-C4,
    every category fitted on the training trials (PBs fit_pbs, series fit_series, labels true)."""
    from agent.rnnpb.imagery import classify_gaussian, fit_gaussian_categories, imagined_series_features

    fit_imagined = imagined_series_features(net, fit_pbs, fit_series[:, 0], fit_series.shape[1])
    imagined = imagined_series_features(net, subject, subject_series[:, 0], fit_series.shape[1])
    features = {"imagined": (fit_imagined, imagined),
                "pb": (np.hstack([fit_imagined, fit_pbs]), np.hstack([imagined, subject])),
                "observed": (np.hstack([fit_imagined, fit_series[:, 1:].reshape(len(fit_series), -1)]),
                             np.hstack([imagined, subject_series[:, 1:].reshape(len(subject_series), -1)]))}
    settings = {"imagined_centroid_mahalanobis_oas": ("imagined", {"estimator": "oas"}),
                "imagined_centroid_gaussian": ("imagined", {"pooled": False}),
                "imagined_pb_mahalanobis": ("pb", {"standardise": True}),
                "imagined_observed_mahalanobis": ("observed", {"standardise": True})}
    labels = {}
    for name, (kind, options) in settings.items():
        fit, test = features[kind]
        labels[name] = classify_gaussian(test, fit_gaussian_categories(fit, true, **options))
    return labels


def _exp2_rules(net, true, firsts, subject, subject_firsts, p, keep, fit_series=None,
                subject_series=None) -> tuple[dict[str, list[str]], float]:
    """Exp. 2: label the PBs `subject` (first samples `subject_firsts`) by every rule, against the
    centres (centroid PBs, mean first samples, mean imagined series) and the imagery weights /
    precision of the trials in `keep` (their PBs p[keep], labels true[keep]); with the series of the
    training trials (fit_series, all of them) and of the subjects, also by the candidates C1-C4
    (EXP2_CANDIDATES). Returns the labels per rule and the Ledoit-Wolf shrinkage of the precision."""
    from agent.categorization import centroids, classify_nearest
    from agent.rnnpb.imagery import classify_by_imagery, classify_by_imagined_centroids, imagery_precision, imagery_weights, imagined_centroids

    centres = centroids(p[keep], true[keep])
    starts = {k: firsts[keep & (true == k)].mean(axis=0) for k in centres}
    weights = imagery_weights(net, p[keep], firsts[keep], true[keep])
    precision, shrinkage = imagery_precision(net, p[keep], firsts[keep], true[keep])
    imagined = imagined_centroids(net, p[keep], firsts[keep], true[keep])
    labels = {"pb_distance": classify_nearest(subject, centres),
              "imagery": classify_by_imagery(net, subject, subject_firsts, centres, starts),
              "imagery_weighted": classify_by_imagery(net, subject, subject_firsts, centres, starts, weights=weights),
              "imagined_centroid_weighted": classify_by_imagined_centroids(net, subject, subject_firsts, imagined,
                                                                           weights),
              "imagined_centroid_mahalanobis": classify_by_imagined_centroids(net, subject, subject_firsts, imagined,
                                                                              precision=precision)}
    if fit_series is not None and subject_series is not None:
        labels.update(_exp2_candidates(net, true[keep], p[keep], fit_series[keep], subject, subject_series))
    return labels, shrinkage
