"""PointNet++-style set abstraction in plain torch (CPU-sized, no compiled point-cloud operators).

Shapes: ``B`` clouds, ``N`` points, ``M`` centroids, ``k`` neighbours, ``C`` features. Coordinates are metres in
whatever frame the caller uses (graspq feeds clouds centred on their mean).

Building blocks:
    :func:`farthest_point_sampling`  (B, N, 3) -> (B, M) indices, deterministic (starts at point 0)
    :func:`ball_query`               first ``k`` points (in index order) within ``radius`` of each centroid
    :class:`SetAbstraction`          FPS + ball query + shared MLP + max pool
    :class:`PointNet2Backbone`       a stack of set abstractions; returns every level

Every grouped MLP's first layer is split as ``W [rel_xyz / r, f] = W_xyz rel_xyz / r + W_f f`` so ``W_f f`` is
computed once per point instead of once per (centroid, neighbour) pair: exactly the same function as
concatenating the features, several times cheaper on a CPU.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from dataset_gen.observe.views import fps_kernel

__all__ = [
    "PointNetConfig",
    "PointLevel",
    "square_distance",
    "farthest_point_sampling",
    "farthest_point_sampling_torch",
    "ball_query",
    "ball_query_from_distances",
    "gather_points",
    "max_pool",
    "mlp_max_pool",
    "SplitMLP",
    "SetAbstraction",
    "PointNet2Backbone",
]


@dataclass(frozen=True)
class PointNetConfig:
    """Set-abstraction levels of the backbone (one entry per level in each tuple).

    Attributes:
        npoints: Centroids per level (farthest point sampling).
        radii: Ball-query radius per level, m.
        nsamples: Neighbours per centroid per level.
        mlps: Shared-MLP widths per level (the last width is the level's feature size).
    """

    npoints: tuple[int, ...] = (128, 32)
    radii: tuple[float, ...] = (0.02, 0.04)
    nsamples: tuple[int, ...] = (16, 16)
    mlps: tuple[tuple[int, ...], ...] = ((32, 64), (64, 128))

    def __post_init__(self) -> None:
        n = len(self.npoints)
        if not (len(self.radii) == len(self.nsamples) == len(self.mlps) == n) or n == 0:
            raise ValueError(
                f"pointnet: npoints/radii/nsamples/mlps must have the same non-zero length, got "
                f"{len(self.npoints)}/{len(self.radii)}/{len(self.nsamples)}/{len(self.mlps)}"
            )
        if min(self.npoints) < 1 or min(self.nsamples) < 1 or min(self.radii) <= 0 or any(not m for m in self.mlps):
            raise ValueError("pointnet: npoints, nsamples, radii must be positive and every mlp non-empty")

    @property
    def out_features(self) -> tuple[int, ...]:
        """Feature size of each level."""
        return tuple(m[-1] for m in self.mlps)


@dataclass
class PointLevel:
    """One level of a point hierarchy: centroid positions and their features.

    Attributes:
        xyz: (B, M, 3) positions, m.
        features: (B, M, C) features.
    """

    xyz: torch.Tensor
    features: torch.Tensor


def max_pool(x: torch.Tensor, dim: int) -> torch.Tensor:
    """``x.amax(dim)``, with a backward three times cheaper (one scatter instead of amax's tie bookkeeping).

    When a gradient will flow back (grad mode on and ``x`` requires it) the pool is ``x.max(dim)``: its values are
    amax's exactly, and so is the gradient wherever the maximum is unique; at an exact tie the whole gradient goes to
    one of the tied elements instead of being shared among them (a tie of every channel, a repeated point, gives the
    weights the same gradient either way). Otherwise (planning, evaluation, ``torch.no_grad``) it is ``x.amax(dim)``:
    ``max`` also finds the indices, which makes its forward pass 7-11x slower than amax's on CPU
    (``bench/bench_planner.py``).
    """
    if torch.is_grad_enabled() and x.requires_grad:
        return x.max(dim=dim).values
    return x.amax(dim=dim)


def mlp_max_pool(mlp: nn.Module, x: torch.Tensor, dim: int = 2) -> torch.Tensor:
    """``max_pool(mlp(x), dim)`` for a shared MLP, with its last ReLU (if it ends in one) applied after the pool.

    ReLU is monotone, so ``max_i relu(y_i) = relu(max_i y_i)`` exactly (and the gradient reaches the same element);
    it then runs on the pooled tensor instead of the per-point one, the largest tensor of a forward pass. ``dim``
    pools over points, never over the channels (the last dimension).
    """
    if dim in (-1, x.dim() - 1):
        raise ValueError(f"mlp_max_pool: dim {dim} is the channel dimension of a ({', '.join(map(str, x.shape))}) "
                         "input; pool over the points")
    if isinstance(mlp, nn.Sequential) and len(mlp) > 0 and isinstance(mlp[-1], nn.ReLU):
        return torch.relu(max_pool(mlp[:-1](x), dim))
    return max_pool(mlp(x), dim)


def square_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Squared Euclidean distances between point sets.

    Args:
        a: (B, N, 3).
        b: (B, M, 3).

    Returns:
        (B, N, M), >= 0.
    """
    d = (a * a).sum(-1, keepdim=True) - 2.0 * a @ b.transpose(-1, -2) + (b * b).sum(-1).unsqueeze(-2)
    return d.clamp_min_(0.0)


def _check_fps(n: int, m: int) -> None:
    if n == 0 or m < 1:
        raise ValueError(f"farthest_point_sampling: need N >= 1 points and m >= 1, got N={n}, m={m}")


@torch.no_grad()
def farthest_point_sampling(xyz: torch.Tensor, m: int) -> torch.Tensor:
    """Indices of ``m`` points chosen by iterative farthest point sampling, starting at point 0.

    Each next point maximises the distance to the already chosen set (ties: lowest index). When ``m`` exceeds
    the number of points, every point is chosen once and the rest repeat index 0. CPU tensors run the compiled
    loop of :func:`dataset_gen.observe.views.fps_kernel` (distances in the tensor's dtype, the same indices as
    :func:`farthest_point_sampling_torch`, several times faster); other devices and non-finite points run the
    torch loop.

    Args:
        xyz: (B, N, 3) points.
        m: Number of points to choose (>= 1).

    Returns:
        (B, m) int64 indices into N.
    """
    B, N, _ = xyz.shape
    _check_fps(N, m)
    if xyz.device.type != "cpu" or xyz.dtype not in (torch.float32, torch.float64) or not torch.isfinite(xyz).all():
        return farthest_point_sampling_torch(xyz, m)  # (non-finite points: the torch loop's NaN propagation)
    pts = xyz.detach().numpy()
    out = np.empty((B, m), dtype=np.int64)
    for b in range(B):
        out[b] = fps_kernel(*(np.ascontiguousarray(pts[b, :, j]) for j in range(3)), 0, m)
    return torch.from_numpy(out)


@torch.no_grad()
def farthest_point_sampling_torch(xyz: torch.Tensor, m: int) -> torch.Tensor:
    """:func:`farthest_point_sampling` as a loop of torch operations (any device; the reference of the tests)."""
    B, N, _ = xyz.shape
    _check_fps(N, m)
    idx = torch.zeros(B, m, dtype=torch.long, device=xyz.device)
    dist = torch.full((B, N), float("inf"), dtype=xyz.dtype, device=xyz.device)
    far = torch.zeros(B, dtype=torch.long, device=xyz.device)
    rows = torch.arange(B, device=xyz.device)
    for i in range(m):
        idx[:, i] = far
        centre = xyz[rows, far].unsqueeze(1)
        dist = torch.minimum(dist, ((xyz - centre) ** 2).sum(-1))
        far = dist.argmax(-1)
    return idx


@torch.no_grad()
def ball_query(xyz: torch.Tensor, centers: torch.Tensor, radius: float, k: int) -> torch.Tensor:
    """The first ``k`` points (lowest indices) within ``radius`` of each centroid, padded with the first one.

    A centroid with no point within the radius gets its nearest point (repeated), so every index is valid.

    Args:
        xyz: (B, N, 3) points.
        centers: (B, M, 3) centroids.
        radius: Ball radius (inclusive), m.
        k: Neighbours per centroid.

    Returns:
        (B, M, k) int64 indices into N.
    """
    return ball_query_from_distances(square_distance(centers, xyz), radius, k)


@torch.no_grad()
def ball_query_from_distances(d2: torch.Tensor, radius: float, k: int) -> torch.Tensor:
    """:func:`ball_query` on precomputed squared distances ``d2`` (..., M, N) -> (..., M, k) indices into N."""
    N = d2.shape[-1]
    kk = min(k, N)
    inside = d2 <= radius * radius
    # rank of each inside point among the inside points of its row; the first kk go to their slot, the rest
    # (and every outside point) to a spare slot kk that is dropped (cheaper than a top-k on CPU)
    rank = inside.cumsum(-1)
    slot = torch.where(inside & (rank <= kk), rank - 1, torch.full_like(rank, kk))
    out = torch.full((*d2.shape[:-1], kk + 1), N, dtype=torch.long, device=d2.device)
    out.scatter_(-1, slot, torch.arange(N, device=d2.device).expand_as(slot))
    idx = out[..., :kk]
    first = idx[..., :1]
    nearest = d2.argmin(-1, keepdim=True)
    first = torch.where(first == N, nearest, first)
    idx = torch.where(idx == N, first.expand_as(idx), idx)
    if kk < k:
        idx = torch.cat([idx, first.expand(*idx.shape[:-1], k - kk)], dim=-1)
    return idx


def gather_points(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Rows of ``x`` picked per batch element.

    Implemented as one ``index_select`` on the flattened rows (with per-batch offsets), which on a CPU is far
    faster than ``torch.gather`` with an index expanded over the channels.

    Args:
        x: (B, N, C).
        idx: (B, *S) int64 indices into N.

    Returns:
        (B, *S, C).
    """
    B, N, C = x.shape
    offset = (torch.arange(B, device=idx.device) * N).reshape(B, *([1] * (idx.dim() - 1)))
    out = x.reshape(B * N, C).index_select(0, (idx + offset).reshape(-1))
    return out.reshape(*idx.shape, C)


class SplitMLP(nn.Module):
    """Shared MLP over ``[xyz, features(, extra)]`` whose first layer is applied to each part separately.

    ``first_features(f)`` may be computed once per point and gathered; ``forward`` then adds the (cheap)
    coordinate term, applies ReLU and the remaining layers. Every layer ends in ReLU (PointNet style).
    """

    def __init__(self, in_features: int, widths: Sequence[int], xyz_dims: int = 3) -> None:
        super().__init__()
        widths = list(widths)
        self.xyz = nn.Linear(xyz_dims, widths[0])
        self.feat = nn.Linear(in_features, widths[0], bias=False) if in_features > 0 else None
        layers: list[nn.Module] = []
        for a, b in zip(widths[:-1], widths[1:]):
            layers += [nn.ReLU(), nn.Linear(a, b)]
        layers.append(nn.ReLU())
        self.rest = nn.Sequential(*layers)
        self.out_features = widths[-1]

    def first_features(self, f: torch.Tensor | None) -> torch.Tensor | None:
        """First-layer projection of the features, (..., H) (None when the MLP takes no features)."""
        if self.feat is None or f is None:
            return None
        return self.feat(f)

    def forward(self, xyz: torch.Tensor, pre: torch.Tensor | None, pool_dim: int | None = None) -> torch.Tensor:
        """Apply the MLP to coordinates ``xyz`` (..., 3) plus a precomputed feature term ``pre`` (..., H); with
        ``pool_dim``, max pool over that dimension (:func:`mlp_max_pool`)."""
        h = self.xyz(xyz)
        if pre is not None:
            h = h + pre
        return self.rest(h) if pool_dim is None else mlp_max_pool(self.rest, h, pool_dim)


class SetAbstraction(nn.Module):
    """One PointNet++ set-abstraction level: FPS centroids, ball-query groups, shared MLP, max pool."""

    def __init__(self, npoint: int, radius: float, nsample: int, in_features: int, mlp: Sequence[int]) -> None:
        super().__init__()
        self.npoint, self.radius, self.nsample = int(npoint), float(radius), int(nsample)
        self.mlp = SplitMLP(in_features, mlp)
        self.out_features = self.mlp.out_features

    def group(self, xyz: torch.Tensor, pre: torch.Tensor | None, centers: torch.Tensor, idx: torch.Tensor
              ) -> torch.Tensor:
        """Pooled features of the groups ``idx`` (B, M, k) around ``centers`` (B, M, 3): (B, M, C)."""
        rel = (gather_points(xyz, idx) - centers.unsqueeze(2)) / self.radius
        g_pre = gather_points(pre, idx) if pre is not None else None
        return self.mlp(rel, g_pre, pool_dim=2)

    def forward(self, xyz: torch.Tensor, features: torch.Tensor | None) -> PointLevel:
        """Abstract ``xyz`` (B, N, 3) with ``features`` (B, N, C) or None into ``npoint`` centroids."""
        centre_idx = farthest_point_sampling(xyz, self.npoint)
        centers = gather_points(xyz, centre_idx)
        idx = ball_query(xyz, centers, self.radius, self.nsample)
        return PointLevel(centers, self.group(xyz, self.mlp.first_features(features), centers, idx))


class PointNet2Backbone(nn.Module):
    """Stack of set abstractions over a cloud; ``forward`` returns every level (input excluded)."""

    def __init__(self, cfg: PointNetConfig, in_features: int = 0) -> None:
        super().__init__()
        self.cfg = cfg
        levels = []
        c = in_features
        for npoint, radius, nsample, mlp in zip(cfg.npoints, cfg.radii, cfg.nsamples, cfg.mlps):
            levels.append(SetAbstraction(npoint, radius, nsample, c, mlp))
            c = mlp[-1]
        self.levels = nn.ModuleList(levels)
        self.out_features = c

    def forward(self, xyz: torch.Tensor, features: torch.Tensor | None = None) -> list[PointLevel]:
        out = []
        for sa in self.levels:
            level = sa(xyz, features)
            out.append(level)
            xyz, features = level.xyz, level.features
        return out
