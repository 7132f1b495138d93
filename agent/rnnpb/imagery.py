"""The imagery distance and its relatives (beyond the thesis; Ch. 6 imagery used to compare PBs). Pure.

Two PB vectors are compared through what the network imagines for them: the series it generates
in closed loop with the PB clamped (`RNNPB.generate`), from a given first sample, over samples
1 .. length - 1. Used by the brick categorization (agent/categorization.py, docs/bricks.md), where the
learned PB map is very uneven (circle and star prototypes ~0.02 apart, a trial's PB scattering
0.05-0.1), so a step in PB space means very different things in different places; the imagined
series measure it in sensor units. The squared differences can be weighted per sample and
channel (`imagery_weights`, a diagonal Mahalanobis distance) or put under a full precision matrix
(`imagery_precision`, Ledoit-Wolf). `network` is an agent.rnnpb.RNNPB.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

SERIES_LENGTH = 14  # default length: a brick trial (Sec. 5.3.1)


def imagery_distances(
    network, pbs: np.ndarray, first_inputs: np.ndarray, reference_pbs: np.ndarray,
    reference_first_inputs: np.ndarray, length: int = SERIES_LENGTH, weights: np.ndarray | None = None,
    precision: np.ndarray | None = None,
) -> np.ndarray:
    """(N, K) distances between what `network` (an agent.rnnpb.RNNPB) imagines for each PB and for
    each reference PB: the root of the summed squared difference of the closed-loop series
    generated from them, over the generated samples 1 .. length - 1 (sample 0 is the given start).

    pbs (N, B) with first_inputs (N, I): each trial's recognised PB and its own first sample;
    reference_pbs (K, B) with reference_first_inputs (K, I): a category's PB (stored prototype PB or
    centroid) and the first sample of that category's series.
    weights (length - 1, I), optional: each squared difference is multiplied by the weight of its
    sample and channel before summing (see imagery_weights); None = all 1.
    precision ((length - 1) * I, (length - 1) * I), optional, instead of weights: the squared
    distance is the Mahalanobis form under it (see imagery_precision); weights = a diagonal precision.
    """
    pbs, refs = np.atleast_2d(np.asarray(pbs, dtype=np.float64)), np.atleast_2d(np.asarray(reference_pbs, dtype=np.float64))
    firsts = np.atleast_2d(np.asarray(first_inputs, dtype=np.float64))
    ref_firsts = np.atleast_2d(np.asarray(reference_first_inputs, dtype=np.float64))
    if len(pbs) != len(firsts) or len(refs) != len(ref_firsts):
        raise ValueError("need one first input per PB and per reference PB")
    if length < 2:
        raise ValueError("length must be >= 2 (a first sample and one imagined sample)")
    imagined = network.generate(pbs, length, firsts)[:, 1:]  # (N, length - 1, I)
    expected = network.generate(refs, length, ref_firsts)[:, 1:]  # (K, length - 1, I)
    return np.sqrt(_squared_distances(imagined, expected, weights, precision))


def _squared_distances(imagined: np.ndarray, centres: np.ndarray, weights, precision) -> np.ndarray:
    """(N, K) weighted squared differences (or squared Mahalanobis distances under `precision`)
    between imagined series (N, L, I) and centres (K, L, I)."""
    if weights is not None and precision is not None:
        raise ValueError("give imagery weights or an imagery precision, not both")
    diff = imagined[:, None] - centres[None]  # (N, K, L, I)
    if precision is not None:
        flat = diff.reshape(diff.shape[0], diff.shape[1], -1)
        p = check_imagery_precision(precision, flat.shape[2])
        return np.einsum("nkd,de,nke->nk", flat, p, flat)
    w = np.ones(imagined.shape[1:]) if weights is None else check_imagery_weights(weights, imagined.shape[1:])
    return (diff ** 2 * w).sum(axis=(2, 3))


def check_imagery_weights(weights, shape: tuple[int, ...]) -> np.ndarray:
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != tuple(shape) or not np.all(np.isfinite(w)) or not np.all(w > 0):
        raise ValueError(f"imagery weights must be positive and finite with shape {tuple(shape)}, got {w.shape}")
    return w


def check_imagery_precision(precision, size: int) -> np.ndarray:
    p = np.asarray(precision, dtype=np.float64)
    if p.shape != (size, size) or not np.all(np.isfinite(p)) or not np.allclose(p, p.T):
        raise ValueError(f"an imagery precision must be a finite symmetric ({size}, {size}) matrix, got {p.shape}")
    return p


def _imagined_residuals(network, pbs, first_inputs, labels, length: int) -> np.ndarray:
    """(N, length - 1, I): each trial's imagined series minus its category's mean imagined series."""
    pbs, labels = np.atleast_2d(np.asarray(pbs, dtype=np.float64)), np.asarray(labels)
    if len(pbs) != len(labels) or len(pbs) < 2:
        raise ValueError("need one label per PB, and at least two PBs")
    imagined = network.generate(pbs, length, np.atleast_2d(np.asarray(first_inputs, dtype=np.float64)))[:, 1:]
    residual = imagined.copy()
    for label in np.unique(labels):
        residual[labels == label] -= imagined[labels == label].mean(axis=0)
    return residual


def imagery_precision(network, pbs: np.ndarray, first_inputs: np.ndarray, labels: Sequence[str],
                      length: int = SERIES_LENGTH, floor: float = 1e-6) -> tuple[np.ndarray, float]:
    """The full-covariance generalisation of imagery_weights (beyond the thesis): the inverse of the
    pooled within-category covariance of the imagined series (flattened: (length - 1) * I values),
    and the Ledoit-Wolf shrinkage used to estimate it (sklearn.covariance.ledoit_wolf: the sample
    covariance shrunk towards a multiple of the identity by the intensity that minimises the
    expected squared error, so nothing is tuned; 26 values from 80 trials need some shrinkage).

    Why full: the series imagined for a category come from a 2-PB family, so they scatter along a
    few directions correlated across samples (the PB directions); a diagonal weighting counts such
    a direction once for every sample it moves, a full covariance once. (That the network fits the
    trials of the categories Exp. 2 never stored ~15x worse than the stored ones was measured by a
    scratch script: not reproducible in the repo; no command reports the per-category fit.)
    `floor` is added to the diagonal (as in imagery_weights), so that categories of one trial each
    still give a precision.
    Returns (precision, shrinkage).
    """
    from sklearn.covariance import ledoit_wolf

    residual = _imagined_residuals(network, pbs, first_inputs, labels, length)
    covariance, shrinkage = ledoit_wolf(residual.reshape(len(residual), -1))
    return np.linalg.inv(covariance + floor * np.eye(len(covariance))), float(shrinkage)


def imagery_weights(network, pbs: np.ndarray, first_inputs: np.ndarray, labels: Sequence[str],
                    length: int = SERIES_LENGTH, floor: float = 1e-6) -> np.ndarray:
    """(length - 1, I) inverse variance of the imagined series around their category's mean, per
    sample and channel (beyond the thesis). Each trial's series is imagined from its recognised
    PB (closed-loop generation from its first sample); the variance, pooled over categories, is
    how much the imagination of one category scatters at that sample, so weighting the imagery
    distance by its inverse (a diagonal Mahalanobis distance) lets the few samples that tell the
    shapes apart (vision is 3x less noisy than proprioception, and some of its samples 3x less
    than others: `imagery_weights_closed_loop` in the categorize-exp1.json of `enact experiment
    categorize --exp 1`) count for what they are worth. `floor` keeps a sample that never varies finite.
    Normalised to mean 1, so that the distances stay on the scale of the unweighted ones.
    """
    residual = _imagined_residuals(network, pbs, first_inputs, labels, length)
    inverse = 1.0 / (residual.var(axis=0) + floor)
    return inverse / inverse.mean()


def classify_by_imagery(
    network, pbs: np.ndarray, first_inputs: np.ndarray, references: Mapping[str, np.ndarray],
    reference_first_inputs: Mapping[str, np.ndarray], length: int = SERIES_LENGTH, weights: np.ndarray | None = None,
    precision: np.ndarray | None = None,
) -> list[str]:
    """Label of each PB by the smallest (weighted / Mahalanobis) imagery distance (see imagery_distances)."""
    if not references or set(references) != set(reference_first_inputs):
        raise ValueError("references and reference_first_inputs need the same, non-empty labels")
    labels = list(references)
    d = imagery_distances(network, pbs, first_inputs, np.stack([references[k] for k in labels]),
                          np.stack([reference_first_inputs[k] for k in labels]), length, weights, precision)
    return [labels[k] for k in np.argmin(d, axis=1)]


def imagined_centroids(network, pbs: np.ndarray, first_inputs: np.ndarray, labels: Sequence[str],
                       length: int = SERIES_LENGTH) -> dict[str, np.ndarray]:
    """label -> (length - 1, I) mean of the series imagined from its trials' PBs (each from its own
    first sample), samples 1 .. length - 1: the centre of a category in imagination space (beyond
    the thesis). Under the (weighted) squared imagery distance the mean imagined series is the
    point nearest to all of a category's imaginations, as the mean PB is under the Euclidean PB
    distance; the series imagined from the mean PB is not, because the PB-to-sensation map is
    nonlinear."""
    pbs, labels = np.atleast_2d(np.asarray(pbs, dtype=np.float64)), np.asarray(labels)
    if len(pbs) != len(labels):
        raise ValueError("one label per PB needed")
    imagined = network.generate(pbs, length, np.atleast_2d(np.asarray(first_inputs, dtype=np.float64)))[:, 1:]
    return {str(k): imagined[labels == k].mean(axis=0) for k in dict.fromkeys(labels.tolist())}


def classify_by_imagined_centroids(network, pbs: np.ndarray, first_inputs: np.ndarray,
                                   centres: Mapping[str, np.ndarray], weights: np.ndarray | None = None,
                                   precision: np.ndarray | None = None) -> list[str]:
    """Label of each PB whose imagined series (from its first input) is nearest, by the (weighted)
    squared difference or the Mahalanobis distance under `precision` (imagery_precision), to a
    category's mean imagined series (imagined_centroids)."""
    if not centres:
        raise ValueError("no category centres to classify against")
    labels = list(centres)
    refs = np.stack([np.asarray(centres[k], dtype=np.float64) for k in labels])  # (K, length - 1, I)
    pbs = np.atleast_2d(np.asarray(pbs, dtype=np.float64))
    imagined = network.generate(pbs, refs.shape[1] + 1, np.atleast_2d(np.asarray(first_inputs, dtype=np.float64)))[:, 1:]
    d = _squared_distances(imagined, refs, weights, precision)
    return [labels[k] for k in np.argmin(d, axis=1)]


# --- Gaussian categories on feature vectors (Exp. 2's candidate rules, docs/notes/2026-12-25-exp2-rule.md) ---

COVARIANCE_ESTIMATORS = ("ledoit_wolf", "oas")


def imagined_series_features(network, pbs: np.ndarray, first_inputs: np.ndarray,
                             length: int = SERIES_LENGTH) -> np.ndarray:
    """(N, (length - 1) * I): each PB's imagined series (closed loop from its first input), samples
    1 .. length - 1, flattened sample by sample (the layout imagery_precision uses)."""
    pbs = np.atleast_2d(np.asarray(pbs, dtype=np.float64))
    imagined = network.generate(pbs, length, np.atleast_2d(np.asarray(first_inputs, dtype=np.float64)))[:, 1:]
    return imagined.reshape(len(pbs), -1)


@dataclass(frozen=True)
class GaussianCategories:
    """A Gaussian per category on feature vectors: fit_gaussian_categories, classify_gaussian."""

    labels: tuple[str, ...]
    means: np.ndarray  # (K, D), of the scaled features
    precisions: np.ndarray  # (K, D, D); all K the same when pooled
    log_determinants: np.ndarray  # (K,) of each covariance; 0 when pooled (the same for every category)
    scale: np.ndarray  # (D,) every feature is divided by this first (1 unless standardised)
    shrinkage: tuple[float, ...]  # the covariance estimator's shrinkage (one, or one per category)


def _shrunk_covariance(residual: np.ndarray, estimator: str) -> tuple[np.ndarray, float]:
    from sklearn.covariance import ledoit_wolf, oas

    if estimator not in COVARIANCE_ESTIMATORS:
        raise ValueError(f"unknown covariance estimator {estimator!r}; one of {COVARIANCE_ESTIMATORS}")
    covariance, shrinkage = (ledoit_wolf if estimator == "ledoit_wolf" else oas)(residual)
    return covariance, float(shrinkage)


def fit_gaussian_categories(features: np.ndarray, labels: Sequence[str], estimator: str = "ledoit_wolf",
                            pooled: bool = True, standardise: bool = False, floor: float = 1e-6) -> GaussianCategories:
    """Each category's mean feature vector and a shrunk covariance of the features around it (beyond
    the thesis): pooled over the categories (a linear discriminant: the nearest mean under one
    Mahalanobis distance), or one per category (quadratic: each category's own spread, with the
    log-determinant of its covariance added, the Gaussian log-likelihood up to constants).

    estimator: "ledoit_wolf" or "oas" (sklearn.covariance), the shrinkage towards a multiple of the
    identity computed from the data, nothing tuned. standardise: divide every feature first by its
    pooled within-category standard deviation (so features in different units, e.g. PB values
    beside sensor values, meet the shrinkage target alike). `floor` is added to every covariance's
    diagonal (and to the variances when standardising), as in imagery_precision.
    With pooled=True, estimator="ledoit_wolf" and standardise=False on imagined_series_features this
    is imagery_precision and classify_by_imagined_centroids(..., precision=...)."""
    x, labels = np.atleast_2d(np.asarray(features, dtype=np.float64)), np.asarray(labels).astype(str)
    if len(x) != len(labels) or len(x) < 2:
        raise ValueError("need one label per feature vector, and at least two vectors")
    names = tuple(dict.fromkeys(labels.tolist()))
    index = np.array([names.index(k) for k in labels])

    def residuals(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        means = np.stack([values[index == k].mean(axis=0) for k in range(len(names))])
        return means, values - means[index]

    scale = np.sqrt(residuals(x)[1].var(axis=0) + floor) if standardise else np.ones(x.shape[1])
    means, residual = residuals(x / scale)
    eye = floor * np.eye(x.shape[1])
    if pooled:
        covariance, shrinkage = _shrunk_covariance(residual, estimator)
        precision = np.linalg.inv(covariance + eye)
        return GaussianCategories(names, means, np.stack([precision] * len(names)), np.zeros(len(names)), scale,
                                  (shrinkage,))
    precisions, log_dets, shrinkages = [], [], []
    for k in range(len(names)):
        covariance, shrinkage = _shrunk_covariance(residual[index == k], estimator)
        precisions.append(np.linalg.inv(covariance + eye))
        log_dets.append(np.linalg.slogdet(covariance + eye)[1])
        shrinkages.append(shrinkage)
    return GaussianCategories(names, means, np.stack(precisions), np.array(log_dets), scale, tuple(shrinkages))


def gaussian_scores(features: np.ndarray, model: GaussianCategories) -> np.ndarray:
    """(N, K): the squared Mahalanobis distance of each feature vector to each category's mean under
    that category's precision, plus the log-determinant of its covariance (0 when pooled)."""
    x = np.atleast_2d(np.asarray(features, dtype=np.float64))
    if x.shape[1] != model.means.shape[1]:
        raise ValueError(f"features have {x.shape[1]} values, the categories {model.means.shape[1]}")
    z = x / model.scale
    diff = z[:, None] - model.means[None]  # (N, K, D)
    return np.einsum("nkd,kde,nke->nk", diff, model.precisions, diff) + model.log_determinants[None]


def classify_gaussian(features: np.ndarray, model: GaussianCategories) -> list[str]:
    """Label of each feature vector by the smallest gaussian_scores."""
    return [model.labels[k] for k in np.argmin(gaussian_scores(features, model), axis=1)]
