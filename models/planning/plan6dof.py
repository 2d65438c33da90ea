"""The 6-DoF planning step of :class:`models.planning.planner.GraspPlanner` (its ``6dof`` mode), as functions.

Planning stage: the planner segments the image (scene model, mask or ROI) and hands the object pixels here; these
functions decode grasps with the planner's cloud sampler (VAE + evaluator), check them against the table, the
observed clouds, the container / robot structure and the space behind the observed depth, refine the best clear ones
and keep the top k. ``planner`` is the :class:`GraspPlanner` (its ``config``, ``gripper``, ``cloud_sampler`` and
``cloud_points``), typed structurally so this module does not import the planner.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import Any

import numpy as np

from dataset_gen.camera import depth_to_points
from dataset_gen.observe.views import PlanarGrasps, farthest_point_sampling
from models.planning.geometry import project_poses, select_top_k, view_rotation
from models.planning.image_sampler import Plane
from models.planning.scene_model import SceneModel
from models.planning.segmentation import split_components
from models.planning.types import PlanningError
from models.sixdof.collision import COLLISION_TESTS, CollisionCheckConfig, clear_of, collision_tests
from models.sixdof.sampler import PlanConfig, Scene

log = logging.getLogger(__name__)

__all__ = ["plan_6dof", "sample_6dof", "blocked_message", "structure_fallback"]

_BLOCKED = {"table": "reach below the table plane", "points": "go into observed points (objects)",
            "structure": "go into the walls, the robot or other structure",
            "shadow": "go into space the depth image hides (behind a surface, or a hole, which counts as occupied)",
            "behind": "lie behind the camera", "unscored": "have no score (NaN from the sampler)"}
"""What each collision test's count means in the planner's error (the tests of
:data:`models.sixdof.collision.COLLISION_TESTS`, and ``behind``)."""


def structure_fallback(ccfg: CollisionCheckConfig, fallback: float | None, blocked: dict[str, int]
                       ) -> CollisionCheckConfig | None:
    """The collision config of the 6-DoF planner's last try (``PlannerConfig.structure_fallback_6dof``): ``ccfg``
    with its structure margin lowered to ``fallback``, m, when the structure test blocked any grasp so far
    (``blocked``: test -> count) and ``fallback`` is lower than the margin; else None (no such try)."""
    if fallback is None or fallback >= ccfg.structure_margin or blocked.get("structure", 0) <= 0:
        return None
    return replace(ccfg, structure_margin=fallback)


def blocked_message(counts: dict[str, int]) -> str:
    """"12 reach below the table plane, 400 go into ..." for the tests that blocked any grasp, in test order
    (a grasp may fail several tests); "none is blocked by a collision test" when none did (every score NaN)."""
    parts = [f"{counts[k]} {_BLOCKED[k]}" for k in (*COLLISION_TESTS, "behind", "unscored") if counts.get(k)]
    return ", ".join(parts) if parts else "none is blocked by a collision test"


def plan_6dof(planner: Any, d: np.ndarray, K: np.ndarray, mask: np.ndarray, plane: Plane | None, k: int,
              rng: np.random.Generator, scene: SceneModel | None = None) -> PlanarGrasps:
    """Decode ``num_samples_6dof`` grasps, drop table/cloud collisions, refine the clear top ones, top-k.

    With several objects in ``mask`` and ``per_object_6dof``, each object's own cloud is sampled (the decode
    budget shared out by pixel area, at least ``min_decode_6dof`` latents each; the refinement budget spent on
    the best clear grasps of all objects) and every object's grasps are checked against its own cloud and every
    4th point of its neighbours'. With a scene model, the container, robot and other structure (every 4th
    point) are obstacles too, and the shadow test reads ``scene.surface()`` (holes inpainted: not free).
    """
    cfg = planner.config
    points = depth_to_points(d, K, mask)
    if len(points) < cfg.min_cloud_points:
        raise PlanningError(f"no graspable object: only {len(points)} object points (need "
                            f"{cfg.min_cloud_points}); pass a mask or move the camera closer")
    ccfg = replace(cfg.collision_6dof, table_clearance=cfg.table_clearance)
    structure = (depth_to_points(d, K, scene.structure)[::4] if scene is not None else np.zeros((0, 3))
                 ).astype(np.float32)
    labels, areas = split_components(mask) if cfg.per_object_6dof else (None, np.zeros(0))
    keep = [i for i in range(len(areas)) if areas[i] >= cfg.min_cloud_points]
    if len(keep) > 1:  # one object at a time
        objects, budgets = [], []
        total = float(sum(areas[i] for i in keep))
        for i in keep:
            pts = depth_to_points(d, K, labels == i + 1)
            objects.append(pts[farthest_point_sampling(pts, planner.cloud_points, rng)].astype(np.float32))
            share = areas[i] / total
            budgets.append(max(cfg.min_decode_6dof, int(np.ceil(cfg.num_samples_6dof * share))))
        small = depth_to_points(d, K, np.isin(labels, [i + 1 for i in range(len(areas)) if i not in keep]))
        # obstacles: the object's own cloud, every 4th point of each neighbour's (~6 mm apart: the fingers are
        # 12 x 20 mm), and the components too small to grasp (the structure apart: it gets its own margin)
        scenes = [np.concatenate([o, *[n[::4] for n in objects if n is not o], small.astype(np.float32)])
                  for o in objects]
        cloud = np.concatenate([*objects, small.astype(np.float32)])
    else:
        cloud = points[farthest_point_sampling(points, planner.cloud_points, rng)].astype(np.float32)
        objects, scenes, budgets = [cloud], [cloud], [cfg.num_samples_6dof]
    seen = d if scene is None else scene.surface()
    view = (view_rotation(plane.normal, cfg.upright_view_6dof)
            if plane is not None and cfg.upright_view_6dof is not None else None)  # oblique views shown upright
    n_decoded = 0
    why: dict[str, int] = {}  # collision test -> decoded grasps it blocked, over every try (for the error)
    tries = 1 + max(cfg.retries_6dof, 0)  # fresh latents when every decoded grasp collided
    base, fell_back = ccfg, False
    for t in range(tries + 1):
        if t == tries:  # every try failed: once more with a lower structure margin, if that could help
            lowered = structure_fallback(base, cfg.structure_fallback_6dof, why)
            if lowered is None:
                break
            ccfg, fell_back = lowered, True
        seeds = [int(rng.integers(2**31 - 1)) for _ in objects]
        try:
            found = sample_6dof(planner, objects, scenes, budgets, seeds, ccfg, plane, seen, K, structure, view)
        except ValueError as exc:  # the sampler's CloudError
            raise PlanningError(f"no graspable object: the 6-DoF sampler rejected the object cloud ({exc})"
                                ) from None
        T, width, score = (np.concatenate([f[i] for f in found]) for i in range(3))
        aware = hasattr(planner.cloud_sampler, "propose")  # the collision-aware order: ``found`` holds clear ones
        n_decoded += sum(budgets) if aware else len(T)
        ok = np.isfinite(score) & (T[:, 2, 3] > 0)
        why["unscored"] = why.get("unscored", 0) + int(np.sum(~np.isfinite(score)))
        why["behind"] = why.get("behind", 0) + int(np.sum(np.isfinite(score) & (T[:, 2, 3] <= 0)))
        if ok.any() and not aware:  # the collision-aware order checked them
            sel = np.flatnonzero(ok)
            tests = collision_tests(T[sel], width[sel], planner.gripper, ccfg,
                                    points=cloud if cfg.cloud_collision else None,
                                    structure=structure if cfg.cloud_collision else None,
                                    plane_normal=None if plane is None else plane.normal,
                                    plane_offset=0.0 if plane is None else float(plane.offset),
                                    depth=seen if cfg.cloud_collision else None, K=K)
            ok[sel] = clear_of(tests, len(sel))
            counts = [{name: int(v.sum()) for name, v in tests.items()}]
        else:  # the collision-aware sampler's counts (where none of an object's grasps was clear; {} otherwise)
            counts = [f[3] for f in found]
        for c in counts:
            for name, n in c.items():
                why[name] = why.get(name, 0) + n
        if ok.any():
            break
    if not ok.any():
        last = (f"; the last try with the structure margin at {ccfg.structure_margin * 1000:g} mm instead of "
                f"{base.structure_margin * 1000:g}" if fell_back else "")
        raise PlanningError(f"no graspable object: none of {n_decoded} 6-DoF grasp samples is clear (jaws "
                            f"{ccfg.opening} open, swept back {ccfg.approach_offset * 100:.0f} cm along the "
                            f"approach): {blocked_message(why)} (a grasp can fail several tests{last}); try more "
                            f"samples (num_samples_6dof), a mask, or better-trained models")
    if fell_back:
        log.debug("6-DoF plan: a clear grasp only with the structure margin at %g m", ccfg.structure_margin)
    score = np.where(ok, score, np.nan)
    pick = select_top_k(score, k, centers=T[:, :3, 3], axes=T[:, :3, 0], min_dist=cfg.nms_m,
                        max_axis_angle=cfg.nms_angle)
    T, width, score = T[pick], width[pick], score[pick]
    u, v, angle, depth = project_poses(T, K)
    return PlanarGrasps(u=u, v=v, angle=angle, depth=depth, width=width, quality=score, pose=T, mode="6dof")

def sample_6dof(planner: Any, objects: list[np.ndarray], scenes: list[np.ndarray], budgets: list[int],
                seeds: list[int], ccfg: CollisionCheckConfig, plane: Plane | None, depth: np.ndarray, K: np.ndarray,
                structure: np.ndarray | None = None, view: np.ndarray | None = None
                ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, int]]]:
    """Per object cloud: (T (N, 4, 4), width (N,), score (N,), blocked) of the 6-DoF sampler, clear of its ``scenes``
    cloud, of the ``structure`` points (walls, robot; ``CollisionCheckConfig.structure_margin``) and of the space
    behind the observed ``depth``; ``blocked``: what each collision test blocked where none was clear
    (``Proposal.blocked``; empty with a plain sampler, whose grasps the caller tests).

    With the collision-aware order, ``budgets[i]`` latents are decoded on object i, and the refinement budget
    (``refine_top_k_6dof``) goes to the best clear grasps of all objects together: objects with none of them
    are not refined at all. ``view`` (3, 3): the rotation the networks see every cloud under (the collision-aware
    order only; :func:`models.planning.geometry.view_rotation`).
    """
    cfg = planner.config
    if not hasattr(planner.cloud_sampler, "propose"):  # a plain sampler: sample (and refine) everything, then filter
        out = []
        for obj, n, seed in zip(objects, budgets, seeds):
            T, width, score = planner.cloud_sampler.sample(obj, n, rng=seed, refine_steps=cfg.refine_steps)
            out.append((np.asarray(T, dtype=float).reshape(-1, 4, 4), np.asarray(width, dtype=float).reshape(-1),
                        np.asarray(score, dtype=float).reshape(-1)))
        return [(*o, {}) for o in out]
    plane_kw = {"plane_normal": None if plane is None else plane.normal,
                "plane_offset": 0.0 if plane is None else float(plane.offset)}
    pcfgs = [PlanConfig(num_decode=n, refine_top_k=cfg.refine_top_k_6dof, refine_steps=cfg.refine_steps,
                        collision=ccfg) for n in budgets]
    sc_all = [Scene(points=sc if cfg.cloud_collision else np.zeros((0, 3)), **plane_kw,
                    depth=depth if cfg.cloud_collision else None, K=K,
                    structure=structure if cfg.cloud_collision else None) for sc in scenes]
    sampler = planner.cloud_sampler
    if hasattr(sampler, "propose_many"):  # every object's networks in one batch
        props = sampler.propose_many(objects, pcfgs, seeds, sc_all, gripper=planner.gripper,
                                     views=[view] * len(objects))
    else:
        props = [sampler.propose(o, c, s, scene=sc, gripper=planner.gripper, view=view)
                 for o, c, s, sc in zip(objects, pcfgs, seeds, sc_all)]
    scores = np.concatenate([p.score for p in props])
    owner = np.concatenate([np.full(len(p.score), i) for i, p in enumerate(props)])
    best = np.argsort(-scores, kind="stable")[: cfg.refine_top_k_6dof]
    shares = [int(k) for k in np.bincount(owner[best].astype(int), minlength=len(props))]
    if hasattr(sampler, "finish_many"):  # one refinement batch for all objects
        res = sampler.finish_many(props, shares)
    else:
        res = [sampler.finish(p, k) for p, k in zip(props, shares)]
    return [(r.T_cam_grasp, r.width, r.score, p.blocked) for r, p in zip(res, props)]
