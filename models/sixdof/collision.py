"""Gripper collision checks of 6-DoF grasps against an observed cloud and a table plane (vectorised numpy).

Used by the 6-DoF planning order (:mod:`models.sixdof.sampler` ``GraspSampler6DoF.plan``) and the planner: the
jaws stand at the opening the physics check executes, and the boxes are swept back along the approach.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np

from dataset_gen.gripper import GripperSpec

__all__ = ["CollisionCheckConfig", "executed_opening", "swept_boxes", "box_points", "in_shadow", "collision_free",
           "collision_tests", "clear_of", "COLLISION_TESTS"]

COLLISION_TESTS = ("table", "points", "structure", "shadow")
"""The tests of :func:`collision_tests`, in the order :func:`collision_free` applies them."""

_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)


@dataclass(frozen=True)
class CollisionCheckConfig:
    """How a grasp's gripper is checked against the scene (match the physics protocol that executes it).

    Attributes:
        opening: Jaw opening on the approach: "max" (fully open; ``PhysicsConfig.opening`` default) or "width"
            (``width + open_margin``, capped at the gripper's ``max_opening``).
        open_margin: Opening beyond the grasp width with ``opening: width``, m (``PhysicsConfig.open_margin``).
        approach_offset: The boxes are swept this far back along the approach axis (the physics check's
            ``pregrasp_offset``), m; 0 checks the final pose only.
        table_clearance: Every swept-box corner must stay at least this high above the table plane, m (negative:
            tolerate that much penetration).
        max_inside: A grasp collides with the cloud when more than this many points lie inside its swept boxes.
        margin: The boxes grow by this much on every side for the cloud test, m.
        structure_margin: ... and by this much more against the scene's structure points (bin and tray walls, the
            robot, specks: whatever the scene model does not take for an object; ``collision_free(structure=)``), m:
            a wall is thin and mostly seen edge-on, so a palm that only grazes its unseen inner face holds none of
            its observed points (5 of 5 wall hits of the 6-DoF policy
            in the bin benchmark before 2026-12-24 were such grazes; with 4 mm each holds 29-237 of them).
        shadow_margin: With a depth image (``collision_free(depth=, K=)``): a grasp collides when a point of its
            swept boxes lies more than this far behind the observed surface on its camera ray (inside an object, or
            in the space an object hides), m. None: no depth test.
        shadow_grid: Points per box along its x, y, z for that test.
    """

    opening: Literal["max", "width"] = "max"
    open_margin: float = 0.01
    approach_offset: float = 0.05
    table_clearance: float = 0.0
    max_inside: int = 0
    margin: float = 0.0
    structure_margin: float = 0.004
    shadow_margin: float | None = 0.01
    shadow_grid: tuple[int, int, int] = (3, 3, 8)

    def __post_init__(self) -> None:
        if self.shadow_margin is not None and self.shadow_margin < 0 or min(self.shadow_grid) < 1:
            raise ValueError(f"collision: shadow_margin >= 0 (or null) and shadow_grid >= 1 expected, got {self}")
        if self.opening not in ("max", "width"):
            raise ValueError(f"collision.opening: expected 'max' or 'width', got {self.opening!r}")
        if min(self.open_margin, self.approach_offset, self.margin, self.structure_margin, self.max_inside) < 0:
            raise ValueError(f"collision: open_margin, approach_offset, margin, structure_margin and max_inside must "
                             f"be >= 0, got {self}")


def executed_opening(width: np.ndarray, gripper: GripperSpec, cfg: CollisionCheckConfig) -> np.ndarray:
    """Jaw opening (N,) m the physics check executes for grasps of widths (N,) m (NaN width: fully open)."""
    w = np.asarray(width, dtype=float).reshape(-1)
    if cfg.opening == "max":
        return np.full(len(w), gripper.max_opening)
    o = np.where(np.isfinite(w), w + cfg.open_margin, gripper.max_opening)
    return np.clip(o, gripper.min_opening, gripper.max_opening)


def swept_boxes(opening: np.ndarray, gripper: GripperSpec, approach_offset: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Gripper-frame boxes of N grasps, swept back by ``approach_offset`` along -z (the approach starts there).

    Args:
        opening: (N,) jaw openings, m.
        gripper: Gripper (``collision_boxes`` at each opening).
        approach_offset: Sweep length, m.

    Returns:
        half extents (N, 3, 3) and centres (N, 3, 3), m, for [left finger, right finger, palm].
    """
    ext, cen = gripper.collision_boxes(gripper.max_opening)
    n = len(opening)
    half = np.broadcast_to(ext / 2.0, (n, 3, 3)).copy()
    centre = np.broadcast_to(cen, (n, 3, 3)).copy()
    t = gripper.finger_thickness
    centre[:, 0, 0] = -np.asarray(opening) / 2 - t / 2
    centre[:, 1, 0] = np.asarray(opening) / 2 + t / 2
    half[:, :, 2] += approach_offset / 2.0
    centre[:, :, 2] -= approach_offset / 2.0
    return half, centre


@lru_cache(maxsize=8)
def _unit_grid(grid: tuple[int, ...]) -> np.ndarray:
    axes = [np.linspace(-1.0, 1.0, g) if g > 1 else np.zeros(1) for g in grid]
    unit = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)  # (G, 3) in [-1, 1]^3
    unit.setflags(write=False)
    return unit


def box_points(half: np.ndarray, centre: np.ndarray, grid: tuple[int, int, int]) -> np.ndarray:
    """Grid points filling boxes (N, B, 3) half extents / centres: (N, B * gx * gy * gz, 3), same frame."""
    pts = centre[:, :, None, :] + half[:, :, None, :] * _unit_grid(tuple(int(g) for g in grid))[None, None]
    return pts.reshape(len(half), -1, 3)


def _rotate(local: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Points (N, G, 3) of each grasp's frame into the outer frame: R_n p + t_n (N, G, 3)."""
    return np.matmul(local, R.transpose(0, 2, 1)) + t[:, None, :]


def _count_inside(points: np.ndarray, R: np.ndarray, t: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Per grasp, how many of the float32 points (P, 3) lie in any of its boxes [lo, hi] (N, B, 3) (grasp frame).

    The points go into each grasp's frame as float32 ``R^T (p - t)``; the box tests then run on one contiguous
    (N, P) array per axis (a reduction over a trailing axis of 3 is ten times slower in numpy).
    """
    n, p = len(t), len(points)
    t32 = t.astype(np.float32)
    rel = (points.reshape(1, -1) - np.tile(t32, (1, p))).reshape(n, p, 3)  # points[None] - t[:, None], long loops
    local = np.matmul(rel, R.astype(np.float32))  # (N, P, 3): R^T (p - t)
    axes = [np.ascontiguousarray(local[..., a]) for a in range(3)]
    inside = np.zeros((n, p), dtype=bool)
    for b in range(lo.shape[1]):
        box = (axes[0] >= lo[:, b, 0, None]) & (axes[0] <= hi[:, b, 0, None])
        for a in (1, 2):
            box &= axes[a] >= lo[:, b, a, None]
            box &= axes[a] <= hi[:, b, a, None]
        inside |= box
    return np.count_nonzero(inside, axis=1)


def in_shadow(points: np.ndarray, depth: np.ndarray, K: np.ndarray, margin: float) -> np.ndarray:
    """Which camera-frame points (..., 3) lie more than ``margin`` behind the observed depth on their pixel.

    Points outside the image, in front of the camera plane or on pixels without a reading (0, NaN, inf) count as
    free: only what the camera saw blocks a point.
    """
    depth = np.asarray(depth, dtype=np.float32)
    h, w = depth.shape
    z = points[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.rint((K[0, 0] * points[..., 0] + K[0, 1] * points[..., 1]) / z + K[0, 2])  # skew included
        v = np.rint(K[1, 1] * points[..., 1] / z + K[1, 2])
    valid = (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    d = np.full(z.shape, np.nan, dtype=np.float32)
    d[valid] = depth[v[valid].astype(int), u[valid].astype(int)]
    with np.errstate(invalid="ignore"):
        return valid & np.isfinite(d) & (d > 0) & (z > d + margin)


def collision_free(T: np.ndarray, width: np.ndarray, gripper: GripperSpec, cfg: CollisionCheckConfig, *,
                   points: np.ndarray | None = None, plane_normal: np.ndarray | None = None,
                   plane_offset: float = 0.0, depth: np.ndarray | None = None, K: np.ndarray | None = None,
                   structure: np.ndarray | None = None) -> np.ndarray:
    """Which grasps keep their swept gripper boxes clear of the cloud and above the table plane.

    Args:
        T: (N, 4, 4) grasp poses (gripper frame: x closing, z approach), in the frame of the points and plane.
        width: (N,) grasp widths, m (only used with ``cfg.opening == "width"``).
        gripper: Gripper.
        cfg: Opening, sweep and tolerances.
        points: (P, 3) observed points (None: no cloud test).
        plane_normal: (3,) unit normal of the table plane ``n . p + offset = 0``, pointing to the free side
            (None: no table test).
        plane_offset: Offset of that plane, m.
        depth: (H, W) depth image, m, and ``K`` (3, 3) its intrinsics, with ``T`` in that camera's frame: the
            shadow test of ``cfg.shadow_margin`` (None: none). Points below the table plane are left to the plane
            test (the table is what a camera sees behind them).
        structure: (S, 3) observed points of the scene's structure (container walls, the robot, specks), tested as
            ``points`` are with the boxes grown by ``cfg.structure_margin`` more; ``max_inside`` bounds both counts
            together (None: none).

    Returns:
        (N,) bool, True = clear.
    """
    blocked = collision_tests(T, width, gripper, cfg, points=points, plane_normal=plane_normal,
                              plane_offset=plane_offset, depth=depth, K=K, structure=structure)
    return clear_of(blocked, len(np.reshape(T, (-1, 4, 4))))


def clear_of(blocked: dict[str, np.ndarray], n: int) -> np.ndarray:
    """(n,) bool: the grasps no test of :func:`collision_tests`'s result ``blocked`` blocks (all, when none ran)."""
    return ~np.any(list(blocked.values()), axis=0) if blocked else np.ones(n, dtype=bool)


def collision_tests(T: np.ndarray, width: np.ndarray, gripper: GripperSpec, cfg: CollisionCheckConfig, *,
                    points: np.ndarray | None = None, plane_normal: np.ndarray | None = None,
                    plane_offset: float = 0.0, depth: np.ndarray | None = None, K: np.ndarray | None = None,
                    structure: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """:func:`collision_free`'s tests one by one: ``{test: (N,) bool, True = blocked by it}`` for each test that
    runs (its arguments given), named as in :data:`COLLISION_TESTS`: ``table`` (a swept-box corner below the
    plane), ``points`` / ``structure`` (the observed cloud's / structure's points inside the boxes; with both,
    ``max_inside`` bounds their sum: ``points`` is then blocked by the cloud's own count, ``structure`` by the sum
    where the cloud alone does not block), ``shadow`` (a box point in space the depth image hides). A grasp is clear
    when no test blocks it. Arguments as :func:`collision_free`'s."""
    T = np.asarray(T, dtype=float).reshape(-1, 4, 4)
    n = len(T)
    out: dict[str, np.ndarray] = {}
    if n == 0:
        return out
    half, centre = swept_boxes(executed_opening(width, gripper, cfg), gripper, cfg.approach_offset)
    R, t = T[:, :3, :3], T[:, :3, 3]
    if plane_normal is not None:
        corners = centre[:, :, None, :] + half[:, :, None, :] * _SIGNS[None, None]  # (N, 3, 8, 3) gripper frame
        height = _rotate(corners.reshape(n, -1, 3), R, t) @ np.asarray(plane_normal, dtype=float) + float(plane_offset)
        out["table"] = height.min(axis=1) < cfg.table_clearance
    inside = np.zeros(n, dtype=np.int64)  # points in the boxes: the object's and the structure's together
    for cloud, grow, name in ((points, cfg.margin, "points"), (structure, cfg.margin + cfg.structure_margin,
                                                                  "structure")):
        if cloud is None or not len(cloud):
            continue
        pts = np.ascontiguousarray(cloud, dtype=np.float32)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"collision_free: {name} must be (P, 3), got shape {pts.shape}")
        lo = (centre - half - grow).astype(np.float32)
        hi = (centre + half + grow).astype(np.float32)
        before = out.get("points", np.zeros(n, dtype=bool))
        inside += _count_inside(pts, R, t, lo, hi)
        out[name] = (inside > cfg.max_inside) & ~before if name == "structure" else inside > cfg.max_inside
    if depth is not None and K is not None and cfg.shadow_margin is not None:
        local = box_points(half, centre, cfg.shadow_grid)  # (N, G, 3) gripper frame
        cam = _rotate(local, R, t)
        hidden = in_shadow(cam, depth, np.asarray(K, dtype=float), cfg.shadow_margin)
        if plane_normal is not None:  # under the table: the plane test's business, not an occlusion
            hidden &= cam @ np.asarray(plane_normal, dtype=float) + float(plane_offset) > cfg.shadow_margin
        out["shadow"] = hidden.any(axis=1)
    return out
