"""Learned grasp evaluator P(success | cloud, grasp) (6-DoF GraspNet style), plain torch.

The object cloud is merged with points on the gripper (placed at the grasp pose), each point carrying an
indicator feature (0 = object, 1 = gripper), and the merged set goes through PointNet++ set abstraction:

* object levels 1..L-1 and the object centroids of level L are computed from the object points alone, once per
  cloud (their neighbourhoods ignore the gripper, which is what makes one cloud encoding serve many grasps);
* every gripper point is a level-L centroid whose ball-query neighbourhood is taken in the MERGED set (object
  level L-1 centroids with their features and the other gripper points), through the same level-L shared MLP;
* a global set abstraction pools object and gripper level-L points (indicator appended); its object half is
  cached per cloud (max pooling splits over the two halves exactly) and the halves are merged by a max
  (``merge: max``, one pool over the merged set) or side by side (``merge: concat``, the default);
* a small head gives the success logit.

Positions are in the centred cloud frame, metres. Gripper points lie on the open gripper (``max_opening``):
``finger_points`` per finger along the inner pad line from the finger base to the tip, the palm centre, the
wrist behind the palm and the grasp centre (:func:`gripper_points`). The point set is symmetric under the
180-degree jaw flip, so the score is (up to ball-query tie order) flip invariant.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from dataset_gen.gripper import GripperSpec
from models.checkpoint import load_module
from models.sixdof.geometry import transform_points
from models.sixdof.grasp_frame import GraspFrameCloud, GraspFrameConfig, GraspFrameEvaluator
from models.sixdof.pointnet import (
    PointNetConfig,
    SetAbstraction,
    SplitMLP,
    ball_query_from_distances,
    mlp_max_pool,
    square_distance,
)
from models.sixdof.vae import mlp

__all__ = ["EvaluatorModelConfig", "gripper_points", "EvaluatorCloud", "GraspEvaluator", "ARCHITECTURES",
           "Evaluator", "EvaluatorCache", "cache_rows", "cache_cat", "build_evaluator", "load_evaluator"]


@dataclass(frozen=True)
class EvaluatorModelConfig:
    """Architecture of :class:`GraspEvaluator` (stored in checkpoints as ``model_args``).

    Attributes:
        backbone: PointNet++ levels over the object cloud (at least 2; the last is shared with the gripper).
        gripper: Gripper geometry (gives the gripper points).
        finger_points: Points per finger along its inner pad line.
        gripper_radius: Ball-query radius around each gripper point in the merged set, m.
        gripper_nsample: Neighbours per gripper point.
        global_mlp: Widths of the global set abstraction.
        head: Hidden widths of the head.
        length_scale: Length unit for absolute positions, m.
        merge: How the pooled object and gripper halves of the global set abstraction meet: "max" (one max
            pool over the merged set, as in 6-DoF GraspNet) or "concat" (both pooled vectors side by side, so the
            object half cannot mask the gripper half; more robust on small datasets).
        arch: "pointnet2" (this module's :class:`GraspEvaluator`; ``backbone`` ... ``merge`` apply) or
            "grasp_frame" (:class:`models.sixdof.grasp_frame.GraspFrameEvaluator`: the cloud seen from the
            gripper; ``grasp_frame``, ``head`` and ``length_scale`` apply). Checkpoints without the key are
            "pointnet2".
        grasp_frame: Options of the grasp-frame architecture.
        head_skip: ``grasp_frame`` only: add a linear read-out of the head's input to the logit (zero at the
            start, so a warm start from a checkpoint without it begins with that checkpoint's scores). The head
            alone is Linear-ReLU-Linear: where every hidden unit is off, every grasp gets sigmoid(bias), and the
            best candidates tie there (docs/sampler.md).
    """

    backbone: PointNetConfig = field(default_factory=PointNetConfig)
    gripper: GripperSpec = field(default_factory=GripperSpec)
    finger_points: int = 3
    gripper_radius: float = 0.04
    gripper_nsample: int = 8
    global_mlp: tuple[int, ...] = (128, 128)
    head: tuple[int, ...] = (128,)
    length_scale: float = 0.1
    merge: Literal["max", "concat"] = "concat"
    arch: Literal["pointnet2", "grasp_frame"] = "pointnet2"
    grasp_frame: GraspFrameConfig = field(default_factory=GraspFrameConfig)
    head_skip: bool = False

    def __post_init__(self) -> None:
        if self.head_skip and self.arch != "grasp_frame":
            raise ValueError("evaluator model: head_skip needs arch: grasp_frame")
        if len(self.backbone.npoints) < 2:
            raise ValueError("evaluator model: backbone needs at least 2 set-abstraction levels")
        if self.finger_points < 2 or self.gripper_radius <= 0 or self.gripper_nsample < 1 or self.length_scale <= 0:
            raise ValueError(f"evaluator model: finger_points >= 2, gripper_radius > 0, gripper_nsample >= 1 and "
                             f"length_scale > 0 expected, got {self}")


def gripper_points(gripper: GripperSpec, finger_points: int = 3) -> np.ndarray:
    """Points on the open gripper in the gripper frame, m.

    Order: the -x finger (base to tip), the +x finger (base to tip), palm centre, wrist (palm back face), grasp
    centre.

    Returns:
        (2 * finger_points + 3, 3) array.
    """
    h = gripper.max_opening / 2.0
    z = np.linspace(gripper.palm_z, gripper.tip_z, finger_points)
    left = np.stack([np.full_like(z, -h), np.zeros_like(z), z], axis=1)
    right = left * np.array([-1.0, 1.0, 1.0])
    rest = np.array([[0.0, 0.0, gripper.palm_z], [0.0, 0.0, gripper.palm_z - gripper.palm_depth], [0.0, 0.0, 0.0]])
    return np.concatenate([left, right, rest], axis=0)


@dataclass
class EvaluatorCloud:
    """Per-cloud cache of :meth:`GraspEvaluator.encode_cloud`.

    Attributes:
        xyz: (B, M, 3) object centroids of level L-1 (the gripper points' neighbours), m.
        table: (B, M, H) their level-L first-layer term ``W_f f + W_xyz xyz / gripper_radius``.
        obj_global: (B, G) object half of the global pooled feature.
    """

    xyz: torch.Tensor
    table: torch.Tensor
    obj_global: torch.Tensor


class GraspEvaluator(nn.Module):
    """Success logit of grasps ``T_c_grasp`` on a (centred) object cloud."""

    def __init__(self, cfg: EvaluatorModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        bb = cfg.backbone
        levels = []
        c = 0
        for npoint, radius, nsample, widths in zip(bb.npoints, bb.radii, bb.nsamples, bb.mlps):
            levels.append(SetAbstraction(npoint, radius, nsample, c + 1, widths))  # +1: indicator feature
            c = widths[-1]
        self.levels = nn.ModuleList(levels)
        self.glob = SplitMLP(c + 1, cfg.global_mlp)
        width = cfg.global_mlp[-1] * (2 if cfg.merge == "concat" else 1)
        self.head = mlp([width, *cfg.head, 1])
        pts = torch.as_tensor(gripper_points(cfg.gripper, cfg.finger_points), dtype=torch.float32)
        self.register_buffer("gripper_xyz", pts, persistent=False)
        self.register_buffer("gripper_d2", torch.cdist(pts, pts) ** 2, persistent=False)

    @property
    def num_gripper_points(self) -> int:
        return int(self.gripper_xyz.shape[0])

    @staticmethod
    def _with_indicator(f: torch.Tensor | None, shape: tuple[int, ...], value: float) -> torch.Tensor:
        ind = torch.full((*shape, 1), value)
        return ind if f is None else torch.cat([f, ind.to(f.dtype)], dim=-1)

    def encode_cloud(self, points: torch.Tensor) -> EvaluatorCloud:
        """Cache the grasp-independent part for clouds (B, P, 3) (centred, m)."""
        B, P, _ = points.shape
        xyz, feats = points, self._with_indicator(None, (B, P), 0.0)
        for sa in self.levels[:-1]:
            level = sa(xyz, feats)
            xyz, feats = level.xyz, self._with_indicator(level.features, level.xyz.shape[:2], 0.0)
        last = self.levels[-1](xyz, feats)
        last_feats = self._with_indicator(last.features, last.xyz.shape[:2], 0.0)
        obj_global = self.glob(last.xyz / self.cfg.length_scale, self.glob.first_features(last_feats), pool_dim=1)
        sa = self.levels[-1]
        table = sa.mlp.first_features(feats) + F.linear(xyz / self.cfg.gripper_radius, sa.mlp.xyz.weight)
        return EvaluatorCloud(xyz=xyz, table=table, obj_global=obj_global)

    def logits(self, cloud: EvaluatorCloud, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Success logits (B, S) of grasps with rotations (B, S, 3, 3) and centres (B, S, 3) on cached clouds.

        The level-L first layer ``W_xyz (p_j - c_i) / r + b + W_f f_j`` is evaluated as ``table_j - (W_xyz c_i / r
        - b)``, with ``table_j`` = ``W_f f_j + W_xyz p_j / r`` cached per cloud for object points and computed per
        grasp for the gripper points, so the per-neighbour work is one row lookup and a subtraction.
        """
        cfg, sa = self.cfg, self.levels[-1]
        B, S = t.shape[:2]
        M, K, H = cloud.xyz.shape[1], self.num_gripper_points, cloud.table.shape[-1]
        r = cfg.gripper_radius
        gp = transform_points(R, t, self.gripper_xyz.to(t.dtype))  # (B, S, K, 3)
        d_obj = square_distance(gp.reshape(B, S * K, 3), cloud.xyz).reshape(B, S, K, M)
        d2 = torch.cat([d_obj, self.gripper_d2.to(t.dtype).expand(B, S, K, K)], dim=-1)
        idx = ball_query_from_distances(d2, r, cfg.gripper_nsample)  # (B, S, K, n) into [object M | gripper K]
        n = idx.shape[-1]
        proj = F.linear(gp / r, sa.mlp.xyz.weight)  # (B, S, K, H): W_xyz gp / r
        grip_feat = self._with_indicator(torch.zeros(sa.mlp.feat.in_features - 1), (), 1.0)
        grip_table = sa.mlp.first_features(grip_feat.to(t.dtype)) + proj  # zero features, indicator 1
        table = torch.cat([cloud.table.reshape(B * M, H), grip_table.reshape(B * S * K, H)], dim=0)
        obj_rows = idx + (torch.arange(B) * M).reshape(B, 1, 1, 1)
        grip_rows = (idx - M) + B * M + (torch.arange(B * S) * K).reshape(B, S, 1, 1)
        rows = torch.where(idx < M, obj_rows, grip_rows).reshape(-1)
        h = table.index_select(0, rows).reshape(B, S, K, n, H) - (proj - sa.mlp.xyz.bias).unsqueeze(3)
        g = mlp_max_pool(sa.mlp.rest, h, 3)  # (B, S, K, C)
        g = self._with_indicator(g, (B, S, K), 1.0)
        pooled = self.glob(gp / cfg.length_scale, self.glob.first_features(g), pool_dim=2)  # (B, S, G)
        obj = cloud.obj_global.unsqueeze(1).expand_as(pooled)
        pooled = torch.maximum(pooled, obj) if cfg.merge == "max" else torch.cat([pooled, obj], dim=-1)
        return self.head(pooled).squeeze(-1)

    def forward(self, points: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Success logits (B, S) for grasps (B, S, ...) on clouds (B, P, 3)."""
        return self.logits(self.encode_cloud(points), R, t)


Evaluator = GraspEvaluator | GraspFrameEvaluator
"""Any evaluator architecture (the planner, sampler and refinement use only ``encode_cloud`` and ``logits``)."""
EvaluatorCache = EvaluatorCloud | GraspFrameCloud
"""What an evaluator's ``encode_cloud`` returns: tensors whose first dimension is the cloud (B)."""


def cache_rows(cache: EvaluatorCache, rows: torch.Tensor) -> EvaluatorCache:
    """The cache of clouds ``rows`` (R,) int64 of ``cache`` (repeats allowed): every tensor indexed on its first
    dimension. Grasp ``i`` of a flat batch scored on row ``i`` equals that grasp scored on its own cloud."""
    return replace(cache, **{f.name: getattr(cache, f.name).index_select(0, rows) for f in fields(cache)
                             if getattr(cache, f.name) is not None})


def cache_cat(caches: list[EvaluatorCache]) -> EvaluatorCache:
    """The caches of one architecture joined on the cloud dimension."""
    first = caches[0]
    return replace(first, **{f.name: torch.cat([getattr(c, f.name) for c in caches]) for f in fields(first)
                             if getattr(first, f.name) is not None})

ARCHITECTURES: dict[str, type[nn.Module]] = {"pointnet2": GraspEvaluator, "grasp_frame": GraspFrameEvaluator}
"""``model.arch`` -> evaluator class; each has ``encode_cloud(points)`` and ``logits(cloud, R, t)``."""


def build_evaluator(cfg: EvaluatorModelConfig) -> Evaluator:
    """The evaluator of ``cfg.arch`` (:data:`ARCHITECTURES`)."""
    return ARCHITECTURES[cfg.arch](cfg)


def load_evaluator(path: str) -> tuple[Evaluator, dict]:
    """Rebuild the evaluator of its ``model_args.arch`` (eval mode) from a ``kind: evaluator`` checkpoint alone.

    Returns:
        (model, graspq metadata dict with ``config``, ``model_args`` and ``stats``).

    Raises:
        models.checkpoint.CheckpointError: Missing/unreadable file or another model kind.
    """
    return load_module(path, "evaluator", build_evaluator, EvaluatorModelConfig)

