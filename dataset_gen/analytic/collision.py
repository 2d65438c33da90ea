"""Gripper-object (and gripper-table) collision along the approach, vectorised over grasps.

The gripper is its :meth:`GripperSpec.collision_boxes` at the open width (two fingers and the palm,
axis-aligned in the gripper frame). The approach moves the gripper from the pregrasp pose, ``approach_distance``
back along its -z, to the grasp; because that motion is a translation along the boxes' own z axis, the volume
each box sweeps is exactly a box, longer along z, so the whole approach is tested at once without stepping.

Tests (all deterministic):
    * object points inside a swept box: the mesh vertices plus a barycentric grid of surface points with
      sub-triangle edges of at most ``surface_spacing`` (default sqrt(3)/2 x the thinnest box side), so every
      surface point is within spacing / sqrt(3) of a sample and a box whose cut through the surface holds a
      disc of radius half its thinnest side always contains a sample;
    * the leading corners of the swept boxes (their +z face, which meets the object first) inside the mesh
      (first ray hit on a back face), which catches corner pokes between surface points;
    * with a table pose ``T_table_obj``: any swept-box corner below the table plane z = 0 (plus a margin).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh

from dataset_gen.analytic.contacts import RayBackend, as_poses, mesh_of, ray_caster
from dataset_gen.grasps import GraspError
from dataset_gen.gripper import GripperSpec

__all__ = ["CollisionConfig", "CollisionChecker", "in_collision", "surface_points", "swept_boxes"]

_CHUNK_POINTS = 1 << 20  # grasps x points per block


@dataclass(frozen=True)
class CollisionConfig:
    """Collision test settings (metres).

    Attributes:
        approach_distance: Pregrasp offset back along the gripper's -z; 0 tests the grasp pose only.
        margin: Boxes inflated by this on every side.
        surface_spacing: Largest edge of the surface sample grid (None: sqrt(3)/2 x the thinnest box side).
        corner_test: Also test the leading box corners inside the mesh (one ray each).
        table_margin: With a table pose, corners below z = table_margin collide.
        ray_backend: Ray casting backend for the corner test.
    """

    approach_distance: float = 0.05
    margin: float = 0.0
    surface_spacing: float | None = None
    corner_test: bool = True
    table_margin: float = 0.0
    ray_backend: RayBackend = "auto"

    def __post_init__(self) -> None:
        if self.approach_distance < 0:
            raise ValueError(f"collision.approach_distance: expected >= 0, got {self.approach_distance}")
        if self.surface_spacing is not None and not self.surface_spacing > 0:
            raise ValueError(f"collision.surface_spacing: expected > 0 or null, got {self.surface_spacing}")


def surface_points(mesh: trimesh.Trimesh, spacing: float) -> np.ndarray:
    """Deterministic surface samples: the vertices plus a barycentric grid on each face.

    Each face is cut into k^2 similar sub-triangles (k = ceil(longest edge / spacing)) and their vertices are
    kept, so every sub-triangle edge is at most ``spacing`` long.

    Returns:
        (P, 3) points, object frame, m.
    """
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    edges = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2).max(axis=1)
    ks = np.maximum(np.ceil(edges / spacing).astype(int), 1)
    out = [np.asarray(mesh.vertices, dtype=np.float64)]
    for k in np.unique(ks):
        if k < 2:
            continue
        i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        keep = (i + j <= k) & ~(((i == 0) & (j == 0)) | ((i == k) & (j == 0)) | ((i == 0) & (j == k)))
        bary = np.stack([i[keep], j[keep]], 1) / k  # weights of e1, e2 (face corners excluded: vertices)
        sel = tri[ks == k]
        e1, e2 = sel[:, 1] - sel[:, 0], sel[:, 2] - sel[:, 0]
        pts = sel[:, None, 0] + bary[None, :, :1] * e1[:, None] + bary[None, :, 1:] * e2[:, None]
        out.append(pts.reshape(-1, 3))
    return np.unique(np.concatenate(out).round(12), axis=0)


def swept_boxes(gripper: GripperSpec, approach_distance: float, margin: float = 0.0,
                width: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Gripper boxes swept from the pregrasp to the grasp pose, gripper frame.

    Returns:
        half_extents (B, 3) and centers (B, 3), m.
    """
    extents, centers = gripper.collision_boxes(width)
    extents = extents + np.array([0.0, 0.0, approach_distance]) + 2 * margin
    centers = centers - np.array([0.0, 0.0, approach_distance / 2])
    return extents / 2, centers


def _box_corners(half: np.ndarray, centers: np.ndarray) -> np.ndarray:
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    return centers[:, None, :] + signs[None] * half[:, None, :]  # (B, 8, 3)


class CollisionChecker:
    """Precomputed collision test of one gripper against one object (reuse it for many grasps).

    Args:
        obj: GraspableObject or trimesh.Trimesh (object frame).
        gripper: Gripper spec; boxes at its open width (max_opening).
        cfg: CollisionConfig.
    """

    def __init__(self, obj: Any, gripper: GripperSpec, cfg: CollisionConfig | None = None) -> None:
        self.cfg = cfg = cfg or CollisionConfig()
        self.mesh = mesh_of(obj)
        self.half, self.centers = swept_boxes(gripper, cfg.approach_distance, cfg.margin)
        extents, _ = gripper.collision_boxes()
        spacing = cfg.surface_spacing or float(extents.min()) * np.sqrt(3) / 2
        self.points = surface_points(self.mesh, spacing)
        corners = _box_corners(self.half, self.centers)  # (B, 8, 3)
        self.corners = corners.reshape(-1, 3)
        zmax = (self.centers[:, 2] + self.half[:, 2])[:, None]
        self.leading = corners[np.isclose(corners[..., 2], zmax)].reshape(-1, 3)  # (4B, 3)

    def object_collisions(self, T_obj_grasp: Any) -> np.ndarray:
        """(N,) bool: the gripper swept along the approach hits the object."""
        T = as_poses(T_obj_grasp)
        n = len(T)
        hit = np.zeros(n, dtype=bool)
        if n == 0:
            return hit
        R, t = T[:, :3, :3], T[:, :3, 3]
        chunk = max(1, _CHUNK_POINTS // len(self.points))
        # float32 local coordinates (~1e-8 m error on 0.1 m objects) halve the memory traffic of this hot loop
        origin = self.points.mean(axis=0)
        points_t = np.ascontiguousarray((self.points - origin).T, dtype=np.float32)
        half, centers = self.half.astype(np.float32), self.centers.astype(np.float32)
        for s in range(0, n, chunk):
            Rs, ts = R[s:s + chunk], t[s:s + chunk] - origin
            m = len(Rs)
            # local[g, k, p] = R_g[:, k] . (p - t_g): one matrix product for all grasps of the block
            Rt = Rs.transpose(0, 2, 1)
            shift = np.einsum("gkj,gj->gk", Rt, ts).astype(np.float32)[..., None]
            local = (Rt.reshape(-1, 3).astype(np.float32) @ points_t).reshape(m, 3, -1) - shift
            for h, c in zip(half, centers):
                inside = np.abs(local[:, 2] - c[2]) < h[2]
                inside &= np.abs(local[:, 1] - c[1]) < h[1]
                inside &= np.abs(local[:, 0] - c[0]) < h[0]
                hit[s:s + chunk] |= inside.any(axis=1)
        if self.cfg.corner_test:
            todo = np.flatnonzero(~hit)
            if len(todo):
                corners = np.einsum("nij,kj->nki", R[todo], self.leading) + t[todo, None]
                hit[todo] |= self._inside(corners.reshape(-1, 3)).reshape(len(todo), -1).any(axis=1)
        return hit

    def _inside(self, points: np.ndarray) -> np.ndarray:
        """(P,) bool: points inside the (watertight) mesh: the first hit of a ray is a back face."""
        lo, hi = self.mesh.bounds
        inside = np.zeros(len(points), dtype=bool)
        todo = np.flatnonzero(np.all((points > lo) & (points < hi), axis=1))  # outside the AABB: outside
        if len(todo):
            caster = ray_caster(self.mesh, self.cfg.ray_backend)
            direction = np.broadcast_to(np.full(3, 1 / np.sqrt(3)), (len(todo), 3))
            face, _ = caster.first_hits(points[todo], direction)
            facing = np.einsum("ij,ij->i", caster.face_normals[np.maximum(face, 0)], direction)
            inside[todo] = (face >= 0) & (facing > 0)
        return inside

    def table_collisions(self, T_obj_grasp: Any, T_table_obj: Any) -> np.ndarray:
        """(N,) bool: a swept-box corner lies below the table plane z = table_margin (table frame)."""
        T = as_poses(T_obj_grasp)
        Tt = np.asarray(T_table_obj, dtype=np.float64)
        if Tt.shape != (4, 4):
            raise GraspError(f"T_table_obj: expected shape (4, 4), got {Tt.shape}")
        T_table_grasp = Tt[None] @ T
        z = np.einsum("nj,kj->nk", T_table_grasp[:, 2, :3], self.corners) + T_table_grasp[:, 2, 3, None]
        return np.any(z < self.cfg.table_margin, axis=1)

    def __call__(self, T_obj_grasp: Any, T_table_obj: Any = None) -> np.ndarray:
        """(N,) bool: collides with the object (or with the table when ``T_table_obj`` is given)."""
        hit = self.object_collisions(T_obj_grasp)
        if T_table_obj is not None:
            hit |= self.table_collisions(T_obj_grasp, T_table_obj)
        return hit


def in_collision(obj: Any, T_obj_grasp: Any, gripper: GripperSpec, cfg: CollisionConfig | None = None, *,
                 T_table_obj: Any = None) -> np.ndarray:
    """Whether each grasp's gripper collides with the object (and the table) on its approach.

    Args:
        obj: GraspableObject or trimesh.Trimesh (object frame).
        T_obj_grasp: (N, 4, 4) or (4, 4) grasp poses, object frame.
        gripper: Gripper spec (boxes at max_opening).
        cfg: CollisionConfig.
        T_table_obj: Optional (4, 4) object pose on a table whose plane is z = 0.

    Returns:
        (N,) bool, True = collision.
    """
    return CollisionChecker(obj, gripper, cfg)(T_obj_grasp, T_table_obj)
