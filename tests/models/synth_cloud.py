"""A small SYNTHETIC cloud dataset in the exact on-disk format of ``python -m dataset_gen`` (tests only).

Objects are boxes and cylinders whose good grasps are known analytically (closing across a thin extent,
through the mid-plane, pads inside the object); negatives are the same grasps pulled back so the fingers miss
(plus random poses). Clouds are the camera-facing surface samples of the convex object (exact visibility for a
convex shape), in the camera frame (OpenCV), like the real renders. Labels:

* positives: ``analytic/robust_epsilon`` 0.01, ``analytic/epsilon`` 0.02, ``analytic/force_closure`` 1,
  ``physics/success_rate`` 1;
* negatives: 0 for all of them; a few rows get NaN (not computable) to exercise NaN handling.

Layout: ``objects/obj_XXXXX.npz``, ``cloud/obj_XXXXX_000.npz``, ``manifest.json`` (graspq-dataset/1) with
object-wise splits given by ``splits``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from dataset_gen.config import to_dict
from dataset_gen.grasps import grasp_poses
from dataset_gen.gripper import GripperSpec
from dataset_gen.job.storage import Manifest, ShardRecord, write_shard
from dataset_gen.observe.views import grasps_above_table

__all__ = ["SHAPES", "make_synthetic_dataset", "object_grasps", "visible_cloud", "look_at", "one_thread"]


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Run a test module's tiny networks on one torch thread (several threads only add contention here)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)

SHAPES: tuple[tuple[str, tuple[float, ...]], ...] = (
    ("box", (0.04, 0.06, 0.10)),
    ("cylinder", (0.025, 0.10)),
    ("box", (0.03, 0.08, 0.07)),
    ("cylinder", (0.02, 0.08)),
    ("box", (0.05, 0.05, 0.09)),
    ("cylinder", (0.03, 0.07)),
)
"""(shape, size): box (x, y, z) extents; cylinder (radius, height) with its axis along z. Metres."""


def _mesh(shape: str, size: Sequence[float]) -> trimesh.Trimesh:
    if shape == "box":
        return trimesh.creation.box(extents=size)
    return trimesh.creation.cylinder(radius=size[0], height=size[1], sections=32)


def _rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=float)


def _stable_poses(shape: str, size: Sequence[float]) -> np.ndarray:
    """Two resting poses T_table_obj: upright and tipped over by 90 degrees about x."""
    z_up = size[2] / 2 if shape == "box" else size[1] / 2
    z_tip = size[1] / 2 if shape == "box" else size[0]
    poses = np.tile(np.eye(4), (2, 1, 1))
    poses[0, 2, 3] = z_up
    poses[1, :3, :3] = _rot_x(np.pi / 2)
    poses[1, 2, 3] = z_tip
    return poses


def object_grasps(shape: str, size: Sequence[float], gripper: GripperSpec, rng: np.random.Generator,
                  num: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """Analytically good grasps in the object frame.

    Returns:
        (num, 4, 4) T_obj_grasp and (num,) contact widths, m.
    """
    centers, axes, approaches, widths = [], [], [], []
    if shape == "box":
        ext = np.asarray(size, dtype=float)
        options = [(i, j) for i in range(3) for j in range(3) if i != j and ext[i] < 0.9 * gripper.max_opening]
        for _ in range(num):
            i, j = options[rng.integers(len(options))]  # closing along i, approach along +-j
            k = 3 - i - j
            sign = rng.choice([-1.0, 1.0])
            depth = rng.uniform(0.012, min(0.03, ext[j] - 0.005))
            c = np.zeros(3)
            c[j] = sign * (ext[j] / 2 - depth)  # pads `depth` inside the face the gripper comes from
            c[k] = rng.uniform(-1, 1) * max(ext[k] / 2 - 0.012, 0.0)
            a = np.zeros(3)
            a[i] = 1.0
            z = np.zeros(3)
            z[j] = -sign
            centers.append(c), axes.append(a * rng.choice([-1.0, 1.0])), approaches.append(z), widths.append(ext[i])
    else:
        r, h = size
        for _ in range(num):
            theta = rng.uniform(0, 2 * np.pi)
            a = np.array([np.cos(theta), np.sin(theta), 0.0])
            if rng.random() < 0.5:  # from the top (or bottom) cap, along the axis
                sign = rng.choice([-1.0, 1.0])
                depth = rng.uniform(0.012, 0.03)
                c = np.array([0.0, 0.0, sign * (h / 2 - depth)])
                z = np.array([0.0, 0.0, -sign])
            else:  # from the side, centre on the axis
                c = np.array([0.0, 0.0, rng.uniform(-1, 1) * (h / 2 - 0.012)])
                z = np.cross([0.0, 0.0, 1.0], a) * rng.choice([-1.0, 1.0])
            centers.append(c), axes.append(a), approaches.append(z), widths.append(2 * r)
    T = grasp_poses(np.array(centers), np.array(axes), np.array(approaches))
    return T, np.array(widths)


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """T_world_cam of an OpenCV camera at ``eye`` looking at ``target`` (y axis towards world -z)."""
    z = target - eye
    z = z / np.linalg.norm(z)
    down = np.array([0.0, 0.0, -1.0])
    y = down - (down @ z) * z
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def visible_cloud(mesh_world: trimesh.Trimesh, eye: np.ndarray, num_points: int, rng: np.random.Generator,
                  noise: float = 0.0005) -> np.ndarray:
    """Camera-facing surface samples of a convex mesh (world frame, m), (num_points, 3)."""
    area = mesh_world.area_faces
    normals = mesh_world.face_normals
    centers = mesh_world.triangles_center
    facing = (np.einsum("ij,ij->i", normals, eye - centers) > 0) & (centers[:, 2] > 1e-3)
    prob = np.where(facing, area, 0.0)
    face = rng.choice(len(area), size=num_points, p=prob / prob.sum())
    u, v = rng.random((2, num_points))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    tri = mesh_world.triangles[face]
    pts = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    return pts + rng.normal(0.0, noise, pts.shape)


def _transform(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ T[:3, :3].T + T[:3, 3]


def make_synthetic_dataset(root: str | Path, *, splits: Sequence[str] = ("train", "train", "train", "train", "val",
                                                                         "test"),
                           num_points: int = 256, views_per_pose: int = 2, grasps_per_object: int = 48,
                           num_negatives: int = 48, seed: int = 0, gripper: GripperSpec | None = None) -> Path:
    """Write the synthetic dataset to ``root`` and return it.

    Args:
        root: Output folder (created).
        splits: Split of each object (object i uses ``SHAPES[i % len(SHAPES)]``).
        num_points: Points per cloud.
        views_per_pose: Camera views per stable pose (2 poses per object).
        grasps_per_object: Good grasps per object.
        num_negatives: Bad grasps per object (half "missed" pull-backs, half random poses).
        seed: Seed of every random draw.
        gripper: Gripper (default panda).
    """
    gripper = gripper or GripperSpec()
    root = Path(root)
    rng = np.random.default_rng(seed)
    objects, shards = [], []
    for index, split in enumerate(splits):
        shape, size = SHAPES[index % len(SHAPES)]
        mesh = _mesh(shape, size)
        T_pos, w_pos = object_grasps(shape, size, gripper, rng, grasps_per_object)
        # negatives: pull good grasps back along -approach so the pads miss; and random poses around the object
        n_miss = num_negatives // 2
        T_miss = T_pos[rng.integers(len(T_pos), size=n_miss)].copy()
        T_miss[:, :3, 3] -= T_miss[:, :3, 2] * rng.uniform(0.05, 0.08, (n_miss, 1))
        n_rand = num_negatives - n_miss
        from scipy.spatial.transform import Rotation

        T_rand = np.tile(np.eye(4), (n_rand, 1, 1))
        T_rand[:, :3, :3] = Rotation.random(n_rand, random_state=rng).as_matrix()
        T_rand[:, :3, 3] = rng.uniform(-0.06, 0.06, (n_rand, 3))
        T = np.concatenate([T_pos, T_miss, T_rand])
        widths = np.concatenate([w_pos, np.full(num_negatives, gripper.max_opening)])
        good = np.concatenate([np.ones(len(T_pos)), np.zeros(num_negatives)]).astype(np.float32)
        n = len(T)
        labels = {
            "analytic/robust_epsilon": good * 0.01,
            "analytic/gfo_margin": 0.5 + 1.5 * good,
            "analytic/epsilon": good * 0.02,
            "analytic/force_closure": good.copy(),
            "physics/success_rate": good.copy(),
        }
        nan_rows = rng.choice(np.flatnonzero(good == 0), size=2, replace=False)
        labels["analytic/robust_epsilon"][nan_rows] = np.nan
        contacts = np.full((n, 2, 3), np.nan)
        normals = np.full((n, 2, 3), np.nan)
        volume = float(mesh.volume)
        mass = max(500.0 * volume, 0.05)
        poses = _stable_poses(shape, size)
        obj_arrays = {
            "grasps/transforms": T, "grasps/widths": widths, "grasps/contacts": contacts, "grasps/normals": normals,
            "grasps/valid": np.ones(n, dtype=bool),
            **{f"grasps/qualities/{k}": v.astype(np.float32) for k, v in labels.items()},
            "mesh/vertices": np.asarray(mesh.vertices, dtype=np.float64),
            "mesh/faces": np.asarray(mesh.faces, dtype=np.int64),
            "object/mass": np.float64(mass), "object/center_mass": np.zeros(3),
            "object/inertia": np.asarray(mesh.moment_inertia, dtype=np.float64) * mass / volume,
            "object/stable_poses": poses, "object/stable_probs": np.array([0.6, 0.4]),
            "object/scale": np.float64(1.0),
        }
        rel = f"objects/obj_{index:05d}.npz"
        shards.append(ShardRecord(rel, "object", index, n, write_shard(root / rel, obj_arrays)))

        views: dict[str, list[np.ndarray]] = {}
        grasps: dict[str, list[np.ndarray]] = {}
        row = 0
        for pose_index, T_world_obj in enumerate(poses):
            mesh_world = mesh.copy()
            mesh_world.apply_transform(T_world_obj)
            T_world_grasp = T_world_obj @ T
            clear = grasps_above_table(T_world_grasp, gripper, 0.0)
            target = T_world_obj[:3, 3]
            for view_index in range(views_per_pose):
                azim = rng.uniform(0, 2 * np.pi)
                elev = rng.uniform(np.deg2rad(35), np.deg2rad(70))
                dist = rng.uniform(0.4, 0.6)
                eye = target + dist * np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim),
                                                np.sin(elev)])
                T_world_cam = look_at(eye, target)
                T_cam_world = np.linalg.inv(T_world_cam)
                pts = _transform(T_cam_world, visible_cloud(mesh_world, eye, num_points, rng))
                sel = np.flatnonzero(clear)
                for k, v in {
                    "points": pts[None].astype(np.float32), "T_cam_obj": (T_cam_world @ T_world_obj)[None],
                    "T_world_cam": T_world_cam[None], "view_object_index": np.array([index], np.int32),
                    "view_pose_index": np.array([pose_index], np.int32),
                    "view_index": np.array([view_index], np.int32),
                }.items():
                    views.setdefault(k, []).append(v)
                for k, v in {
                    "grasp_view": np.full(len(sel), row, np.int32), "grasp_index": sel.astype(np.int32),
                    "grasp_pose": (T_cam_world @ T_world_grasp[sel]).astype(np.float32),
                    "grasp_width": widths[sel].astype(np.float32),
                    **{f"label/{k}": v[sel].astype(np.float32) for k, v in labels.items()},
                }.items():
                    grasps.setdefault(k, []).append(v)
                row += 1
        cloud = {k: np.concatenate(v) for k, v in {**views, **grasps}.items()}
        rel = f"cloud/obj_{index:05d}_000.npz"
        shards.append(ShardRecord(rel, "cloud", index, len(cloud["grasp_view"]), write_shard(root / rel, cloud)))
        objects.append({"id": f"synthetic/{shape}_{index}", "index": index, "split": split,
                        "summary": {"shape": shape, "size": list(size)}})
    Manifest(config={"gripper": to_dict(gripper), "seed": seed, "synthetic": True}, config_hash="synthetic",
             version="0.1.0", objects=objects, shards=shards).save(root)
    return root
