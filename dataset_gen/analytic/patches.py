"""Pad-patch contacts: the points of each finger pad that touch the object, with the pad's normal.

Pipeline stage 2 (analytic labels): grasp poses -> patch contacts for the grasp-force label
(:mod:`dataset_gen.analytic.gfo`). A point contact at the first hit (:mod:`dataset_gen.analytic.contacts`) is
what the epsilon metrics use; the simulator instead presses a flat pad onto the surface and gets a contact
manifold of several points over the pad. Here an n x n grid of rays leaves each open pad along the closing
axis (the rays of :func:`~dataset_gen.analytic.contacts.jaw_rays`); the pad stops at its first hit. A free
object then turns under the squeeze until it seats on the pad, so the patch is the set of grid points whose
hits lie within ``depth_tol`` of the tangent plane at the first hit (``seat="surface"``: a flat face seen
slightly tilted gives the whole overlap, a curved surface only the points near the first hit), or within
``depth_tol`` of the first hit along the closing axis (``seat="pad"``: a rigid, unmoving object). Each point's
normal is the surface normal of its hit face (Bullet's contact normal between a pad and a face is the face's;
seated, it equals the pad's), or the pad normal with ``normal="pad"``. At most ``max_points`` points are kept
per pad, spread out (farthest-point order from the first hit), since the torsion and tilt a patch resists
depend on its extent, not on the point count. Hits within 1 nm of the nearest count as equally near, and the
lowest grid index among them is the first hit (on a flat face every ray hits at the same distance, and a
plain argmin let float rounding, i.e. the object's pose and the CPU, choose the patch).

Frames: object frame, metres. Jaw 0 sits at -x of the gripper frame and pushes along +x, so its pad normal
(as a contact normal, OUTWARD from the object, DESIGN.md) is ``-x``; jaw 1 pushes along -x, normal ``+x``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from dataset_gen.analytic.contacts import RayCaster, as_poses, jaw_rays, mesh_of, ray_caster
from dataset_gen.gripper import GripperSpec

__all__ = ["PatchConfig", "PadPatches", "pad_patches"]


@dataclass(frozen=True)
class PatchConfig:
    """How pad patches are found.

    Attributes:
        grid: Rays per pad side (grid x grid over pad_width (y) x pad_length (z)), >= 1.
        depth_tol: A grid point touches when its hit is within this of the pad's first hit, m.
        max_points: Points kept per pad (spread out), >= 1.
        open_width: Opening the rays start from, m (None: the gripper's max_opening).
        seat: Patch test against the first hit's tangent plane ("surface") or along the ray ("pad").
        normal: Contact normal of each point: its face's ("surface") or the pad's ("pad").
    """

    grid: int = 3
    depth_tol: float = 0.001
    max_points: int = 4
    open_width: float | None = None
    seat: Literal["surface", "pad"] = "surface"
    normal: Literal["surface", "pad"] = "surface"

    def __post_init__(self) -> None:
        if self.grid < 1 or self.max_points < 1:
            raise ValueError(f"gfo.patch: grid and max_points must be >= 1, got {self.grid}, {self.max_points}")
        if not (np.isfinite(self.depth_tol) and self.depth_tol >= 0):
            raise ValueError(f"gfo.patch.depth_tol: expected a finite number >= 0, got {self.depth_tol!r}")
        if self.open_width is not None and not self.open_width > 0:
            raise ValueError(f"gfo.patch.open_width: expected > 0 or null, got {self.open_width!r}")
        for name in ("seat", "normal"):
            if getattr(self, name) not in ("surface", "pad"):
                raise ValueError(f"gfo.patch.{name}: expected 'surface' or 'pad', got {getattr(self, name)!r}")


@dataclass(frozen=True)
class PadPatches:
    """Patch contacts of N grasps (object frame).

    Attributes:
        points: (N, 2, P) x 3 contact points per jaw, m (P = max_points); NaN where not active.
        active: (N, 2, P) bool, which points touch.
        normals: (N, 2, P, 3) OUTWARD unit contact normal of each point; NaN where not active.
        valid: (N,) both pads touch the object, neither starts inside it, closed width >= min_opening.
    """

    points: np.ndarray
    active: np.ndarray
    normals: np.ndarray
    valid: np.ndarray


def _pad_grid(gripper: GripperSpec, grid: int) -> np.ndarray:
    """(K, 2) (y, z) offsets of the grid over the pad, gripper frame."""
    if grid == 1:
        return np.zeros((1, 2))
    ys = np.linspace(-gripper.pad_width / 2, gripper.pad_width / 2, grid)
    zs = np.linspace(-gripper.pad_length / 2, gripper.pad_length / 2, grid)
    return np.stack(np.meshgrid(ys, zs, indexing="ij"), -1).reshape(-1, 2)


def _spread(yz: np.ndarray, touch: np.ndarray, first: np.ndarray, count: int) -> np.ndarray:
    """(M, K) bool: up to ``count`` touching points per row, farthest-point order from the first hit."""
    m, k = touch.shape
    keep = np.zeros((m, k), dtype=bool)
    keep[np.arange(m), first] = touch[np.arange(m), first]
    dist = np.linalg.norm(yz[None, :, :] - yz[first][:, None, :], axis=-1)  # (M, K)
    for _ in range(count - 1):
        score = np.where(touch & ~keep, dist, -1.0)
        best = np.argmax(score, axis=1)
        ok = score[np.arange(m), best] >= 0.0
        keep[np.arange(m)[ok], best[ok]] = True
        dist = np.minimum(dist, np.linalg.norm(yz[None, :, :] - yz[best][:, None, :], axis=-1))
    return keep


_TIE = 1e-9  # m: first hits closer than this are equal


def pad_patches(obj: Any, T_obj_grasp: Any, gripper: GripperSpec, cfg: PatchConfig | None = None, *,
                caster: RayCaster | None = None) -> PadPatches:
    """Pad-patch contacts of N grasps (module docstring), one batched ray cast.

    Args:
        obj: GraspableObject (or a trimesh.Trimesh), object frame.
        T_obj_grasp: (N, 4, 4) gripper poses in the object frame.
        gripper: Gripper spec (pad size, opening range).
        cfg: PatchConfig.
        caster: Optional prebuilt RayCaster of the mesh.

    Returns:
        PadPatches (invalid grasps have no active point).
    """
    cfg = cfg or PatchConfig()
    mesh = mesh_of(obj)
    T = as_poses(T_obj_grasp)
    caster = caster or ray_caster(mesh)
    w_open = gripper.max_opening if cfg.open_width is None else cfg.open_width
    yz = _pad_grid(gripper, cfg.grid)
    n, k = len(T), len(yz)
    origins, directions = jaw_rays(T, w_open, yz)
    face, dist = caster.first_hits(origins.reshape(-1, 3), directions.reshape(-1, 3))
    face, dist = face.reshape(n, 2, k), dist.reshape(n, 2, k)
    hit = face >= 0
    facing = np.einsum("njki,njki->njk", caster.face_normals[np.maximum(face, 0)], directions)
    inside = np.any(hit & (facing > 0.0), axis=(1, 2))
    front = np.where(hit & (facing < 0.0) & (dist <= w_open), dist, np.inf)
    # (n, 2): the nearest hit; hits within _TIE (1 nm) of it tie, and the lowest grid index wins (a plain argmin
    # lets float rounding pick among the equal hits of a flat face, so the patch would depend on the frame)
    first = np.argmax(front <= front.min(axis=2, keepdims=True) + _TIE, axis=2)
    first_dist = np.take_along_axis(front, first[..., None], axis=2)[..., 0]
    touched = np.isfinite(first_dist).all(axis=1)
    with np.errstate(invalid="ignore"):
        width = w_open - first_dist.sum(axis=1)
        valid = touched & ~inside & (width >= gripper.min_opening - 1e-12)
    hits = origins + np.where(np.isfinite(front), front, 0.0)[..., None] * directions  # (n, 2, k, 3)
    face_n = caster.face_normals[np.maximum(face, 0)]
    rows2 = np.arange(n)[:, None], np.arange(2)[None, :]
    if cfg.seat == "surface":
        h0, n0 = hits[rows2[0], rows2[1], first], face_n[rows2[0], rows2[1], first]  # (n, 2, 3)
        off = np.abs(np.einsum("njki,nji->njk", hits - h0[:, :, None, :], n0))
        touch = np.isfinite(front) & (off <= cfg.depth_tol)
    else:
        touch = front <= first_dist[..., None] + cfg.depth_tol
    touch &= valid[:, None, None]
    count = min(cfg.max_points, k)
    keep = _spread(yz, touch.reshape(-1, k), first.reshape(-1), count).reshape(n, 2, k)
    order = np.argsort(~keep, axis=2, kind="stable")[:, :, :count]  # kept points first, grid order
    active = np.take_along_axis(keep, order, axis=2)
    points = np.where(active[..., None], np.take_along_axis(hits, order[..., None], axis=2), np.nan)
    if cfg.normal == "surface":
        normals = np.take_along_axis(face_n, order[..., None], axis=2)
    else:
        x = T[:, :3, 0]
        normals = np.broadcast_to(np.stack([-x, x], axis=1)[:, :, None, :], points.shape)
    normals = np.where(active[..., None], normals, np.nan)
    return PadPatches(points=points, active=active, normals=normals, valid=valid)
