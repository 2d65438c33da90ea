"""Conditional VAE over 6-DoF grasps on a point cloud (6-DoF GraspNet style), plain torch.

Encoder ``q(z | cloud, grasp)`` and decoder ``p(grasp | cloud, z)`` each own a PointNet++ backbone
(:class:`models.sixdof.pointnet.PointNet2Backbone`). The condition (grasp vector for the encoder, latent ``z`` for the
decoder) is appended to every point of the last set-abstraction level before its shared MLP and max pool, and
again to the pooled feature before the head; the cloud part is computed once per cloud and reused for any number
of grasps or latent samples.

Frames and units: the networks see clouds centred on their mean (camera axes, metres); grasps are ``T_c_grasp``
in that centred frame. A grasp is the 10-vector ``[t / length_scale (3), approach z (3), closing x (3),
width / max_width (1)]``: the rotation is the continuous 6-D representation of Zhou et al. (2019) using the
approach and closing axes, turned back into a rotation by Gram-Schmidt (:func:`rot6d_to_matrix`), which always
gives an orthonormal matrix with det +1. Quaternions were not used: their double cover and the 4-D unit-norm
constraint make regression discontinuous; the jaw-flip ambiguity is handled by the flip-invariant
control-point loss instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import torch
from torch import nn

from models.checkpoint import load_module
from models.sixdof.pointnet import PointLevel, PointNet2Backbone, PointNetConfig, mlp_max_pool

__all__ = [
    "VAEModelConfig",
    "GRASP_DIMS",
    "rot6d_to_matrix",
    "matrix_to_rot6d",
    "encode_grasp",
    "decode_grasp",
    "ConditionedGlobalSA",
    "mlp",
    "GraspVAE",
    "load_vae",
]

GRASP_DIMS = 10
"""Length of the grasp vector (translation 3, rotation 6, width 1)."""


@dataclass(frozen=True)
class VAEModelConfig:
    """Architecture of :class:`GraspVAE` (stored in checkpoints as ``model_args``).

    Attributes:
        latent_size: Dimension of z.
        backbone: PointNet++ levels of the encoder and decoder backbones.
        global_mlp: Widths of the conditioned global set abstraction.
        head: Hidden widths of the fully connected head after pooling.
        length_scale: Length unit of the network, m (positions and translations are divided by it).
        max_width: Largest jaw opening, m (the width output is ``sigmoid * max_width``).
    """

    latent_size: int = 2
    backbone: PointNetConfig = field(default_factory=PointNetConfig)
    global_mlp: tuple[int, ...] = (128, 128)
    head: tuple[int, ...] = (128,)
    length_scale: float = 0.1
    max_width: float = 0.08

    def __post_init__(self) -> None:
        if self.latent_size < 1 or self.length_scale <= 0 or self.max_width <= 0 or not self.global_mlp:
            raise ValueError(f"vae model: latent_size >= 1, length_scale > 0, max_width > 0 expected, got {self}")


def rot6d_to_matrix(r6: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Rotation matrices from the 6-D representation ``[approach (3), closing (3)]`` by Gram-Schmidt.

    z = normalise(approach); x = normalise(closing - (closing . z) z); y = z cross x; R = [x y z] (columns),
    so R is orthonormal with det +1 for any input whose two parts are not parallel.

    Args:
        r6: (..., 6).

    Returns:
        (..., 3, 3) rotations (gripper axes as columns).
    """
    a, b = r6[..., :3], r6[..., 3:6]
    z = a / a.norm(dim=-1, keepdim=True).clamp_min(eps)
    x = b - (b * z).sum(-1, keepdim=True) * z
    x = x / x.norm(dim=-1, keepdim=True).clamp_min(eps)
    y = torch.cross(z, x, dim=-1)
    return torch.stack([x, y, z], dim=-1)


def matrix_to_rot6d(R: torch.Tensor) -> torch.Tensor:
    """The 6-D representation ``[z column, x column]`` of rotations (..., 3, 3) -> (..., 6)."""
    return torch.cat([R[..., :, 2], R[..., :, 0]], dim=-1)


def encode_grasp(R: torch.Tensor, t: torch.Tensor, width: torch.Tensor, length_scale: float,
                 max_width: float) -> torch.Tensor:
    """Grasp vector (..., 10) from rotations (..., 3, 3), centres (..., 3) in m and widths (...) in m."""
    return torch.cat([t / length_scale, matrix_to_rot6d(R), (width / max_width).unsqueeze(-1)], dim=-1)


def decode_grasp(vec: torch.Tensor, length_scale: float, max_width: float
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Raw network output (..., 10) -> rotation (..., 3, 3), centre (..., 3) m, width (...) m in (0, max_width)."""
    t = vec[..., :3] * length_scale
    R = rot6d_to_matrix(vec[..., 3:9])
    width = torch.sigmoid(vec[..., 9]) * max_width
    return R, t, width


def mlp(widths: Sequence[int], *, last_relu: bool = False) -> nn.Sequential:
    """Linear layers with ReLU between them (and after the last when ``last_relu``)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(widths) - 2 or last_relu:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class ConditionedGlobalSA(nn.Module):
    """Global set abstraction whose every point also sees a per-query condition vector.

    ``pool(prepare(level), cond)`` equals ``max_j MLP([xyz_j / L, f_j, cond])`` over the points j of a level: the
    point part of the first layer is computed once per cloud (:meth:`prepare`), the condition part once per query.
    """

    def __init__(self, in_features: int, cond_dims: int, widths: Sequence[int], length_scale: float) -> None:
        super().__init__()
        widths = list(widths)
        self.length_scale = float(length_scale)
        self.xyz = nn.Linear(3, widths[0])
        self.feat = nn.Linear(in_features, widths[0], bias=False)
        self.cond = nn.Linear(cond_dims, widths[0], bias=False)
        self.rest = mlp(widths, last_relu=True)
        self.out_features = widths[-1]

    def prepare(self, level: PointLevel) -> torch.Tensor:
        """First-layer point term (B, M, H)."""
        return self.xyz(level.xyz / self.length_scale) + self.feat(level.features)

    def pool(self, pre: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Pooled features (B, S, H_out) for conditions ``cond`` (B, S, D) on prepared points ``pre`` (B, M, H)."""
        h = torch.relu(pre.unsqueeze(1) + self.cond(cond).unsqueeze(2))  # (B, S, M, H)
        return mlp_max_pool(self.rest, h, 2)


class _Branch(nn.Module):
    """Backbone + conditioned global SA + head: cloud and condition -> output vector.

    The condition enters twice: appended to every point before the global pooling, and appended to the pooled
    feature before the head (a direct path that makes the decoder's dependence on z easy to learn).
    """

    def __init__(self, cfg: VAEModelConfig, cond_dims: int, out_dims: int) -> None:
        super().__init__()
        self.backbone = PointNet2Backbone(cfg.backbone)
        self.glob = ConditionedGlobalSA(self.backbone.out_features, cond_dims, cfg.global_mlp, cfg.length_scale)
        self.head = mlp([self.glob.out_features + cond_dims, *cfg.head, out_dims])

    def prepare(self, points: torch.Tensor) -> torch.Tensor:
        return self.glob.prepare(self.backbone(points)[-1])

    def forward(self, pre: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([self.glob.pool(pre, cond), cond], dim=-1))


class GraspVAE(nn.Module):
    """Conditional VAE: ``q(z | cloud, grasp)`` and ``p(grasp | cloud, z)`` with a standard normal prior.

    All positions are in the centred cloud frame, metres. Shapes: ``B`` clouds, ``P`` points, ``S`` grasps or
    latent samples per cloud.
    """

    def __init__(self, cfg: VAEModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = _Branch(cfg, GRASP_DIMS, 2 * cfg.latent_size)
        self.decoder = _Branch(cfg, cfg.latent_size, GRASP_DIMS)

    # --- encoder -------------------------------------------------------------------------------
    def posterior(self, points: torch.Tensor, R: torch.Tensor, t: torch.Tensor, width: torch.Tensor
                  ) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log-variance (B, S, latent) of q(z | cloud, grasp) for grasps (B, S, ...) on clouds (B, P, 3)."""
        g = encode_grasp(R, t, width, self.cfg.length_scale, self.cfg.max_width)
        out = self.encoder(self.encoder.prepare(points), g)
        mu, logvar = out.chunk(2, dim=-1)
        return mu, logvar.clamp(-10.0, 10.0)

    # --- decoder -------------------------------------------------------------------------------
    def prepare_decoder(self, points: torch.Tensor) -> torch.Tensor:
        """Cloud part of the decoder (B, M, H), reusable for any number of latent samples."""
        return self.decoder.prepare(points)

    def decode(self, pre: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Grasps for latents ``z`` (B, S, latent): rotation (B, S, 3, 3), centre (B, S, 3) m, width (B, S) m."""
        return decode_grasp(self.decoder(pre, z), self.cfg.length_scale, self.cfg.max_width)

    def forward(self, points: torch.Tensor, R: torch.Tensor, t: torch.Tensor, width: torch.Tensor,
                generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Reconstruct grasps through the posterior (reparameterised sample; the mean in eval mode).

        Returns:
            dict with ``R`` (B, S, 3, 3), ``t`` (B, S, 3), ``width`` (B, S), ``mu`` and ``logvar`` (B, S, latent).
        """
        mu, logvar = self.posterior(points, R, t, width)
        if self.training:
            eps = torch.randn(mu.shape, generator=generator, dtype=mu.dtype)
            z = mu + eps * (0.5 * logvar).exp()
        else:
            z = mu
        R_hat, t_hat, w_hat = self.decode(self.prepare_decoder(points), z)
        return {"R": R_hat, "t": t_hat, "width": w_hat, "mu": mu, "logvar": logvar}

    def sample_prior(self, batch: int, num: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """Latents (batch, num, latent) drawn from N(0, I)."""
        return torch.randn((batch, num, self.cfg.latent_size), generator=generator)


def load_vae(path: str) -> tuple[GraspVAE, dict]:
    """Rebuild a :class:`GraspVAE` (eval mode) from a ``kind: vae`` checkpoint alone.

    Returns:
        (model, graspq metadata dict with ``config``, ``model_args`` and ``stats``).

    Raises:
        models.checkpoint.CheckpointError: Missing/unreadable file or another model kind.
    """
    return load_module(path, "vae", GraspVAE, VAEModelConfig)
