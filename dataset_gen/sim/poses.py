"""Small pose helpers of the physics trial: translations, pose sweeps, relative motion, input checks.

Pipeline stage 3 (labels, physics): pure numpy, shared by :mod:`dataset_gen.sim.world` and
:mod:`dataset_gen.sim.trial`.
"""

from __future__ import annotations

import math

import numpy as np

from dataset_gen.sim.config import PhysicsError
from dataset_gen.sim.hand import pose_to_pq

__all__ = ["translation", "poses_along", "poses_about_x", "relative_motion", "principal_frame", "check_pose"]


def translation(z: float = 0.0, x: float = 0.0, y: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def poses_along(T: np.ndarray, offsets: np.ndarray, *, world_z: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``T`` shifted by each offset (n,) along its own z axis (or world z): (n, 3) positions, (n, 4) quats."""
    axis = np.array([0.0, 0.0, 1.0]) if world_z else T[:3, 2]
    pos = T[:3, 3] + np.asarray(offsets, dtype=float)[:, None] * axis
    quat = np.repeat(np.asarray(pose_to_pq(T)[1])[None], len(pos), axis=0)
    return pos, quat


def poses_about_x(T: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``T @ Rx(angle)`` for each angle (n,): (n, 3) positions, (n, 4) [x, y, z, w] quaternions."""
    angles = np.asarray(angles, dtype=float)
    x, y, z, w = pose_to_pq(T)[1]
    s, c = np.sin(angles / 2.0), np.cos(angles / 2.0)
    # q_T * (sin(a/2), 0, 0, cos(a/2))
    quat = np.stack([w * s + x * c, y * c + z * s, z * c - y * s, w * c - x * s], axis=1)
    return np.repeat(T[:3, 3][None], len(angles), axis=0), quat


def relative_motion(T_a0: np.ndarray, T_a1: np.ndarray) -> tuple[float, float]:
    """(m, rad) change between two poses of the object in the hand frame."""
    lin = float(np.linalg.norm(T_a1[:3, 3] - T_a0[:3, 3]))
    R = T_a0[:3, :3].T @ T_a1[:3, :3]
    ang = float(math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0))))
    return lin, ang


def principal_frame(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(moments (3,), R (3,3) right-handed) with ``inertia = R diag(moments) R^T``."""
    moments, R = np.linalg.eigh(0.5 * (inertia + inertia.T))
    if np.linalg.det(R) < 0:
        R[:, 2] *= -1
    return np.maximum(moments, 1e-9), R


def check_pose(T: np.ndarray, name: str) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise PhysicsError(f"{name}: expected a finite (4, 4) rigid transform, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise PhysicsError(f"{name}: expected a rigid transform (orthonormal right-handed rotation, last row 0 0 0 1)")
    return T

