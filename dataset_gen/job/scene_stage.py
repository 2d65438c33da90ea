"""Stage 3 of the dataset job: cluttered scenes built from labelled objects (Dex-Net 2.1 / VGN style).

Dataset job, after ``render``: each scene drops ``scenes.objects_per_scene`` labelled objects of one split onto
the table (``pile`` or ``packed``) or into a container (``bin`` or ``tray``, whose walls stay:
:class:`dataset_gen.sim.scene.ClutterScene`), lets them settle, renders
``scenes.views_per_scene`` depth images, and writes GQ-CNN crop rows and a scene point cloud with camera-frame
6-DoF grasps, in the same columns as the object shards.

Labels stay per object in its own frame (stage 1) and are carried to the scene by each object's settled pose:
a grasp's row holds its object's labels. A grasp whose swept gripper (open jaws, from the pre-grasp pose to the
grasp: :class:`~dataset_gen.analytic.collision.CollisionChecker`) meets a neighbouring object is a negative:
``label/scene/neighbour_collision`` is 1 and its success-type labels (:data:`FAIL_VALUES`) are set to failure;
grasps that reach below the table are left out, as in the object shards. In ``bin`` and ``tray`` scenes a grasp
whose swept gripper meets a container wall (:func:`dataset_gen.sim.container.swept_gripper_hits`, the same swept
volume against the wall boxes) is a negative the same way, and ``label/scene/wall_collision`` says which; that
column is in every scene row of a dataset whose ``scenes.kinds`` has a container kind (0 in its pile and packed
scenes), and in none otherwise. The walls are part of the scene the sensor sees: they are in the depth images and
crops, and their points are in the scene clouds beside the objects' (the table's are not). Rows of scene shards
carry their
``scene_index``; object ids are real manifest indices; ``pose_index`` / ``view_pose_index`` are -1 and
``view_object_index`` is -1 (a scene cloud holds every object: ``T_cam_obj`` is the camera's table frame pose).

Random draws: the scene's members from :func:`scene_members` (a pure function of the seed, the scene index and the
labelled objects of each split), then one generator per scene (``object_seed(seed, "scene/<k>")``): layout, views,
depth noise, farthest point sampling, in that order. So scenes, like objects, are byte-identical for any number of
workers.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dataset_gen.analytic.collision import CollisionChecker, CollisionConfig
from dataset_gen.job.config import DatasetConfig, SceneDatasetConfig  # re-exported: SceneDatasetConfig
from dataset_gen.job.layout import JobError, object_seed, scene_cloud_file, scene_image_file
from dataset_gen.job.render_stage import LabelledObject, cloud_grasps, cloud_view, image_rows, load_labelled_object
from dataset_gen.job.storage import ShardRecord, write_shard
from dataset_gen.observe.noise import pick_noise
from dataset_gen.observe.views import depth_to_points, farthest_point_sampling, grasps_above_table
from dataset_gen.sim.container import swept_gripper_hits
from dataset_gen.sim.scene import ClutterScene, SceneConfig

__all__ = ["SceneDatasetConfig", "FAIL_VALUES", "scene_members", "neighbour_collisions", "render_scene"]

FAIL_VALUES: dict[str, float] = {
    **{f"analytic/{k}": 0.0 for k in ("epsilon", "epsilon_linf", "robust_epsilon", "p_force_closure", "volume",
                                       "force_closure", "gfo_margin", "gfo_p_hold", "gfo_nominal", "task_epsilon")},
    "analytic/min_friction": float("inf"),
    **{f"physics/{k}": 0.0 for k in ("held", "held_rate", "success", "success_rate", "execution_rate")},
}
"""Label value of a grasp that hits a neighbour: every success-type label fails (``min_friction``: no friction
suffices); diagnostic labels (motions, failure reasons, distances) keep the object's values."""


def scene_members(seed: int, k: int, by_split: Mapping[str, Sequence[int]], n: int) -> tuple[str, list[int]]:
    """Split and member object indices of scene ``k``.

    The split is drawn with probability proportional to its number of labelled objects (so every split gets
    scenes in proportion), then ``n`` distinct objects of it (fewer if it has fewer), sorted.

    Args:
        seed: The dataset's global seed.
        k: Scene index.
        by_split: Split name -> object indices labelled in it.
        n: Objects per scene.

    Raises:
        JobError: No split has a labelled object.
    """
    names = sorted(s for s, idx in by_split.items() if len(idx))
    if not names:
        raise JobError("scenes: no labelled object to build scenes from")
    rng = np.random.default_rng(object_seed(seed, f"scene-members/{k}"))
    sizes = np.array([len(by_split[s]) for s in names], dtype=float)
    split = names[int(rng.choice(len(names), p=sizes / sizes.sum()))]
    pool = np.asarray(sorted(by_split[split]), dtype=int)
    pick = rng.choice(len(pool), size=min(n, len(pool)), replace=False)
    return split, sorted(int(i) for i in pool[pick])


def neighbour_collisions(T_world_grasp: np.ndarray, others: Sequence[tuple[Any, np.ndarray, float]],
                         reach: float) -> np.ndarray:
    """(N,) bool: the swept open gripper of each grasp meets one of the other objects.

    Args:
        T_world_grasp: (N, 4, 4) grasps, world (table) frame, m.
        others: Per neighbour ``(checker, T_world_obj, radius)``: a
            :class:`~dataset_gen.analytic.collision.CollisionChecker` on its mesh, its pose and the radius of its
            bounding sphere about the mesh origin, m.
        reach: Farthest distance from the grasp centre the swept gripper reaches, m (pairs farther apart than
            ``reach + radius`` are not tested).
    """
    hit = np.zeros(len(T_world_grasp), dtype=bool)
    for checker, T_world_obj, radius in others:
        near = np.linalg.norm(T_world_grasp[:, :3, 3] - T_world_obj[:3, 3], axis=1) <= reach + radius
        idx = np.flatnonzero(near & ~hit)
        if len(idx):
            T_obj_grasp = np.linalg.inv(T_world_obj)[None] @ T_world_grasp[idx]
            hit[idx] = checker.object_collisions(T_obj_grasp)
    return hit


def _scene_labels(lab: LabelledObject, hit: np.ndarray, wall: np.ndarray | None) -> dict[str, np.ndarray]:
    """The object's labels with every grasp hitting a neighbour (``hit``) or a wall (``wall``; None: no wall
    column) set to failure."""
    fail = hit if wall is None else hit | wall
    labels = {}
    for key, v in lab.labels.items():
        v = np.asarray(v, dtype=np.float32).copy()
        if key in FAIL_VALUES:
            v[fail] = FAIL_VALUES[key]
        labels[key] = v
    labels["scene/neighbour_collision"] = hit.astype(np.float32)
    if wall is not None:
        labels["scene/wall_collision"] = wall.astype(np.float32)
    return labels


def _concat(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    keys = sorted(parts[0])
    for p in parts[1:]:
        if sorted(p) != keys:  # objects of one dataset share their label columns
            raise JobError(f"scene rows with different columns: {sorted(set(keys) ^ set(p))}")
    return {k: np.concatenate([p[k] for p in parts]) for k in keys}


def _label_scene(cfg: DatasetConfig, labs: Sequence[LabelledObject], placed: Sequence[Any], walls: Sequence[Any],
                 timings: dict[str, float]
                 ) -> tuple[list[tuple[int, np.ndarray, np.ndarray, LabelledObject]], int, int]:
    """Per placed object: its uid, world grasps, table-clear mask and the object with its scene labels; and the
    numbers of grasps hitting a neighbour and a wall (``walls``: the scene's container, world frame)."""
    t0 = time.perf_counter()
    ccfg = cfg.analytic.collision or CollisionConfig()
    checkers = {o.uid: CollisionChecker(labs[o.uid].obj, cfg.gripper, ccfg) for o in placed}
    radius = {o.uid: float(np.linalg.norm(labs[o.uid].obj.mesh.vertices, axis=1).max()) for o in placed}
    extents, centers = cfg.gripper.collision_boxes()
    reach = float(np.linalg.norm(np.abs(centers) + extents / 2, axis=1).max()) + ccfg.approach_distance + ccfg.margin
    out, n_hit, n_wall = [], 0, 0
    for o in placed:
        lab = labs[o.uid]
        T_world_grasp = o.T_world_obj @ lab.T_obj_grasp
        clear = lab.valid & grasps_above_table(T_world_grasp, cfg.gripper, cfg.cloud.table_clearance)
        others = [(checkers[p.uid], p.T_world_obj, radius[p.uid]) for p in placed if p.uid != o.uid]
        hit = np.zeros(len(T_world_grasp), dtype=bool)
        sel = np.flatnonzero(clear)
        hit[sel] = neighbour_collisions(T_world_grasp[sel], others, reach)
        wall = None
        if cfg.scenes.has_containers:
            wall = np.zeros(len(T_world_grasp), dtype=bool)
            wall[sel] = swept_gripper_hits(T_world_grasp[sel], cfg.gripper, walls, ccfg.approach_distance,
                                           ccfg.margin)
            n_wall += int(wall.sum())
        n_hit += int(hit.sum())
        out.append((o.uid, T_world_grasp, clear, dataclasses.replace(lab, labels=_scene_labels(lab, hit, wall))))
    timings["collision"] = time.perf_counter() - t0
    return out, n_hit, n_wall


def render_scene(cfg: DatasetConfig, k: int, members: Sequence[tuple[int, str, str]], split: str,
                 root: str) -> dict[str, Any]:
    """Work unit of stage 3: build, settle and render scene ``k``; write its image and cloud shards.

    Args:
        cfg: The dataset config (``scenes``, ``physics``, ``gripper``, ``camera``, ``noise``, ``noise_mix``, ``image``,
            ``cloud``).
        k: Scene index.
        members: ``(index, object id, object shard sha256)`` of the scene's objects.
        split: Their split (recorded on the shards).
        root: Dataset root.

    Returns:
        A JSON-able result: shard records, objects that stayed in the workspace, views, row counts, timings.
    """
    sc = cfg.scenes
    rng = np.random.default_rng(object_seed(cfg.seed, f"scene/{k}"))
    timings = {"scene": 0.0, "render": 0.0, "collision": 0.0}
    labs = [load_labelled_object(root, i, oid, sha) for i, oid, sha in members]
    kind = sc.kinds[k % len(sc.kinds)]
    t0 = time.perf_counter()
    with ClutterScene(cfg.physics, cfg.gripper, SceneConfig(workspace_size=sc.workspace_size)) as scene:
        scene.generate(kind, [lab.obj for lab in labs], rng)
        placed = scene.objects()
        timings["scene"] = time.perf_counter() - t0
        per_object, n_hit, n_wall = _label_scene(cfg, labs, placed, scene.walls(), timings)
        image_parts, view_parts, grasp_parts = [], [], []
        for view_index in range(sc.views_per_scene):
            t0 = time.perf_counter()
            view = scene.render(cfg.camera, pick_noise(cfg.noise, cfg.noise_mix, rng), rng)
            timings["render"] += time.perf_counter() - t0
            camera = cfg.camera.camera(view.T_world_cam)
            T_cam_world = np.linalg.inv(view.T_world_cam)
            view_grasps = []
            for uid, T_world_grasp, clear, lab in per_object:
                idx = members[uid][0]
                T_cam_grasp = T_cam_world @ T_world_grasp
                if cfg.image.enabled:
                    ids = {"object_index": idx, "pose_index": -1, "view_index": view_index}
                    rows = image_rows(cfg, camera, view.depth, T_cam_grasp, lab, clear, ids)
                    if rows is not None:
                        rows["scene_index"] = np.full(len(rows["crop"]), k, np.int32)
                        image_parts.append(rows)
                sel = np.flatnonzero(clear)
                if len(sel):
                    view_grasps.append({**cloud_grasps(T_cam_grasp, lab, sel),
                                        "grasp_object_index": np.full(len(sel), idx, np.int32)})
            cloud_depth = view.depth
            if cfg.cloud.clean_depth:
                if view.clean_depth is None:
                    raise JobError(f"scene {k}: cloud.clean_depth needs the noise-free render, and the scene's view "
                                   f"has none")
                cloud_depth = view.clean_depth
            points = depth_to_points(cloud_depth, view.K, mask=view.mask | view.container_mask)
            if cfg.cloud.enabled and len(points) >= 16 and view_grasps:
                fps = farthest_point_sampling(points, cfg.cloud.num_points, rng)
                row = len(view_parts)
                view_parts.append(cloud_view(points[fps], T_cam_world, view.T_world_cam, {
                    "object_index": -1, "pose_index": -1, "index": view_index, "scene_index": k}))
                g = _concat(view_grasps)
                g["grasp_view"] = np.full(len(g["grasp_index"]), row, np.int32)
                grasp_parts.append(g)

    shards = []
    if image_parts:
        part = _concat(image_parts)
        rel = scene_image_file(k)
        shards.append(ShardRecord(rel, "image", -1, len(part["crop"]), write_shard(Path(root) / rel, part),
                                  split=split, scene=k).to_json())
    if view_parts:
        part = {**_concat(view_parts), **_concat(grasp_parts)}
        rel = scene_cloud_file(k)
        shards.append(ShardRecord(rel, "cloud", -1, len(part["grasp_index"]), write_shard(Path(root) / rel, part),
                                  split=split, scene=k).to_json())
    result = {"index": k, "status": "rendered", "kind": kind, "split": split, "members": [m[0] for m in members],
              "placed": [members[o.uid][0] for o in placed], "num_views": sc.views_per_scene,
              "neighbour_collisions": n_hit, "shards": shards, "timings": timings}
    if sc.has_containers:
        result["wall_collisions"] = n_wall
    return result
