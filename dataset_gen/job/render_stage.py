"""Stage 2 of the dataset job: render one labelled object's views and write its image, cloud and preview shards.

Dataset job, after ``pipeline.label_object``: reads ``objects/obj_<i>.npz``, renders each stable pose from
sampled views (``observe``), and turns each view into GQ-CNN crop rows and a partial cloud with camera-frame
6-DoF grasps. One function per job: load, render a view, image rows, cloud rows, and the shard writers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from dataset_gen.job.config import DatasetConfig
from dataset_gen.job.layout import STREAMS, cloud_file, image_file, object_file, preview_file, stage_rngs
from dataset_gen.job.storage import ShardRecord, read_shard, write_shard
from dataset_gen.objects import GraspableObject, object_from_arrays
from dataset_gen.observe.noise import apply_depth_noise, pick_noise
from dataset_gen.observe.render import OBJECT_ID_START, render_depth
from dataset_gen.observe.viewpoints import Camera, sample_views
from dataset_gen.observe.views import (
    crop_grasps,
    depth_to_points,
    farthest_point_sampling,
    grasps_above_table,
    project_planar_grasps,
)

__all__ = [
    "LabelledObject",
    "load_labelled_object",
    "render_view",
    "render_view_pair",
    "image_rows",
    "cloud_rows",
    "cloud_view",
    "cloud_grasps",
    "write_image_shards",
    "write_cloud_shards",
    "write_preview",
    "render_object",
]

Rows = dict[str, list[np.ndarray]]


@dataclass(frozen=True)
class LabelledObject:
    """One object as stage 1 wrote it.

    Attributes:
        obj: The object (mesh, stable poses, centre of mass) rebuilt from its shard.
        T_obj_grasp: (N, 4, 4) grasp poses in the object frame, m.
        widths: (N,) grasp opening widths, m.
        valid: (N,) bool, the sampler found both contacts.
        labels: Label name (e.g. ``analytic/epsilon``) -> (N,) float32 values.
    """

    obj: GraspableObject
    T_obj_grasp: np.ndarray
    widths: np.ndarray
    valid: np.ndarray
    labels: dict[str, np.ndarray]


def load_labelled_object(root: str | Path, index: int, object_id: str, object_sha: str) -> LabelledObject:
    """Read object ``index``'s shard (checksum verified) and split it into object, grasps and labels.

    Raises:
        StorageError: The shard is missing or its sha256 differs from ``object_sha``.
    """
    data = read_shard(Path(root) / object_file(index), object_sha)
    label_keys = sorted(k for k in data if k.startswith("grasps/qualities/"))
    return LabelledObject(
        obj=object_from_arrays(data, object_id),
        T_obj_grasp=data["grasps/transforms"],
        widths=data["grasps/widths"],
        valid=data["grasps/valid"].astype(bool),
        labels={k[len("grasps/qualities/"):]: data[k] for k in label_keys},
    )


def render_view(cfg: DatasetConfig, mesh_world: Any, T_world_cam: np.ndarray,
                rng: np.random.Generator) -> tuple[Camera, np.ndarray, np.ndarray]:
    """Render the object mesh (world frame) on the table from ``T_world_cam`` and add sensor noise.

    Returns:
        camera: The posed camera.
        depth: (H, W) float32 depth along camera z, m, 0 = no reading (``cfg.noise`` or one of ``cfg.noise_mix``).
        seg: (H, W) int32 segmentation (``OBJECT_ID_START`` on the object).
    """
    camera, depth, _, seg = render_view_pair(cfg, mesh_world, T_world_cam, rng)
    return camera, depth, seg


def render_view_pair(cfg: DatasetConfig, mesh_world: Any, T_world_cam: np.ndarray,
                     rng: np.random.Generator) -> tuple[Camera, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`render_view`, with the noise-free render too: ``(camera, depth, clean_depth, seg)`` (same draws)."""
    camera = cfg.camera.camera(T_world_cam)
    clean, seg = render_depth([(mesh_world, OBJECT_ID_START)], camera)
    depth = apply_depth_noise(clean, pick_noise(cfg.noise, cfg.noise_mix, rng), rng)
    return camera, depth, clean, seg


def _label_columns(labels: dict[str, np.ndarray], sel: np.ndarray) -> dict[str, np.ndarray]:
    return {f"label/{k}": v[sel].astype(np.float32) for k, v in labels.items()}


def cloud_view(points: np.ndarray, T_cam_obj: np.ndarray, T_world_cam: np.ndarray,
               ids: dict[str, int]) -> dict[str, np.ndarray]:
    """The view columns of a cloud shard row: ``points`` (1, P, 3) float32, poses (1, 4, 4), ``view_<id>`` (1,)."""
    return {"points": points[None].astype(np.float32), "T_cam_obj": T_cam_obj[None], "T_world_cam": T_world_cam[None],
            **{f"view_{k}": np.array([v], np.int32) for k, v in ids.items()}}


def cloud_grasps(T_cam_grasp: np.ndarray, lab: LabelledObject, sel: np.ndarray) -> dict[str, np.ndarray]:
    """The grasp columns of a cloud shard: ``grasp_index``, ``grasp_pose`` (camera frame), ``grasp_width``, labels."""
    return {"grasp_index": sel.astype(np.int32), "grasp_pose": T_cam_grasp[sel].astype(np.float32),
            "grasp_width": lab.widths[sel].astype(np.float32), **_label_columns(lab.labels, sel)}


def image_rows(cfg: DatasetConfig, camera: Camera, depth: np.ndarray, T_cam_grasp: np.ndarray,
               lab: LabelledObject, clear: np.ndarray, ids: dict[str, int]) -> dict[str, np.ndarray] | None:
    """GQ-CNN rows of one view: a crop per grasp whose closing axis lies near the image plane.

    Args:
        cfg: Dataset config (``image`` options).
        camera: The view's camera.
        depth: (H, W) depth image, m.
        T_cam_grasp: (N, 4, 4) every grasp in the camera frame.
        lab: The labelled object (widths, labels).
        clear: (N,) bool, valid grasps clear of the table.
        ids: ``object_index``, ``pose_index``, ``view_index`` of this view.

    Returns:
        Column name -> (M, ...) arrays (``crop`` (M, out, out) float32 m, ``center`` (M, 2) px (u, v), ``angle``
        rad, ``grasp_depth`` m, ``width`` m, ``grasp_index`` into the object's grasps, ids, ``label/*``), or
        None when no grasp projects.
    """
    planar = project_planar_grasps(
        T_cam_grasp, lab.widths, camera.K, image_size=(camera.height, camera.width),
        planar_tol_rad=np.deg2rad(cfg.image.planar_tol_deg), margin=cfg.image.crop_size // 2,
    )
    sel = np.flatnonzero(planar.valid & clear)
    if not len(sel):
        return None
    centers = np.stack([planar.u[sel], planar.v[sel]], axis=1)
    crops = crop_grasps(depth, centers, planar.angle[sel], crop_size=cfg.image.crop_size,
                        out_size=cfg.image.out_size, inpaint=cfg.image.inpaint)
    return {
        "crop": crops.astype(np.float32),
        "grasp_depth": planar.depth[sel].astype(np.float32),
        "center": centers.astype(np.float32),
        "angle": planar.angle[sel].astype(np.float32),
        "width": lab.widths[sel].astype(np.float32),
        "grasp_index": sel.astype(np.int32),
        **{k: np.full(len(sel), v, dtype=np.int32) for k, v in ids.items()},
        **_label_columns(lab.labels, sel),
    }


def preview_arrays(depth: np.ndarray, camera: Camera, rows: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The preview of an object: the first view with image rows, its full depth image and grasp centres."""
    return {
        "preview/depth": depth.astype(np.float32), "preview/K": camera.K,
        "preview/center": rows["center"], "preview/angle": rows["angle"],
        "preview/width": rows["width"], "preview/grasp_index": rows["grasp_index"].astype(np.int64),
    }


def cloud_rows(cfg: DatasetConfig, camera: Camera, depth: np.ndarray, seg: np.ndarray, T_cam_grasp: np.ndarray,
               T_cam_obj: np.ndarray, T_world_cam: np.ndarray, lab: LabelledObject, clear: np.ndarray,
               ids: dict[str, int], rng: np.random.Generator
               ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]] | None:
    """The partial cloud of one view and its camera-frame grasps.

    Returns:
        view: ``points`` (1, P, 3) float32 camera frame, m (farthest point sampled from the object's pixels),
            ``T_cam_obj`` / ``T_world_cam`` (1, 4, 4), ``view_*`` ids (1,).
        grasps: ``grasp_index`` (G,), ``grasp_pose`` (G, 4, 4) camera frame, ``grasp_width`` (G,) m, ``label/*``;
            ``grasp_view`` is left for the caller (the view's row in the object's cloud arrays).
        None when the view sees fewer than 16 object points or no grasp is clear of the table.
    """
    points = depth_to_points(depth, camera.K, mask=seg == OBJECT_ID_START)
    sel = np.flatnonzero(clear)
    if len(points) < 16 or not len(sel):
        return None
    idx = farthest_point_sampling(points, cfg.cloud.num_points, rng)
    view = cloud_view(points[idx], T_cam_obj, T_world_cam, {"object_index": ids["object_index"],
                                                             "pose_index": ids["pose_index"],
                                                             "index": ids["view_index"]})
    return view, cloud_grasps(T_cam_grasp, lab, sel)


def write_image_shards(root: str | Path, index: int, rows: Rows, shard_size: int) -> list[dict]:
    """Concatenate an object's image rows and write them in shards of ``shard_size`` rows; returns the records."""
    if not rows:
        return []
    image = {k: np.concatenate(v) for k, v in rows.items()}
    n = len(image["crop"])
    records = []
    for k, start in enumerate(range(0, n, shard_size)):
        rel = image_file(index, k)
        part = {key: arr[start:start + shard_size] for key, arr in image.items()}
        sha = write_shard(Path(root) / rel, part)
        records.append(ShardRecord(rel, "image", index, len(part["crop"]), sha).to_json())
    return records


def write_cloud_shards(root: str | Path, index: int, views: Rows, grasps: Rows, shard_size: int) -> list[dict]:
    """Write an object's clouds in shards of ``shard_size`` views, each with the grasps of its views.

    ``grasp_view`` is renumbered to the row of its view inside the shard.
    """
    if not views:
        return []
    views_arr = {k: np.concatenate(v) for k, v in views.items()}
    grasps_arr = {k: np.concatenate(v) for k, v in grasps.items()}
    nv = len(views_arr["points"])
    records = []
    for k, start in enumerate(range(0, nv, shard_size)):
        stop = start + shard_size
        gsel = (grasps_arr["grasp_view"] >= start) & (grasps_arr["grasp_view"] < stop)
        part = {key: arr[start:stop] for key, arr in views_arr.items()}
        part.update({key: arr[gsel] for key, arr in grasps_arr.items()})
        part["grasp_view"] = part["grasp_view"] - start
        rel = cloud_file(index, k)
        sha = write_shard(Path(root) / rel, part)
        records.append(ShardRecord(rel, "cloud", index, int(gsel.sum()), sha).to_json())
    return records


def write_preview(root: str | Path, index: int, preview: dict[str, np.ndarray]) -> list[dict]:
    """Write the object's preview shard (nothing when no view had image rows)."""
    if not preview:
        return []
    rel = preview_file(index)
    sha = write_shard(Path(root) / rel, preview)
    return [ShardRecord(rel, "preview", index, 1, sha).to_json()]


def _append(store: Rows, arrays: dict[str, np.ndarray]) -> None:
    for k, v in arrays.items():
        store.setdefault(k, []).append(np.asarray(v))


def render_object(cfg: DatasetConfig, index: int, object_id: str, object_sha: str, root: str) -> dict[str, Any]:
    """Work unit of stage 2: render views of one labelled object and write its image and cloud shards.

    Random draws come from the object's ``render`` stream only, in a fixed order per pose: the views, then per
    view the depth noise and the cloud's farthest point sampling.

    Returns:
        A JSON-able result: shard records, number of views and timings.
    """
    rng = stage_rngs(cfg.seed, object_id, STREAMS)["render"]
    timings = {"render": 0.0, "crop": 0.0, "cloud": 0.0}
    lab = load_labelled_object(root, index, object_id, object_sha)
    obj = lab.obj
    image: Rows = {}
    cloud_views: Rows = {}
    cloud_grasps: Rows = {}
    preview: dict[str, np.ndarray] = {}
    num_views = 0
    for pose_index in range(min(cfg.max_poses, len(obj.stable_poses))):
        T_world_obj = obj.stable_poses[pose_index]
        T_world_grasp = T_world_obj @ lab.T_obj_grasp
        clear = lab.valid & grasps_above_table(T_world_grasp, cfg.gripper, cfg.cloud.table_clearance)
        mesh_world = obj.mesh.copy()
        mesh_world.apply_transform(T_world_obj)
        target = trimesh.transformations.transform_points(obj.center_mass[None], T_world_obj)[0]
        views = sample_views(cfg.camera, cfg.camera.views_per_pose, rng, target=target)
        for view_index, T_world_cam in enumerate(views):
            t0 = time.perf_counter()
            camera, depth, clean, seg = render_view_pair(cfg, mesh_world, T_world_cam, rng)
            timings["render"] += time.perf_counter() - t0
            num_views += 1
            T_cam_world = np.linalg.inv(T_world_cam)
            T_cam_obj = T_cam_world @ T_world_obj
            T_cam_grasp = T_cam_world @ T_world_grasp
            ids = {"object_index": index, "pose_index": pose_index, "view_index": view_index}
            if cfg.image.enabled:
                t0 = time.perf_counter()
                rows = image_rows(cfg, camera, depth, T_cam_grasp, lab, clear, ids)
                if rows is not None:
                    _append(image, rows)
                    if not preview:
                        preview = preview_arrays(depth, camera, rows)
                timings["crop"] += time.perf_counter() - t0
            if cfg.cloud.enabled:
                t0 = time.perf_counter()
                found = cloud_rows(cfg, camera, clean if cfg.cloud.clean_depth else depth, seg, T_cam_grasp,
                                   T_cam_obj, T_world_cam, lab, clear, ids, rng)
                if found is not None:
                    view, grasps = found
                    row = sum(len(a) for a in cloud_views.get("points", []))
                    _append(cloud_views, view)
                    _append(cloud_grasps, {"grasp_view": np.full(len(grasps["grasp_index"]), row, np.int32),
                                           **grasps})
                timings["cloud"] += time.perf_counter() - t0

    shards = write_image_shards(root, index, image, cfg.shard_size)
    shards += write_cloud_shards(root, index, cloud_views, cloud_grasps, cfg.shard_size)
    shards += write_preview(root, index, preview)
    return {"index": index, "status": "rendered", "shards": shards, "num_views": num_views, "timings": timings}
