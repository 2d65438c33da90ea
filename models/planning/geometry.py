"""Pure geometry of planned grasps: non-maximum suppression, image projection of 6-DoF poses, box clearance.

Inference stage (planning): arrays in, arrays out, used by :mod:`models.planning.planner` and the benchmarks.
Frames: camera frame OpenCV, gripper frame of docs/conventions.md; metres and radians.
"""

from __future__ import annotations

import numpy as np

from dataset_gen.camera import project
from dataset_gen.gripper import GripperSpec
from models.planning.image_sampler import Plane, wrap_angle

__all__ = ["select_top_k", "project_poses", "boxes_clear_of_plane", "boxes_clear_of_points", "view_rotation"]



def view_rotation(normal: np.ndarray, min_tilt: float = 0.0) -> np.ndarray | None:
    """The smallest rotation that shows an oblique view of a support plane as a top-down one.

    The 6-DoF networks were trained on views within 10 degrees of vertical, where the support's normal (towards
    the camera) is about the camera's -z. Rotating an oblique view's cloud by this rotation (about its centroid)
    shows it to them upright; the grasps they return are rotated back.

    Args:
        normal: (3,) support plane normal in the camera frame, towards the camera (any length > 0).
        min_tilt: Views whose tilt (the angle between ``normal`` and -z) is at most this are left as they are, rad.

    Returns:
        (3, 3) rotation ``V`` (camera frame -> the networks' frame: ``x_net = V x_cam``) with ``V n`` along -z,
        about the axis ``n x -z`` (so the image's own roll is kept); None when the tilt is at most ``min_tilt``.
    """
    n = np.asarray(normal, dtype=float).reshape(3)
    length = float(np.linalg.norm(n))
    if not np.isfinite(length) or length == 0.0 or not min_tilt >= 0.0:
        raise ValueError(f"view_rotation: a finite non-zero normal and min_tilt >= 0 expected, got {normal}, "
                         f"{min_tilt}")
    n = n / length
    down = np.array([0.0, 0.0, -1.0])
    tilt = float(np.arccos(np.clip(n @ down, -1.0, 1.0)))
    if tilt <= min_tilt:
        return None
    axis = np.cross(n, down)
    s = float(np.linalg.norm(axis))
    axis = axis / s if s > 1e-12 else np.array([1.0, 0.0, 0.0])  # facing away (tilt pi): any axis in the image
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(tilt) * k + (1.0 - np.cos(tilt)) * (k @ k)


def select_top_k(scores: np.ndarray, k: int, *, centers: np.ndarray, axes: np.ndarray, min_dist: float,
                 max_axis_angle: float) -> np.ndarray:
    """Greedy non-maximum suppression: indices of up to ``k`` best grasps, none a near-duplicate of a better one.

    Args:
        scores: (N,) higher is better; NaN entries are never picked.
        k: How many to return.
        centers: (N, D) grasp centres (pixels or metres).
        axes: (N, D') closing-axis unit vectors (sign-free comparison: the jaws are symmetric).
        min_dist: Grasps closer than this to a picked one ...
        max_axis_angle: ... and with closing axes within this angle (rad) are duplicates.

    Returns:
        (<= k,) int indices, best first.
    """
    order = np.argsort(-np.where(np.isnan(scores), -np.inf, scores), kind="stable")
    order = order[~np.isnan(scores[order])]
    cos_tol = np.cos(max_axis_angle)
    picked: list[int] = []
    for i in order:
        if picked:
            p = np.asarray(picked)
            near = np.linalg.norm(centers[p] - centers[i], axis=1) < min_dist
            aligned = np.abs(axes[p] @ axes[i]) >= cos_tol
            if np.any(near & aligned):
                continue
        picked.append(int(i))
        if len(picked) == k:
            break
    return np.asarray(picked, dtype=int)


def project_poses(T_cam_grasp: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Image description of 6-DoF grasps: centre pixel, closing-axis angle in the image, depth.

    Args:
        T_cam_grasp: (N, 4, 4) gripper poses in the camera frame.
        K: (3, 3) intrinsics.

    Returns:
        u, v (N,) px; angle (N,) rad in [-pi/2, pi/2) of the image of the closing axis through the centre (the
        derivative of the projection); depth (N,) m along camera z.
    """
    c = T_cam_grasp[:, :3, 3]
    x = T_cam_grasp[:, :3, 0]
    z = c[:, 2]
    u, v = project(c, K)
    du = K[0, 0] * (x[:, 0] * z - c[:, 0] * x[:, 2]) / z**2 + K[0, 1] * (x[:, 1] * z - c[:, 1] * x[:, 2]) / z**2
    dv = K[1, 1] * (x[:, 1] * z - c[:, 1] * x[:, 2]) / z**2
    return u, v, wrap_angle(np.arctan2(dv, du)), z.copy()


def boxes_clear_of_plane(T_cam_grasp: np.ndarray, width: np.ndarray, gripper: GripperSpec, plane: Plane,
                         clearance: float = 0.0) -> np.ndarray:
    """Which grasps keep every corner of the gripper's collision boxes at least ``clearance`` above a plane.

    Args:
        T_cam_grasp: (N, 4, 4) camera-frame poses.
        width: (N,) jaw openings, m (clipped into the gripper's range).
        gripper: Gripper (``collision_boxes``).
        plane: Table plane in the camera frame.
        clearance: Smallest allowed corner height, m.

    Returns:
        (N,) bool.
    """
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    out = np.ones(len(T_cam_grasp), dtype=bool)
    w = np.clip(np.asarray(width, dtype=float), gripper.min_opening, gripper.max_opening)
    for i in range(len(T_cam_grasp)):
        ext, cen = gripper.collision_boxes(float(w[i]))
        corners = (cen[:, None] + 0.5 * ext[:, None] * signs[None]).reshape(-1, 3)
        pts = corners @ T_cam_grasp[i, :3, :3].T + T_cam_grasp[i, :3, 3]
        out[i] = bool(np.all(plane.height(pts) >= clearance))
    return out


def boxes_clear_of_points(T_cam_grasp: np.ndarray, width: np.ndarray, gripper: GripperSpec, points: np.ndarray,
                          *, open_margin: float = 0.01, margin: float = 0.0, max_inside: int = 0) -> np.ndarray:
    """Which grasps keep the observed points out of the gripper's collision boxes (jaws open to width + margin).

    Args:
        T_cam_grasp: (N, 4, 4) camera-frame poses.
        width: (N,) jaw widths, m; the fingers stand at ``min(width + open_margin, max_opening)``.
        gripper: Gripper (``collision_boxes``).
        points: (P, 3) camera-frame points of the scene (e.g. the segmented object).
        open_margin: Opening beyond the width, m (the physics check's ``open_margin``).
        margin: Boxes are grown by this much on every side, m.
        max_inside: A grasp collides when more than this many points lie inside its boxes.

    Returns:
        (N,) bool, True = clear.
    """
    T = np.asarray(T_cam_grasp, dtype=float)
    out = np.ones(len(T), dtype=bool)
    if len(T) == 0 or len(points) == 0:
        return out
    pts = np.asarray(points, dtype=np.float32)
    opening = np.minimum(np.asarray(width, dtype=float) + open_margin, gripper.max_opening)
    for i in range(len(T)):
        ext, cen = gripper.collision_boxes(float(np.clip(opening[i], gripper.min_opening, gripper.max_opening)))
        local = (pts - T[i, :3, 3].astype(np.float32)) @ T[i, :3, :3].astype(np.float32)  # into the gripper frame
        inside = np.zeros(len(pts), dtype=bool)
        for e, c in zip(ext, cen):
            inside |= np.all(np.abs(local - c.astype(np.float32)) <= e.astype(np.float32) / 2 + margin, axis=1)
        out[i] = int(inside.sum()) <= max_inside
    return out
