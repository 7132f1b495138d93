"""Feature units started on real views (beyond the thesis): spherical k-means prototypes.

The thesis starts the docking network's feature weights W at random; `DockingAgent.init_features_from_views`
starts them on prototypes of views rendered over the start region instead (docs/results.md, issue 3
follow-up 2). Pure: arrays in, arrays out.
"""

from __future__ import annotations

import numpy as np


def mirror_input(I: np.ndarray, width: int) -> np.ndarray:
    """The flat image I (rows of `width` pixels, row by row) mirrored left-right."""
    return I.reshape(-1, width)[:, ::-1].reshape(-1)


def view_prototypes(views: np.ndarray, k: int, rng: np.random.Generator, iterations: int = 20) -> np.ndarray:
    """k non-negative unit-length prototypes of `views` by spherical k-means (beyond the thesis).

    Views are scaled to length 1 (all-zero views are dropped), seeded by k-means++ on the cosine
    distance 1 - cos, then each prototype is moved to the normalised mean of the views it wins
    (largest cosine, i.e. the unit that would win the softmax of Eq. 3.2 for that view). A
    prototype that wins no view keeps its place. Returns (m, n_inputs) with m = min(k, number of
    distinct non-zero views).
    """
    views = np.asarray(views, dtype=np.float64)
    if views.ndim != 2 or not np.isfinite(views).all() or (views < 0).any():
        raise ValueError("views must be a finite, non-negative 2-D array (one view per row)")
    if int(k) < 1 or int(iterations) < 0:
        raise ValueError(f"k must be >= 1 and iterations >= 0, got {k}, {iterations}")
    norms = np.linalg.norm(views, axis=1)
    unit = np.unique(views[norms > 0] / norms[norms > 0, None], axis=0)
    if unit.shape[0] == 0:
        raise ValueError("views are all zero: nothing to build prototypes from")
    k = min(int(k), unit.shape[0])
    chosen = [int(rng.integers(unit.shape[0]))]
    distance = 1.0 - unit @ unit[chosen[0]]
    for _ in range(1, k):  # k-means++: next seed drawn in proportion to the squared distance
        weights = np.maximum(distance, 0.0) ** 2
        chosen.append(int(rng.choice(unit.shape[0], p=weights / weights.sum())) if weights.sum() > 0
                      else int(rng.integers(unit.shape[0])))
        distance = np.minimum(distance, 1.0 - unit @ unit[chosen[-1]])
    prototypes = unit[chosen].copy()
    for _ in range(int(iterations)):
        winner = np.argmax(unit @ prototypes.T, axis=1)
        for j in range(k):
            members = unit[winner == j]
            if members.shape[0]:
                mean = members.sum(axis=0)
                prototypes[j] = mean / np.linalg.norm(mean)
    return prototypes
