"""Stable-pose-aligned grasps: top-down parallel-jaw grasps whose closing axis lies in the table plane.

Dex-Net 2.0's image grasps are planar: the jaws close parallel to the table and approach from above. A generic
6-DoF antipodal sampler produces few of those for any one stable pose (an axis within 10 degrees of the table
plane and an approach within 20 degrees of vertical is a few percent of its grasps), so the dataset job adds,
for each stable pose ``T_table_obj``, grasps sampled directly in that family:

1. surface points whose inward normal is within the friction cone of some horizontal direction;
2. closing axis = that horizontal direction (the inward normal projected on the table plane, plus a random
   in-plane turn that keeps it inside the cone);
3. opposite contact by casting through the object; width within the gripper;
4. approach = straight down (table -z in the object frame), so the grasp frame is exactly planar;
5. contacts re-found from the open jaws (``contacts.find_contacts``), friction cone tested at both contacts,
   collision with the object (along the approach) and with the table rejected, centres spaced apart.

All grasps are returned in the object frame; labels are computed for them like for every other grasp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dataset_gen.analytic.collision import CollisionChecker, CollisionConfig
from dataset_gen.analytic.contacts import ContactConfig, find_contacts, ray_caster
from dataset_gen.analytic.wrench import DEFAULT_FRICTION
from dataset_gen.grasps import GraspBatch, concatenate, grasp_poses
from dataset_gen.gripper import GripperSpec

__all__ = ["AlignedGraspConfig", "table_aligned_grasps"]


@dataclass(frozen=True)
class AlignedGraspConfig:
    """Stable-pose-aligned (top-down, planar) grasps added per stable pose.

    Attributes:
        enabled: Add them.
        per_pose: Grasps wanted per stable pose.
        max_poses: Stable poses used (most probable first).
        candidates: Surface points tried per wanted grasp.
        friction: Coulomb mu of the friction-cone test (default :data:`~dataset_gen.analytic.wrench.DEFAULT_FRICTION`).
        min_spacing: Smallest distance between accepted grasp centres of one pose, m.
        collision: Collision test (object along the approach, and the table).
        contacts: How contacts are re-found.
    """

    enabled: bool = True
    per_pose: int = 40
    max_poses: int = 3
    candidates: int = 8
    friction: float = DEFAULT_FRICTION
    min_spacing: float = 0.004
    collision: CollisionConfig = CollisionConfig()
    contacts: ContactConfig = ContactConfig()

    def __post_init__(self) -> None:
        if self.per_pose < 0 or self.max_poses < 0 or self.candidates < 1:
            raise ValueError("aligned: per_pose and max_poses must be >= 0 and candidates >= 1")
        if self.friction < 0 or self.min_spacing < 0:
            raise ValueError("aligned: friction and min_spacing must be >= 0")


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _in_cone(normals: np.ndarray, axes: np.ndarray, friction: float) -> np.ndarray:
    """Both contacts' inward normals within the cone about the closing direction at that jaw.

    Args:
        normals: (N, 2, 3) outward normals at the [-x jaw, +x jaw] contacts.
        axes: (N, 3) closing axes (from the -x jaw towards the +x jaw).
    """
    cos_limit = 1.0 / np.sqrt(1.0 + friction**2)
    # The -x jaw pushes along +axis: its contact's inward normal (-n) should align with +axis.
    c0 = np.einsum("nj,nj->n", -normals[:, 0], axes)
    c1 = np.einsum("nj,nj->n", -normals[:, 1], -axes)
    return (c0 >= cos_limit) & (c1 >= cos_limit)


def _space(centers: np.ndarray, min_spacing: float) -> np.ndarray:
    """Greedy selection (in order) of centres at least ``min_spacing`` apart; returns kept indices."""
    kept: list[int] = []
    for i, c in enumerate(centers):
        if not kept or np.min(np.linalg.norm(centers[kept] - c, axis=1)) >= min_spacing:
            kept.append(i)
    return np.asarray(kept, dtype=int)


def _pose_grasps(obj, gripper: GripperSpec, cfg: AlignedGraspConfig, T_table_obj: np.ndarray,
                 checker: CollisionChecker, rng: np.random.Generator) -> GraspBatch:
    mesh = obj.mesh
    down = T_table_obj[:3, :3].T @ np.array([0.0, 0.0, -1.0])  # table -z in the object frame
    count = cfg.per_pose * cfg.candidates
    points, faces = mesh.sample(count, return_index=True, seed=int(rng.integers(2**31 - 1)))
    inward = -np.asarray(mesh.face_normals)[faces]
    horiz = inward - np.outer(inward @ down, down)
    norm = np.linalg.norm(horiz, axis=1)
    ok = norm > 1e-6
    cos_limit = 1.0 / np.sqrt(1.0 + cfg.friction**2)
    axes = np.zeros_like(horiz)
    axes[ok] = horiz[ok] / norm[ok, None]
    # Random in-plane turn of the axis (about the vertical), kept inside the first contact's cone below.
    turn = rng.uniform(-1.0, 1.0, size=count) * np.arctan(cfg.friction) * 0.5
    side = np.cross(down, axes)
    axes = _unit(np.cos(turn)[:, None] * axes + np.sin(turn)[:, None] * side + 1e-12)
    ok &= np.einsum("nj,nj->n", axes, inward) >= cos_limit
    points, axes = points[ok], axes[ok]
    if len(points) == 0:
        return GraspBatch.empty()
    # Opposite contact: where the ray through the object along the axis leaves it.
    caster = ray_caster(mesh, cfg.contacts.ray_backend)
    _, dist = caster.first_hits(points + 1e-6 * axes, axes)
    ok = np.isfinite(dist) & (dist <= gripper.max_opening) & (dist >= max(gripper.min_opening, 1e-4))
    points, axes, dist = points[ok], axes[ok], dist[ok]
    if len(points) == 0:
        return GraspBatch.empty()
    centers = points + 0.5 * dist[:, None] * axes
    approach = np.repeat(down[None], len(centers), axis=0)
    T = grasp_poses(centers, axes, approach)
    res = find_contacts(mesh, T, gripper, cfg.contacts)
    ok = res.valid.copy()
    ok[ok] &= _in_cone(res.normals[ok], axes[ok], cfg.friction)
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return GraspBatch.empty()
    free = ~checker(T[idx], T_table_obj)
    idx = idx[free]
    idx = idx[_space(centers[idx], cfg.min_spacing)][: cfg.per_pose]
    return GraspBatch(T[idx], res.width[idx], res.points[idx], res.normals[idx], np.ones(len(idx), bool))


def table_aligned_grasps(obj, gripper: GripperSpec, cfg: AlignedGraspConfig,
                         rng: np.random.Generator) -> tuple[GraspBatch, np.ndarray]:
    """Top-down planar grasps for each of the object's most probable stable poses.

    Args:
        obj: GraspableObject (mesh, stable_poses), object frame.
        gripper: Gripper spec.
        cfg: AlignedGraspConfig.
        rng: Random generator.

    Returns:
        GraspBatch of the grasps (object frame) and (N,) int32 index of the stable pose each was made for.
    """
    if not cfg.enabled or cfg.per_pose == 0:
        return GraspBatch.empty(), np.zeros(0, np.int32)
    checker = CollisionChecker(obj.mesh, gripper, cfg.collision)
    batches, poses = [], []
    for p, T_table_obj in enumerate(np.asarray(obj.stable_poses)[: cfg.max_poses]):
        b = _pose_grasps(obj, gripper, cfg, T_table_obj, checker, rng)
        batches.append(b)
        poses.append(np.full(len(b), p, np.int32))
    if not batches:
        return GraspBatch.empty(), np.zeros(0, np.int32)
    return concatenate(batches), np.concatenate(poses)
