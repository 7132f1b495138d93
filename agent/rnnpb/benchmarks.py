"""The artificial sequences of Ch. 5 (pure functions, arrays out) and a rotation read-out.

* `sin_sinc`: Eq. 5.9-5.10, T = 11 samples on [-pi, pi), for Table 5.2.
* `rotating_eight`: Eq. 5.8, a figure eight rotated by theta, t = 0 .. length-1 (Fig. 5.2).
* `fitted_rotation`: the angle that best rotates the theta = 0 eight onto a 2-D sequence
  (least squares / orthogonal Procrustes), to read off which rotation a generated sequence shows.
"""

from __future__ import annotations

import numpy as np


def sin_sinc(length: int = 11) -> np.ndarray:
    """(2, length, 1): x = sin(t) (Eq. 5.9) and x = sin(3t) sin(t) / (2 t^2) - 0.5 (Eq. 5.10)."""
    if length < 2:
        raise ValueError("length must be >= 2")
    t = -np.pi + 2 * np.pi * np.arange(length) / length
    with np.errstate(divide="ignore", invalid="ignore"):
        sinc = np.where(t == 0, 1.5, np.sin(3 * t) * np.sin(t) / (2 * t**2)) - 0.5  # limit 3/2 at t = 0
    return np.stack([np.sin(t), sinc])[:, :, None]


def _unrotated_eight(length: int) -> np.ndarray:
    t = np.arange(length)
    return 0.5 * np.stack([np.sin(np.pi * t / 6), np.cos(np.pi * t / 12)], axis=1)


def rotating_eight(theta_deg: float, length: int = 25) -> np.ndarray:
    """(length, 2): Eq. 5.8, 0.5 * R(theta) (sin(pi t / 6), cos(pi t / 12))."""
    if length < 2:
        raise ValueError("length must be >= 2")
    theta = np.deg2rad(theta_deg)
    rotation = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    return _unrotated_eight(length) @ rotation.T


def fitted_rotation(sequence: np.ndarray) -> float:
    """Angle in degrees, in [0, 360), of the rotation R minimising |R e - sequence|^2 (e = Eq. 5.8, theta 0)."""
    seq = np.asarray(sequence, dtype=np.float64)
    if seq.ndim != 2 or seq.shape[1] != 2:
        raise ValueError(f"sequence must have shape (T, 2), got {seq.shape}")
    base = _unrotated_eight(seq.shape[0])
    cross = np.sum(base[:, 0] * seq[:, 1] - base[:, 1] * seq[:, 0])
    dot = np.sum(base[:, 0] * seq[:, 0] + base[:, 1] * seq[:, 1])
    return float(np.degrees(np.arctan2(cross, dot)) % 360.0)
