"""Losses of the 6-DoF sampler as pure functions (tensors in, tensors out).

* :func:`control_point_l1`: mean L1 distance between the gripper control points of two grasps, minimised over
  the 180-degree jaw flip of the target (a parallel-jaw grasp and its flip are the same physical grasp), so
  no rotation ambiguity leaks into the loss (6-DoF GraspNet).
* :func:`kl_divergence`: KL(q(z) || N(0, I)) of a diagonal Gaussian, summed over the latent dimensions.
* :func:`kl_weight`: the annealed KL weight at a training step (:class:`KLSchedule`).

Control points follow :meth:`dataset_gen.gripper.GripperSpec.control_points`: palm centre, left/right finger
base, left/right tip, in the gripper frame (x = closing axis, z = approach), metres.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch

from dataset_gen.gripper import GripperSpec
from models.sixdof.geometry import transform_points

__all__ = [
    "KLSchedule",
    "FLIP_ORDER",
    "gripper_control_points",
    "control_point_l1",
    "grasp_control_point_l1",
    "kl_divergence",
    "kl_weight",
]

FLIP_ORDER = (0, 2, 1, 4, 3)
"""Control-point permutation of the 180-degree jaw flip (rotation by pi about the approach axis z)."""


def gripper_control_points(gripper: GripperSpec, width: torch.Tensor | None = None, *,
                           shape: tuple[int, ...] = (), dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Control points in the gripper frame, differentiable in the width.

    Args:
        gripper: Gripper geometry (``palm_z``, ``tip_z``, ``max_opening``).
        width: (...) jaw openings, m; None: fully open (``max_opening``), broadcast to ``shape``.
        shape: Batch shape used when ``width`` is None.
        dtype: Output dtype.

    Returns:
        (..., 5, 3) points, m, in the order of ``GripperSpec.control_points``.
    """
    if width is None:
        width = torch.full(shape, gripper.max_opening, dtype=dtype)
    h = width.to(dtype) / 2.0
    zero = torch.zeros_like(h)
    zb = torch.full_like(h, gripper.palm_z)
    zt = torch.full_like(h, gripper.tip_z)
    pts = [(zero, zero, zb), (-h, zero, zb), (h, zero, zb), (-h, zero, zt), (h, zero, zt)]
    return torch.stack([torch.stack(p, dim=-1) for p in pts], dim=-2)


def control_point_l1(pred: torch.Tensor, target: torch.Tensor, target_flipped: torch.Tensor | None = None
                     ) -> torch.Tensor:
    """Mean absolute difference of control points, min over the target and its jaw flip.

    Args:
        pred: (..., K, 3) predicted control points (parent frame).
        target: (..., K, 3) target control points.
        target_flipped: (..., K, 3) target control points of the flipped grasp; default: ``target`` with the
            left/right points swapped (:data:`FLIP_ORDER`, the 5-point set).

    Returns:
        (...) per-grasp loss, same units as the points; 0 for identical or flipped grasps.
    """
    if target_flipped is None:
        target_flipped = target[..., list(FLIP_ORDER), :]
    a = (pred - target).abs().mean(dim=(-1, -2))
    b = (pred - target_flipped).abs().mean(dim=(-1, -2))
    return torch.minimum(a, b)


def grasp_control_point_l1(R_pred: torch.Tensor, t_pred: torch.Tensor, R_true: torch.Tensor, t_true: torch.Tensor,
                           gripper: GripperSpec, width_pred: torch.Tensor | None = None,
                           width_true: torch.Tensor | None = None, scale: float = 1.0) -> torch.Tensor:
    """Flip-invariant control-point L1 between grasp poses.

    Args:
        R_pred, R_true: (..., 3, 3) gripper rotations in one frame.
        t_pred, t_true: (..., 3) grasp centres, m.
        gripper: Gripper geometry.
        width_pred, width_true: (...) jaw openings, m (None: fully open for both).
        scale: Divide the points by this length (m) first, e.g. 0.1 to work in units of 10 cm.

    Returns:
        (...) per-grasp loss in units of ``scale``.
    """
    shape = t_pred.shape[:-1]
    cp_pred = gripper_control_points(gripper, width_pred, shape=shape, dtype=t_pred.dtype)
    cp_true = gripper_control_points(gripper, width_true, shape=shape, dtype=t_pred.dtype)
    pred = transform_points(R_pred, t_pred, cp_pred) / scale
    true = transform_points(R_true, t_true, cp_true) / scale
    return control_point_l1(pred, true)


def kl_divergence(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, diag(exp(logvar))) || N(0, I)), summed over the last dimension: (...)."""
    return -0.5 * (1.0 + logvar - mu.pow(2) - logvar.exp()).sum(-1)


@dataclass(frozen=True)
class KLSchedule:
    """Annealed KL weight.

    Attributes:
        weight: Final weight.
        schedule: "constant" (always ``weight``), "linear" (``start`` -> ``weight`` over ``warmup_steps``),
            "cosine" (half-cosine ramp over ``warmup_steps``).
        warmup_steps: Length of the ramp, optimiser steps.
        start: Weight at step 0 for the ramps.
    """

    weight: float = 0.01
    schedule: Literal["constant", "linear", "cosine"] = "linear"
    warmup_steps: int = 500
    start: float = 0.0

    def __post_init__(self) -> None:
        if self.weight < 0 or self.start < 0 or self.warmup_steps < 0:
            raise ValueError(f"kl: weight, start and warmup_steps must be >= 0, got {self}")


_RAMPS: dict[str, Callable[[float], float]] = {
    "constant": lambda f: 1.0,
    "linear": lambda f: f,
    "cosine": lambda f: 0.5 - 0.5 * math.cos(math.pi * f),
}


def kl_weight(step: int, schedule: KLSchedule) -> float:
    """KL weight at optimiser step ``step`` (>= 0)."""
    if schedule.schedule == "constant":
        return schedule.weight
    frac = 1.0 if schedule.warmup_steps == 0 else min(max(step, 0) / schedule.warmup_steps, 1.0)
    return schedule.start + (schedule.weight - schedule.start) * _RAMPS[schedule.schedule](frac)
