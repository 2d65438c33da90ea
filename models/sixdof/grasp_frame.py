"""Grasp-frame evaluator P(success | cloud, grasp) (PointNetGPD style, with a coarse object branch), plain torch.

Where :class:`models.sixdof.evaluator.GraspEvaluator` encodes the whole cloud once and lets a few gripper points
look up coarse level features, this evaluator looks at the cloud *from the gripper*. Per grasp the cloud is moved
into the gripper frame and two shared MLPs (each max pooled) read it:

* the **local branch**: the ``num_points`` points nearest the gripper's swept box, at the cloud's own resolution
  (which points lie between the pads, how the surface faces the closing axis, what blocks the fingers). Per point:
  its position ``(q - c) / half`` in box half-sizes (clipped to ``[-clip, clip]``), whether it is inside the box,
  and with ``normal_neighbours > 0`` the sign-free outer product ``n n^T`` (6 entries) of its PCA normal and the
  surface variation ``l_min / (l_1 + l_2 + l_3)`` (times 3, so in [0, 1]);
* the **object branch**: ``coarse_points`` farthest-point samples of the whole cloud, positions ``/ length_scale``
  (the object's size and where its mass lies around the grasp: the gravity and shake torques of the label).

The head sees both pooled vectors, the cloud centroid in the gripper frame (``/ length_scale``), the camera's
optical axis in the gripper frame (the views look down on the table, so this is close to gravity; training
augmentation rotates about that axis only) and the fraction of kept local points inside the box. Everything is
expressed in the gripper frame, so the score is invariant under rotations of cloud and grasp about the camera's
optical axis (and, without the axis feature, ``use_view_axis: false``, under any rotation).

The box (gripper frame, m) spans the open jaws and fingers: ``|x| <= max_opening / 2 + finger_thickness + margin``,
``|y| <= finger_width / 2 + margin``, ``palm_z - margin <= z <= tip_z + margin``. With ``flip_average`` the logit is
the mean over the grasp and its 180-degree jaw flip (exactly flip invariant; the selection is shared).
Selection is a ``topk`` on the box norm (no gradient); the kept points' coordinates carry gradients to the pose,
so refinement works as for the other evaluator.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from dataset_gen.gripper import GripperSpec
from models.sixdof.pointnet import farthest_point_sampling, gather_points, mlp_max_pool, square_distance
from models.sixdof.vae import mlp

__all__ = ["GraspFrameConfig", "GraspFrameCloud", "GraspFrameEvaluator", "grasp_box", "local_normals"]


@dataclass(frozen=True)
class GraspFrameConfig:
    """Options of :class:`GraspFrameEvaluator` (``model.grasp_frame`` of an evaluator config).

    Attributes:
        num_points: Points kept per grasp (those nearest the gripper box in its own norm).
        margin: Box margin around the jaws, fingers and palm face, m.
        normal_neighbours: Neighbours of the PCA normal per point (0: no normal features).
        point_mlp: Widths of the shared per-point MLP (max pooled).
        clip: Positions are clipped to this many box half-sizes.
        flip_average: Average the logits of the grasp and its jaw flip.
        coarse_points: Farthest-point samples of the object branch (0: no object branch).
        coarse_mlp: Widths of the object branch's shared MLP.
        use_view_axis: Give the head the camera's optical axis in the gripper frame.
    """

    num_points: int = 128
    margin: float = 0.01
    normal_neighbours: int = 16
    point_mlp: tuple[int, ...] = (64, 128, 256)
    clip: float = 2.0
    flip_average: bool = True
    coarse_points: int = 64
    coarse_mlp: tuple[int, ...] = (64, 128)
    use_view_axis: bool = True

    def __post_init__(self) -> None:
        if self.num_points < 1 or self.margin < 0 or self.normal_neighbours < 0 or self.normal_neighbours == 1:
            raise ValueError(f"evaluator model.grasp_frame: num_points >= 1, margin >= 0 and normal_neighbours 0 or "
                             f">= 2 expected, got {self}")
        if not self.point_mlp or min(self.point_mlp) < 1 or self.clip <= 0 or self.coarse_points < 0:
            raise ValueError(f"evaluator model.grasp_frame: point_mlp widths >= 1, clip > 0 and coarse_points >= 0 "
                             f"expected, got {self}")
        if self.coarse_points and (not self.coarse_mlp or min(self.coarse_mlp) < 1):
            raise ValueError(f"evaluator model.grasp_frame: coarse_mlp widths >= 1 expected, got {self}")


def grasp_box(gripper: GripperSpec, margin: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Centre (3,) and half-sizes (3,) of the gripper's swept box in the gripper frame, m."""
    hx = gripper.max_opening / 2.0 + gripper.finger_thickness + margin
    hy = gripper.finger_width / 2.0 + margin
    lo, hi = gripper.palm_z - margin, gripper.tip_z + margin
    return torch.tensor([0.0, 0.0, (lo + hi) / 2.0]), torch.tensor([hx, hy, (hi - lo) / 2.0])


@torch.no_grad()
def local_normals(points: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """PCA normals of clouds (B, P, 3) over each point's ``k`` nearest neighbours (itself included).

    Returns:
        normals (B, P, 3), unit length, sign arbitrary; surface variation (B, P) in [0, 1/3]
        (0 on a plane).
    """
    k = min(k, points.shape[1])
    # (B, P, k); one cloud at a time: the (P, P) distances stay in cache (twice as fast as one (B, P, P) batch,
    # the same indices)
    idx = torch.cat([square_distance(p, p).topk(k, dim=-1, largest=False).indices for p in points.split(1)])
    nb = gather_points(points, idx)
    c = nb - nb.mean(dim=2, keepdim=True)
    cov = c.transpose(-1, -2) @ c / k  # (B, P, 3, 3)
    evals, evecs = torch.linalg.eigh(cov.double())
    variation = evals[..., 0] / evals.sum(-1).clamp_min(1e-18)
    return evecs[..., 0].to(points.dtype), variation.clamp(0.0, 1.0 / 3.0).to(points.dtype)


def _outer(n: torch.Tensor) -> torch.Tensor:
    """Sign-free normal features (..., 6): nx^2, ny^2, nz^2, nx ny, nx nz, ny nz."""
    x, y, z = n.unbind(-1)
    return torch.stack([x * x, y * y, z * z, x * y, x * z, y * z], dim=-1)


_FLIP = torch.tensor([-1.0, -1.0, 1.0])  # the jaw flip (180 degrees about the approach z)
_FLIP_NORMAL = torch.tensor([1.0, 1.0, 1.0, 1.0, -1.0, -1.0, 1.0])  # its action on _outer and the variation


@dataclass
class GraspFrameCloud:
    """Per-cloud cache of :meth:`GraspFrameEvaluator.encode_cloud`.

    Attributes:
        points: (B, P, 3) centred cloud, m.
        normals: (B, P, 3) PCA normals or None; ``variation``: (B, P) surface variation or None.
        coarse: (B, C, 3) farthest-point samples of the object branch or None, m.
    """

    points: torch.Tensor
    normals: torch.Tensor | None
    variation: torch.Tensor | None
    coarse: torch.Tensor | None = None


class GraspFrameEvaluator(nn.Module):
    """Success logit of grasps ``T_c_grasp`` on a (centred) cloud, from the cloud seen in the gripper frame.

    Args:
        cfg: :class:`models.sixdof.evaluator.EvaluatorModelConfig` with ``arch: grasp_frame``; its ``grasp_frame``,
            ``gripper``, ``head`` and ``length_scale`` are used.
    """

    def __init__(self, cfg) -> None:
        super().__init__()
        self.cfg = cfg
        g: GraspFrameConfig = cfg.grasp_frame
        self.point_features = 4 + (7 if g.normal_neighbours else 0)
        self.point_mlp = mlp([self.point_features, *g.point_mlp], last_relu=True)
        self.coarse_mlp = mlp([3, *g.coarse_mlp], last_relu=True) if g.coarse_points else None
        width = g.point_mlp[-1] + (g.coarse_mlp[-1] if g.coarse_points else 0) + 4 + (3 if g.use_view_axis else 0)
        self.head = mlp([width, *cfg.head, 1])
        self.skip = None
        if cfg.head_skip:  # linear read-out beside the head, zero at the start
            self.skip = nn.Linear(width, 1, bias=False)
            nn.init.zeros_(self.skip.weight)
        centre, half = grasp_box(cfg.gripper, g.margin)
        self.register_buffer("box_centre", centre, persistent=False)
        self.register_buffer("box_half", half, persistent=False)

    def encode_cloud(self, points: torch.Tensor) -> GraspFrameCloud:
        """Cache the grasp-independent part (normals, coarse samples) for clouds (B, P, 3) (centred, m)."""
        g = self.cfg.grasp_frame
        n, v = local_normals(points, g.normal_neighbours) if g.normal_neighbours else (None, None)
        coarse = None
        if g.coarse_points:
            coarse = gather_points(points, farthest_point_sampling(points, min(g.coarse_points, points.shape[1])))
        return GraspFrameCloud(points, n, v, coarse)

    def _select(self, cloud: GraspFrameCloud, R: torch.Tensor, t: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor, torch.Tensor]:
        """Kept points per grasp: box coordinates (B, S, K, 3), normal features (B, S, K, 7) or None, inside
        flags (B, S, K) and the centroid in the gripper frame (B, S, 3) / ``length_scale``."""
        g = self.cfg.grasp_frame
        q = (cloud.points.unsqueeze(1) - t.unsqueeze(2)) @ R  # (B, S, P, 3): R^T (p - t)
        u = (q - self.box_centre.to(q.dtype)) / self.box_half.to(q.dtype)
        K = min(g.num_points, u.shape[2])
        with torch.no_grad():
            norm = u.abs().amax(dim=-1)
            dist, idx = norm.topk(K, dim=-1, largest=False)  # (B, S, K)
        uk = u.gather(2, idx.unsqueeze(-1).expand(*idx.shape, 3)).clamp(-g.clip, g.clip)
        nf = None
        if cloud.normals is not None:
            B, S = idx.shape[:2]
            rows = idx.reshape(B, S * K)
            n = gather_points(cloud.normals, rows).reshape(B, S, K, 3) @ R  # rotated into the gripper frame
            v = gather_points(cloud.variation.unsqueeze(-1), rows).reshape(B, S, K, 1)
            nf = torch.cat([_outer(n), v * 3.0], dim=-1)
        centroid = -(t.unsqueeze(-2) @ R).squeeze(-2) / self.cfg.length_scale
        return uk, nf, (dist <= 1.0), centroid

    def _score(self, uk: torch.Tensor, nf: torch.Tensor | None, inside: torch.Tensor, glob: torch.Tensor,
               coarse: torch.Tensor | None) -> torch.Tensor:
        parts = [uk, inside.unsqueeze(-1).to(uk.dtype)] + ([nf] if nf is not None else [])
        pooled = [mlp_max_pool(self.point_mlp, torch.cat(parts, dim=-1))]  # (B, S, C)
        if coarse is not None:
            pooled.append(mlp_max_pool(self.coarse_mlp, coarse))
        frac = inside.to(uk.dtype).mean(dim=-1, keepdim=True)
        x = torch.cat([*pooled, glob, frac], dim=-1)
        out = self.head(x) if self.skip is None else self.head(x) + self.skip(x)
        return out.squeeze(-1)

    def logits(self, cloud: GraspFrameCloud, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Success logits (B, S) of grasps with rotations (B, S, 3, 3) and centres (B, S, 3) on cached clouds."""
        g = self.cfg.grasp_frame
        uk, nf, inside, centroid = self._select(cloud, R, t)
        glob = torch.cat([centroid, R[..., 2, :]], dim=-1) if g.use_view_axis else centroid  # R^T e_z: optical axis
        coarse = None
        if cloud.coarse is not None:  # (B, S, C, 3) object samples in the gripper frame
            coarse = (cloud.coarse.unsqueeze(1) - t.unsqueeze(2)) @ R / self.cfg.length_scale
        logit = self._score(uk, nf, inside, glob, coarse)
        if not g.flip_average:
            return logit
        flip = _FLIP.to(uk.dtype)
        nf_flip = None if nf is None else nf * _FLIP_NORMAL.to(nf.dtype)
        glob_flip = glob * flip.repeat(glob.shape[-1] // 3)
        coarse_flip = None if coarse is None else coarse * flip
        return 0.5 * (logit + self._score(uk * flip, nf_flip, inside, glob_flip, coarse_flip))

    def forward(self, points: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Success logits (B, S) for grasps (B, S, ...) on clouds (B, P, 3)."""
        return self.logits(self.encode_cloud(points), R, t)
