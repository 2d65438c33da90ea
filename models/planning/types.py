"""What a grasp planner takes and returns: the input contract, the one error type, and ranked grasps.

Both planning modes (planar GQ-CNN and 6-DoF VAE + evaluator) return :class:`PlannedGrasps`. Frames and units
follow DESIGN.md: the camera frame is OpenCV (x right, y down, z forward), ``pose`` is ``T_cam_grasp`` (gripper
frame: x = closing axis, z = approach), lengths in metres, angles in radians.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

__all__ = ["PlanningError", "PlannedGrasps", "PlanningMode", "GraspDict", "check_inputs"]

PlanningMode = Literal["planar", "6dof", "random"]

GraspDict = dict[str, float | list[list[float]]]


class PlanningError(ValueError):
    """Bad planner input (image, intrinsics, mask, checkpoint) or a scene without a graspable object.

    The message names the argument or file and what was expected.
    """


@dataclass(frozen=True)
class PlannedGrasps:
    """Grasps in one depth image, best first.

    Attributes:
        u: (N,) grasp-centre column, px.
        v: (N,) grasp-centre row, px.
        angle: (N,) angle of the closing axis in the image, rad, from +u towards +v, in [-pi/2, pi/2).
        depth: (N,) depth of the grasp centre along camera z, m.
        width: (N,) jaw opening needed (distance between the contacts), m.
        quality: (N,) predicted probability of success in [0, 1] (NaN where the scorer could not score).
        pose: (N, 4, 4) float64 ``T_cam_grasp``.
        mode: Which planner made them ("planar", "6dof" or "random").
    """

    u: np.ndarray
    v: np.ndarray
    angle: np.ndarray
    depth: np.ndarray
    width: np.ndarray
    quality: np.ndarray
    pose: np.ndarray
    mode: PlanningMode = "planar"

    def __post_init__(self) -> None:
        n = len(self.u)
        for name in ("v", "angle", "depth", "width", "quality"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"PlannedGrasps.{name}: expected shape ({n},), got {np.shape(getattr(self, name))}")
        if np.shape(self.pose) != (n, 4, 4):
            raise ValueError(f"PlannedGrasps.pose: expected shape ({n}, 4, 4), got {np.shape(self.pose)}")

    def __len__(self) -> int:
        return len(self.u)

    def __getitem__(self, index: int | slice | np.ndarray) -> PlannedGrasps:
        """Rows picked by an integer, slice, index array or boolean mask (always a PlannedGrasps)."""
        idx = np.atleast_1d(np.arange(len(self))[index])
        return PlannedGrasps(
            u=self.u[idx], v=self.v[idx], angle=self.angle[idx], depth=self.depth[idx], width=self.width[idx],
            quality=self.quality[idx], pose=self.pose[idx], mode=self.mode,
        )

    def __iter__(self) -> Iterator[PlannedGrasps]:
        return (self[i] for i in range(len(self)))

    @property
    def centers(self) -> np.ndarray:
        """(N, 2) grasp centres (u, v), px."""
        return np.stack([self.u, self.v], axis=1)

    def sorted(self) -> PlannedGrasps:
        """A copy ordered by decreasing quality (NaN last; ties keep their order)."""
        key = np.where(np.isnan(self.quality), -np.inf, self.quality)
        return self[np.argsort(-key, kind="stable")]

    def to_dicts(self) -> list[GraspDict]:
        """One JSON-able dict per grasp: u, v, angle, depth, width, quality (NaN -> None) and the 4x4 pose."""
        out: list[GraspDict] = []
        for i in range(len(self)):
            q = float(self.quality[i])
            out.append({
                "u": float(self.u[i]), "v": float(self.v[i]), "angle": float(self.angle[i]),
                "depth": float(self.depth[i]), "width": float(self.width[i]), "quality": None if np.isnan(q) else q,
                "pose": np.asarray(self.pose[i], dtype=float).tolist(),
            })
        return out

    @staticmethod
    def empty(mode: PlanningMode = "planar") -> PlannedGrasps:
        z = np.zeros(0)
        return PlannedGrasps(u=z, v=z, angle=z, depth=z, width=z, quality=z, pose=np.zeros((0, 4, 4)), mode=mode)


def check_inputs(depth: Any, K: Any, mask: Any = None, top_k: Any = 1, *, max_depth: float = 20.0
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Validate planner inputs and return clean copies.

    Contract (each violation raises :class:`PlanningError` naming the argument):
        depth: a 2-D float array (H, W >= 8), metres; 0 or NaN = no reading (DESIGN.md); +-inf or negative
            values are errors, as are integer images (millimetres? divide by 1000), an image with no valid
            reading, and readings beyond ``max_depth`` (probably millimetres).
        K: (3, 3) finite, fx, fy > 0, last row (0, 0, 1), principal point inside the image.
        mask: None or (H, W) bool / integer (non-zero = object) covering at least one valid reading.
        top_k: integer >= 1.

    Returns:
        depth (H, W) float32 with missing readings as 0, K (3, 3) float64, mask (H, W) bool or None.
    """
    if not isinstance(depth, np.ndarray):
        raise PlanningError(f"depth: expected a numpy array (H, W) of metres, got {type(depth).__name__}")
    if depth.ndim != 2:
        raise PlanningError(f"depth: expected a 2-D (H, W) image, got shape {depth.shape}")
    if min(depth.shape) < 8:
        raise PlanningError(f"depth: image too small ({depth.shape[0]} x {depth.shape[1]}), expected >= 8 x 8")
    if not np.issubdtype(depth.dtype, np.floating):
        hint = " (millimetres? divide by 1000)" if np.issubdtype(depth.dtype, np.integer) else ""
        raise PlanningError(f"depth: expected float metres, got dtype {depth.dtype}{hint}")
    d = depth.astype(np.float32)
    if np.isinf(d).any():
        raise PlanningError("depth: contains +-inf (use 0 or NaN for pixels without a reading)")
    missing = np.isnan(d)
    d[missing] = 0.0
    if (d < 0).any():
        raise PlanningError(f"depth: contains negative values (min {float(d.min()):.4g}); expected metres >= 0")
    valid = d > 0
    if not valid.any():
        raise PlanningError("depth: no valid reading (every pixel is 0 or NaN)")
    if float(d.max()) > max_depth:
        raise PlanningError(f"depth: readings up to {float(d.max()):.4g} exceed {max_depth} m; expected metres "
                            f"(millimetres? divide by 1000)")
    try:
        Km = np.asarray(K, dtype=np.float64)
    except (TypeError, ValueError):
        raise PlanningError(f"K: expected a (3, 3) numeric intrinsics matrix, got {K!r}") from None
    if Km.shape != (3, 3):
        raise PlanningError(f"K: expected a (3, 3) intrinsics matrix, got shape {Km.shape}")
    if not np.isfinite(Km).all():
        raise PlanningError("K: contains NaN or inf")
    if not (Km[0, 0] > 0 and Km[1, 1] > 0):
        raise PlanningError(f"K: focal lengths must be positive, got fx={Km[0, 0]}, fy={Km[1, 1]}")
    if not np.allclose(Km[2], [0.0, 0.0, 1.0]):
        raise PlanningError(f"K: last row must be [0, 0, 1], got {Km[2].tolist()}")
    h, w = d.shape
    if not (0 <= Km[0, 2] <= w - 1 and 0 <= Km[1, 2] <= h - 1):
        raise PlanningError(f"K: principal point ({Km[0, 2]:g}, {Km[1, 2]:g}) lies outside the {w} x {h} image "
                            f"(intrinsics for another image size?)")
    m = None
    if mask is not None:
        if not isinstance(mask, np.ndarray):
            raise PlanningError(f"mask: expected a numpy array (H, W), got {type(mask).__name__}")
        if mask.shape != d.shape:
            raise PlanningError(f"mask: expected shape {d.shape} matching depth, got {mask.shape}")
        if not (mask.dtype == bool or np.issubdtype(mask.dtype, np.integer)):
            raise PlanningError(f"mask: expected bool or integer (non-zero = object), got dtype {mask.dtype}")
        m = mask.astype(bool)
        if not (m & valid).any():
            raise PlanningError("mask: covers no pixel with a valid depth reading")
    if isinstance(top_k, bool) or not isinstance(top_k, (int, np.integer)) or top_k < 1:
        raise PlanningError(f"top_k: expected an integer >= 1, got {top_k!r}")
    return d, Km, m
