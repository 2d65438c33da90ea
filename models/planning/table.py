"""The table plane and single-object segmentation of a depth image: RANSAC plane fit, heights above it, the blob.

Planning stage 1 (:mod:`models.planning.segmentation` builds the multi-object scene on it; the image sampler caps
grasp depths with the plane). Camera frame OpenCV, metres; depth float32 HxW, 0/NaN = no reading.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from dataset_gen.camera import back_project, pixel_rays

__all__ = ["SegmentationConfig", "Plane", "Segmentation", "fit_table_plane", "plane_depth", "plane_heights",
           "segment_object"]


@dataclass(frozen=True)
class SegmentationConfig:
    """How the object is separated from the table.

    Attributes:
        plane_points: Valid pixels (randomly chosen) used to fit the table plane.
        ransac_iters: RANSAC plane hypotheses.
        ransac_threshold: Inlier distance to the plane, m.
        height_threshold: Pixels higher than this above the plane belong to the object, m.
        min_object_pixels: A blob smaller than this is no object.
        min_plane_inliers: Fraction of the sampled points the plane must explain to count as a table.
        drop_border: Scene segmentation (:func:`models.planning.segmentation.segment_objects`) drops components
            touching the image border (a robot's own arm in an overhead view; objects cut by the frame).
        border_px: Width of that border, px.
        split_depth_jump: Scene segmentation cuts the pixels above the table where the depth jumps by more than this
            between neighbours (objects lying on or against each other become separate objects), m; 0 = off (the
            default: on 4 packed and 4 pile scenes of random_urdfs 100-139, 1 cm split some piles but gave 29
            components for 19 packed objects, 2-4 cm split little; see docs/predict.md).
        min_inside_fraction: A component with less than this fraction of its pixels inside the ROI / workspace is
            dropped whole (the rest keep their inside part).
        mask_min_height: With a given mask and a fitted plane, mask pixels lower than this above the table are
            dropped (a mask bleeding onto the table), m; 0 = off.
    """

    plane_points: int = 3000
    ransac_iters: int = 64
    ransac_threshold: float = 0.004
    height_threshold: float = 0.006
    min_object_pixels: int = 40
    min_plane_inliers: float = 0.2
    drop_border: bool = True
    border_px: int = 2
    split_depth_jump: float = 0.0
    min_inside_fraction: float = 0.5
    mask_min_height: float = 0.0


@dataclass(frozen=True)
class Plane:
    """Plane ``normal . p + offset = 0`` in the camera frame; the camera lies on the positive side.

    Attributes:
        normal: (3,) unit normal pointing towards the camera.
        offset: Signed distance of the camera centre from the plane, m (> 0).
        inlier_fraction: Fraction of the fitted points within the RANSAC threshold.
    """

    normal: np.ndarray
    offset: float
    inlier_fraction: float

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed height of (..., 3) camera-frame points above the plane, m."""
        return points @ self.normal + self.offset


@dataclass(frozen=True)
class Segmentation:
    """The object's pixels and the table plane (None when no plane could be fitted)."""

    mask: np.ndarray
    plane: Plane | None


def _plane_from_points(p: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane (unit normal, offset) through (P, 3) points."""
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    n = vt[2]
    return n, float(-n @ c)


def fit_table_plane(points: np.ndarray, rng: np.random.Generator, cfg: SegmentationConfig = SegmentationConfig()
                    ) -> Plane | None:
    """The dominant plane through camera-frame points: vectorised RANSAC, then least squares on the inliers.

    Args:
        points: (P, 3) camera-frame points, m (P >= 3).
        rng: Random generator for the hypotheses.
        cfg: RANSAC settings.

    Returns:
        The plane with its normal towards the camera, or None if no plane explains
        ``cfg.min_plane_inliers`` of the points.
    """
    p = np.asarray(points, dtype=float)
    if len(p) < 3:
        return None
    idx = rng.integers(0, len(p), size=(cfg.ransac_iters, 3))
    a, b, c = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12
    if not np.any(ok):
        return None
    n = n[ok] / norm[ok, None]
    d = -np.einsum("ij,ij->i", n, a[ok])
    # (P, hypotheses) residuals by broadcasting (a tall-skinny BLAS matmul is slower when threads contend)
    inliers = np.abs(p[:, :1] * n[:, 0] + p[:, 1:2] * n[:, 1] + p[:, 2:] * n[:, 2] + d) < cfg.ransac_threshold
    best = int(np.argmax(inliers.sum(axis=0)))
    mask = inliers[:, best]
    for _ in range(2):  # refine: least squares on the inliers, then re-select the inliers
        if mask.sum() < 3:
            return None
        normal, offset = _plane_from_points(p[mask])
        mask = np.abs(p @ normal + offset) < cfg.ransac_threshold
    frac = float(mask.mean())
    if frac < cfg.min_plane_inliers:
        return None
    if offset < 0:
        normal, offset = -normal, -offset
    return Plane(normal=normal, offset=float(offset), inlier_fraction=frac)


def plane_depth(plane: Plane, rays: np.ndarray) -> np.ndarray:
    """Depth (camera z, m) where rays (..., 3) of the form (x/z, y/z, 1) meet the plane (inf if never)."""
    denom = rays @ plane.normal
    with np.errstate(divide="ignore", invalid="ignore"):
        z = -plane.offset / denom
    return np.where((denom < 0) & np.isfinite(z), z, np.inf)


def _largest_component(mask: np.ndarray) -> np.ndarray:
    """The largest 8-connected blob of a uint8/bool mask (labelling only its bounding box, for speed)."""
    m = mask.astype(np.uint8)
    x, y, w, h = cv2.boundingRect(m)
    out = np.zeros(mask.shape, dtype=bool)
    if w == 0 or h == 0:
        return out
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m[y:y + h, x:x + w], connectivity=8)
    if n > 1:
        best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        out[y:y + h, x:x + w] = labels == best
    return out


def plane_heights(depth: np.ndarray, K: np.ndarray, plane: Plane) -> np.ndarray:
    """(H, W) float32 height of every pixel's surface point above the plane, m (NaN where no reading)."""
    h, w = depth.shape
    n = plane.normal.astype(np.float32)
    d = np.asarray(depth, dtype=np.float32)
    if K[0, 1] == 0.0:  # separable in u and v: two float32 vectors instead of an (H, W, 3) ray image
        cu = ((np.arange(w, dtype=np.float32) - np.float32(K[0, 2])) / np.float32(K[0, 0]) * n[0])[None, :]
        cv = ((np.arange(h, dtype=np.float32) - np.float32(K[1, 2])) / np.float32(K[1, 1]) * n[1] + n[2])[:, None]
        ray_n = cu + cv
    else:
        ray_n = (pixel_rays((h, w), K) @ plane.normal).astype(np.float32)
    with np.errstate(invalid="ignore"):
        out = d * ray_n + np.float32(plane.offset)
    return np.where(d > 0, out, np.float32(np.nan))


def segment_object(depth: np.ndarray, K: np.ndarray, rng: np.random.Generator, *, mask: np.ndarray | None = None,
                   cfg: SegmentationConfig = SegmentationConfig(), all_components: bool = False) -> Segmentation:
    """Find the object's pixels and the table plane.

    Args:
        depth: (H, W) float depth, m; 0 or NaN = no reading.
        K: (3, 3) intrinsics.
        rng: Random generator (plane hypotheses, point subset).
        mask: Optional (H, W) bool object mask; the plane is then fitted to the pixels outside it.
        cfg: Segmentation settings.
        all_components: Return every (opened) pixel above the table, not only the largest blob.

    Returns:
        The object mask (valid-depth pixels only; empty when nothing rises above the table) and the plane.
    """
    d = np.nan_to_num(np.asarray(depth, dtype=np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    valid = d > 0
    pts_mask = valid if mask is None else valid & ~mask
    # a random subset of the candidate pixels (with replacement: drawing is O(subset), not O(image))
    flat = np.flatnonzero(pts_mask[::2, ::2])
    plane = None
    if len(flat) >= 3:
        pick = flat[rng.integers(0, len(flat), size=min(cfg.plane_points, len(flat)))]
        vv, uu = np.divmod(pick, (d.shape[1] + 1) // 2)
        vv, uu = 2 * vv, 2 * uu
        z = d[vv, uu].astype(float)
        x, y = back_project(uu, vv, K)
        pts = np.stack([x * z, y * z, z], axis=1)
        plane = fit_table_plane(pts, rng, cfg)
    if mask is not None:
        return Segmentation(mask=np.asarray(mask, dtype=bool) & valid, plane=plane)
    if plane is None:
        return Segmentation(mask=np.zeros(d.shape, dtype=bool), plane=None)
    with np.errstate(invalid="ignore"):
        above = (plane_heights(d, K, plane) > cfg.height_threshold).astype(np.uint8)
    above = cv2.morphologyEx(above, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    if all_components:
        return Segmentation(mask=above.astype(bool), plane=plane)
    obj = _largest_component(above)
    if obj.sum() < cfg.min_object_pixels:
        obj[:] = False
    return Segmentation(mask=obj, plane=plane)
