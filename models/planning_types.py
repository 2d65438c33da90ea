"""What a grasp planner returns: ranked grasps as a struct of arrays, plus the planner's one error type.

Both planning modes (planar GQ-CNN and 6-DoF VAE + evaluator) return :class:`PlannedGrasps`. Frames and units
follow DESIGN.md: the camera frame is OpenCV (x right, y down, z forward), ``pose`` is ``T_cam_grasp`` (gripper
frame: x = closing axis, z = approach), lengths in metres, angles in radians.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np

__all__ = ["PlanningError", "PlannedGrasps", "PlanningMode", "GraspDict"]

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
