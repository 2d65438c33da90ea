"""GQ-CNN (Dex-Net 2.0): grasp success probability from an aligned depth crop and the grasp depth.

The model takes RAW inputs in metres and normalises them itself with statistics fitted on the training split
(stored as buffers, so they travel in the ``state_dict`` and in the checkpoint's ``graspq.stats``):

* ``crop`` (N, H, W) float32 depth in metres, centred on the grasp and rotated so the closing axis is along +u
  (the layout of ``image/*.npz`` shards); 0 or NaN pixels (no reading) are replaced by the grasp depth.
* ``depth`` (N,) float32 depth of the grasp centre along the camera z axis, metres.

Architecture: an image stream of ``conv -> ReLU [-> max-pool]`` blocks and one fully connected layer, a pose
stream (one fully connected layer on the standardised grasp depth), merged by a fully connected layer into one
logit. Normalisation ``grasp_depth`` feeds ``(crop - depth - mean) / std`` (the shape relative to the grasp, as
Dex-Net 2.0 subtracts the gripper depth); ``mean_std`` feeds ``(crop - mean) / std``.

Example:
    >>> model = GQCNN(GQCNNConfig())
    >>> model.predict(np.full((3, 32, 32), 0.7, np.float32), np.full(3, 0.68, np.float32)).shape
    (3,)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch import nn

from dataset_gen.config import from_dict, to_dict
from models.checkpoint import CheckpointError, load_weights, model_args, read_checkpoint

__all__ = [
    "KIND",
    "GQCNNConfig",
    "GQCNNInputError",
    "GQCNN",
    "NormStats",
]

KIND = "gqcnn"


class GQCNNInputError(ValueError):
    """Crops or grasp depths of the wrong shape, type or size for this model (the message says what it expects)."""


@dataclass(frozen=True)
class GQCNNConfig:
    """Model size (the ``model_args`` of a checkpoint).

    Attributes:
        im_size: Crop side H = W in pixels.
        conv_channels: Output channels of each conv layer.
        conv_kernels: Kernel size of each conv layer (odd; padding k // 2).
        conv_strides: Stride of each conv layer (a stride-2 first layer keeps 32 x 32 activations out of memory,
            which is what limits CPU throughput).
        pool: Max-pool size after each conv layer (1: none).
        image_fc: Width of the image stream's fully connected layer.
        pose_fc: Width of the pose stream.
        merge_fc: Width of the merged layer.
        dropout: Dropout before the output layer (training only).
        normalisation: ``grasp_depth`` (crop minus grasp depth) or ``mean_std`` (crop standardised).
    """

    im_size: int = 32
    conv_channels: tuple[int, ...] = (16, 16, 32, 32)
    conv_kernels: tuple[int, ...] = (5, 3, 3, 3)
    conv_strides: tuple[int, ...] = (2, 1, 1, 1)
    pool: tuple[int, ...] = (1, 2, 1, 2)
    image_fc: int = 128
    pose_fc: int = 16
    merge_fc: int = 128
    dropout: float = 0.0
    normalisation: Literal["grasp_depth", "mean_std"] = "grasp_depth"

    def __post_init__(self) -> None:
        n = len(self.conv_channels)
        lens = (len(self.conv_kernels), len(self.conv_strides), len(self.pool))
        if n == 0 or any(m != n for m in lens):
            raise ValueError(f"model: conv_channels, conv_kernels, conv_strides and pool need one entry per conv "
                             f"layer, got {(n, *lens)}")
        if any(k % 2 == 0 or k < 1 for k in self.conv_kernels):
            raise ValueError(f"model.conv_kernels: expected odd sizes, got {self.conv_kernels}")
        side = self.im_size
        for step in (f for pair in zip(self.conv_strides, self.pool) for f in pair):
            if step < 1 or side % step:
                raise ValueError(f"model: strides {self.conv_strides} and pools {self.pool} must divide im_size "
                                 f"{self.im_size} evenly")
            side //= step
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"model.dropout: expected 0 <= dropout < 1, got {self.dropout}")

    @property
    def feature_side(self) -> int:
        side = self.im_size
        for st, p in zip(self.conv_strides, self.pool):
            side = side // st // p
        return side


@dataclass(frozen=True)
class NormStats:
    """Input normalisation fitted on the training split (metres).

    Attributes:
        crop_mean, crop_std: Of ``crop - depth`` (``grasp_depth``) or of ``crop`` (``mean_std``) pixels.
        depth_mean, depth_std: Of the grasp depths.
        n_crops: Training crops the statistics were computed from.
    """

    crop_mean: float = 0.0
    crop_std: float = 1.0
    depth_mean: float = 0.0
    depth_std: float = 1.0
    n_crops: int = 0

    def to_dict(self) -> dict:
        return to_dict(self)


def _conv_stream(cfg: GQCNNConfig) -> nn.Sequential:
    layers: list[nn.Module] = []
    prev = 1
    for c, k, st, p in zip(cfg.conv_channels, cfg.conv_kernels, cfg.conv_strides, cfg.pool):
        layers += [nn.Conv2d(prev, c, k, stride=st, padding=k // 2), nn.ReLU(inplace=True)]
        if p > 1:
            layers.append(nn.MaxPool2d(p))
        prev = c
    return nn.Sequential(*layers)


class GQCNN(nn.Module):
    """Grasp-quality CNN: ``forward(crop, depth)`` -> (N,) logits; :meth:`predict` -> probabilities."""

    def __init__(self, cfg: GQCNNConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or GQCNNConfig()
        c = self.cfg
        # channels-last convolutions run ~1.5x faster on CPU (oneDNN) for inference, ~1.3x for training
        self.image = _conv_stream(c).to(memory_format=torch.channels_last)
        flat = c.conv_channels[-1] * c.feature_side**2
        self.image_fc = nn.Sequential(nn.Flatten(), nn.Linear(flat, c.image_fc), nn.ReLU(inplace=True))
        self.pose_fc = nn.Sequential(nn.Linear(1, c.pose_fc), nn.ReLU(inplace=True))
        self.merge = nn.Sequential(nn.Linear(c.image_fc + c.pose_fc, c.merge_fc), nn.ReLU(inplace=True),
                                   nn.Dropout(c.dropout), nn.Linear(c.merge_fc, 1))
        # normalisation statistics (buffers: saved in the state_dict, never trained)
        self.register_buffer("crop_mean", torch.tensor(0.0, dtype=torch.float64))
        self.register_buffer("crop_std", torch.tensor(1.0, dtype=torch.float64))
        self.register_buffer("depth_mean", torch.tensor(0.0, dtype=torch.float64))
        self.register_buffer("depth_std", torch.tensor(1.0, dtype=torch.float64))
        self._n_stat_crops = 0

    # ----------------------------------------------------------------- normalisation
    def set_stats(self, stats: NormStats | dict) -> None:
        """Install normalisation statistics (e.g. from :func:`models.gqcnn.data.fit_norm_stats`)."""
        s = stats if isinstance(stats, NormStats) else from_dict(NormStats, stats, where="stats")
        if not (s.crop_std > 0 and s.depth_std > 0):
            raise ValueError(f"stats: expected positive standard deviations, got {s}")
        for name in ("crop_mean", "crop_std", "depth_mean", "depth_std"):
            getattr(self, name).fill_(float(getattr(s, name)))
        self._n_stat_crops = int(s.n_crops)

    def stats(self) -> NormStats:
        return NormStats(crop_mean=float(self.crop_mean), crop_std=float(self.crop_std),
                         depth_mean=float(self.depth_mean), depth_std=float(self.depth_std),
                         n_crops=self._n_stat_crops)

    def model_args(self) -> dict:
        """Constructor arguments as plain values (stored in checkpoints)."""
        return to_dict(self.cfg)

    def _check(self, crop: torch.Tensor, depth: torch.Tensor | None) -> None:
        s = self.cfg.im_size
        if crop.ndim != 3 or crop.shape[1] != s or crop.shape[2] != s:
            raise GQCNNInputError(f"crop: expected shape (N, {s}, {s}) depth in metres, got {tuple(crop.shape)}")
        if depth is None:
            raise GQCNNInputError("depth: the grasp depth (N,) in metres is required, got None")
        if depth.shape != (crop.shape[0],):
            raise GQCNNInputError(f"depth: expected shape ({crop.shape[0]},) to match crop, got {tuple(depth.shape)}")

    def forward(self, crop: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """Logits (N,) of raw crops (N, H, W) and grasp depths (N,), both float32 metres."""
        self._check(crop, depth)
        d = depth[:, None, None]
        crop = torch.where(crop > 0, crop, d)  # no reading (0 or NaN) -> the grasp depth
        if self.cfg.normalisation == "grasp_depth":
            crop = crop - d
        x = ((crop - self.crop_mean) / self.crop_std).unsqueeze(1).contiguous(memory_format=torch.channels_last)
        z = ((depth - self.depth_mean) / self.depth_std).unsqueeze(1)
        h = torch.cat([self.image_fc(self.image(x)), self.pose_fc(z)], dim=1)
        return self.merge(h).squeeze(1)

    # ----------------------------------------------------------------- inference
    @torch.inference_mode()
    def predict(self, crops: np.ndarray, depths: np.ndarray | None, *, batch_size: int = 2048) -> np.ndarray:
        """Success probabilities (N,) float32 of raw crops (N, H, W) and grasp depths (N,) in metres.

        Runs in eval mode (no dropout) in batches of ``batch_size``; the module's train/eval mode is restored.

        Raises:
            GQCNNInputError: Wrong shapes, a missing depth, or non-numeric arrays.
        """
        crops_t, depths_t = _as_inputs(crops, depths)
        self._check(crops_t, depths_t)
        was_training = self.training
        self.eval()
        try:
            out = [torch.sigmoid(self(crops_t[i:i + batch_size], depths_t[i:i + batch_size]))
                   for i in range(0, crops_t.shape[0], batch_size)]
        finally:
            self.train(was_training)
        return torch.cat(out).numpy() if out else np.zeros(0, np.float32)

    @classmethod
    def from_checkpoint(cls, path: str | Path) -> GQCNN:
        """Rebuild a trained model (weights + normalisation) from a ``gqcnn`` checkpoint alone, in eval mode.

        Raises:
            models.checkpoint.CheckpointError: Missing or damaged file, not a graspq checkpoint, another model kind, or
                non-finite or mismatched weights.
        """
        return cls.from_loaded(read_checkpoint(path, (KIND,)), where=str(path))

    @classmethod
    def from_loaded(cls, ckpt: dict, *, where: str = "checkpoint") -> GQCNN:
        """:meth:`from_checkpoint` for a checkpoint dict already read by :func:`models.checkpoint.read_checkpoint`."""
        meta = ckpt.get("graspq") or {}
        if meta.get("kind") != KIND:
            raise CheckpointError(f"{where}: checkpoint is a {meta.get('kind')!r} model, expected {KIND!r}")
        model = cls(from_dict(GQCNNConfig, model_args(meta, where), where=f"{where}: model_args"))
        load_weights(model, ckpt, where)
        if meta.get("stats"):
            model._n_stat_crops = int(meta["stats"].get("n_crops", 0))
        return model.eval()


def _as_inputs(crops: np.ndarray, depths: np.ndarray | None) -> tuple[torch.Tensor, torch.Tensor | None]:
    try:
        c = torch.from_numpy(np.ascontiguousarray(crops, dtype=np.float32))
        d = None if depths is None else torch.from_numpy(np.ascontiguousarray(depths, dtype=np.float32))
    except (TypeError, ValueError) as exc:
        raise GQCNNInputError(f"crops/depths: expected numeric arrays in metres ({exc})") from None
    return c, d
