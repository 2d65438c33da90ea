"""Grasp-set metrics of the 6-DoF sampler evaluation (pure numpy, no plotting).

* :func:`rotation_angle`: geodesic angle between gripper orientations, optionally treating the 180-degree jaw
  flip (rotation by pi about the approach axis) as the same grasp;
* :func:`coverage_matrix`: which reference grasps are matched by which samples (centre distance and angle);
* :func:`success_coverage_curve`: success rate and coverage of the samples kept at each score threshold;
* :func:`pool_curves`: pool per-cloud curves (success pooled over samples, coverage averaged over clouds);
* :func:`curve_area`: area under the success-coverage curve (6-DoF GraspNet's figure summarised in one number).

Undefined values are NaN, never 0 (success of an empty selection; coverage of a cloud with no reference grasp).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["rotation_angle", "coverage_matrix", "Curve", "success_coverage_curve", "pool_curves", "curve_area",
           "finite_or_none"]

_FLIP = np.diag([-1.0, -1.0, 1.0])


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray, flip_symmetric: bool = True) -> np.ndarray:
    """Angles between every pair of rotations, rad.

    Args:
        R_a: (A, 3, 3); R_b: (B, 3, 3).
        flip_symmetric: Also compare with ``R_b`` flipped about its z axis and keep the smaller angle.

    Returns:
        (A, B) angles in [0, pi].
    """
    rel = np.einsum("aji,bjk->abik", R_a, R_b)  # R_a^T R_b
    tr = np.trace(rel, axis1=-2, axis2=-1)
    ang = np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))
    if flip_symmetric:
        tr_f = -rel[..., 0, 0] - rel[..., 1, 1] + rel[..., 2, 2]  # trace(R_a^T R_b diag(-1, -1, 1))
        ang = np.minimum(ang, np.arccos(np.clip((tr_f - 1.0) / 2.0, -1.0, 1.0)))
    return ang


def coverage_matrix(T_ref: np.ndarray, T_samples: np.ndarray, max_distance: float, max_angle: float,
                    flip_symmetric: bool = True) -> np.ndarray:
    """Which reference grasps each sample matches.

    Args:
        T_ref: (G, 4, 4) reference (e.g. labelled positive) grasps.
        T_samples: (N, 4, 4) sampled grasps, same frame.
        max_distance: Largest centre distance, m.
        max_angle: Largest orientation angle, rad.

    Returns:
        (G, N) bool.
    """
    if len(T_ref) == 0 or len(T_samples) == 0:
        return np.zeros((len(T_ref), len(T_samples)), dtype=bool)
    d = np.linalg.norm(T_ref[:, None, :3, 3] - T_samples[None, :, :3, 3], axis=-1)
    close = d <= max_distance
    ang = rotation_angle(T_ref[:, :3, :3], T_samples[:, :3, :3], flip_symmetric)
    return close & (ang <= max_angle)


@dataclass(frozen=True)
class Curve:
    """Success and coverage of the samples with ``score >= threshold``, one entry per threshold.

    Attributes:
        thresholds: (T,) score thresholds.
        kept: (T,) number of samples kept.
        successes: (T,) successful samples among them.
        success: (T,) success rate (NaN where nothing is kept).
        coverage: (T,) fraction of reference grasps matched by a kept sample (NaN without reference grasps).
        num_samples: Samples in total.
    """

    thresholds: np.ndarray
    kept: np.ndarray
    successes: np.ndarray
    success: np.ndarray
    coverage: np.ndarray
    num_samples: int

    def to_json(self) -> dict:
        return {"thresholds": self.thresholds.tolist(), "kept": self.kept.tolist(),
                "successes": self.successes.tolist(), "success": _nan_list(self.success),
                "coverage": _nan_list(self.coverage), "num_samples": self.num_samples}


def _nan_list(a: np.ndarray) -> list:
    return [None if not np.isfinite(x) else float(x) for x in np.asarray(a, dtype=float)]


def success_coverage_curve(score: np.ndarray, success: np.ndarray, covers: np.ndarray,
                           thresholds: Sequence[float]) -> Curve:
    """Success rate and coverage over score thresholds for one grasp set.

    Args:
        score: (N,) evaluator scores.
        success: (N,) bool (or NaN-free 0/1) success of each sample.
        covers: (G, N) bool from :func:`coverage_matrix`.
        thresholds: (T,) thresholds (kept: ``score >= threshold``).
    """
    score = np.asarray(score, dtype=float)
    success = np.asarray(success, dtype=bool)
    thr = np.asarray(thresholds, dtype=float)
    if score.shape != success.shape or covers.shape[1:] != score.shape:
        raise ValueError(f"score {score.shape}, success {success.shape} and covers {covers.shape} disagree")
    keep = score[None, :] >= thr[:, None]  # (T, N)
    kept = keep.sum(1)
    succ = (keep & success[None]).sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(kept > 0, succ / np.maximum(kept, 1), np.nan)
    G = covers.shape[0]
    if G:
        cov = (covers[None, :, :] & keep[:, None, :]).any(-1).mean(-1)
    else:
        cov = np.full(len(thr), np.nan)
    return Curve(thr, kept, succ, rate, cov, int(len(score)))


def pool_curves(curves: Sequence[Curve]) -> Curve:
    """Pool per-cloud curves over the same thresholds: success over all kept samples, mean coverage over clouds."""
    if not curves:
        raise ValueError("pool_curves: expected at least one curve")
    thr = curves[0].thresholds
    kept = np.sum([c.kept for c in curves], axis=0)
    succ = np.sum([c.successes for c in curves], axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(kept > 0, succ / np.maximum(kept, 1), np.nan)
    covs = np.array([c.coverage for c in curves])
    valid = np.isfinite(covs)
    with np.errstate(invalid="ignore"):
        cov = np.where(valid.any(0), np.nansum(covs, 0) / np.maximum(valid.sum(0), 1), np.nan)
    return Curve(thr, kept, succ, rate, cov, int(sum(c.num_samples for c in curves)))


def curve_area(curve: Curve) -> float:
    """Area under success (y) against coverage (x), over coverage from 0 to the curve's largest coverage.

    The thresholds' points with finite success and coverage are sorted by coverage and joined by straight lines
    (trapezoids); left of the smallest coverage the curve is held at that point's success (a stricter threshold
    would keep fewer samples; their success is taken as the strictest measured one). A method that covers
    everything with every kept sample successful scores 1; one that covers nothing scores 0. NaN when no point is
    defined.

    Args:
        curve: A per-cloud or pooled curve.

    Returns:
        The area in [0, 1].
    """
    c, s = np.asarray(curve.coverage, dtype=float), np.asarray(curve.success, dtype=float)
    ok = np.isfinite(c) & np.isfinite(s)
    if not ok.any():
        return float("nan")
    order = np.lexsort((-s[ok], c[ok]))  # by coverage; ties: the higher success first
    x = np.concatenate([[0.0], c[ok][order]])
    y = np.concatenate([[s[ok][order][0]], s[ok][order]])
    return float(np.sum(np.diff(x) * (y[1:] + y[:-1]) / 2.0))


def finite_or_none(x: float) -> float | None:
    """``float(x)``, or None for NaN / inf (JSON reports write no NaN)."""
    return float(x) if np.isfinite(x) else None
