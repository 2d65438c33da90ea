"""Cloud and pose geometry shared by 6-DoF training and inference: centring, resampling, batched transforms.

Sits under both sides of :mod:`models.sixdof`: the inference path (sampler, evaluator) and the training path
(data, losses) import these pure helpers from here, so inference never imports training code.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["centre_cloud", "resample_points", "transform_points"]


def centre_cloud(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Subtract the mean: (P, 3) -> centred (P, 3) and the mean (3,) (same dtype)."""
    mean = points.mean(axis=0)
    return points - mean, mean


def resample_points(points: np.ndarray, num: int, rng: np.random.Generator) -> np.ndarray:
    """``num`` rows of ``points`` (P, 3), in their original order: all of them when P == num, a random subset when
    P > num, all rows followed by random repeats when P < num (no draw at all when P == num)."""
    P = len(points)
    if P == num:
        return points.copy()
    if P > num:
        idx = np.sort(rng.choice(P, size=num, replace=False))
    else:
        idx = np.concatenate([np.arange(P), rng.integers(P, size=num - P)])
    return points[idx]


def transform_points(R: torch.Tensor, t: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """``R p + t`` for batches of poses.

    Args:
        R: (..., 3, 3) rotations.
        t: (..., 3) translations.
        points: (..., K, 3) points in the local frame.

    Returns:
        (..., K, 3) points in the parent frame.
    """
    return points @ R.transpose(-1, -2) + t.unsqueeze(-2)
