"""Depth sensor noise: multiplicative gamma, additive correlated Gaussian noise and missing pixels.

Observation stage: applied by the dataset job (and the policy benchmark) to the rendered depth of
``observe.render`` before crops and clouds are cut from it. Depth is float32 metres, 0 = no reading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dataset_gen.observe.viewpoints import RenderError

__all__ = ["NoiseConfig", "apply_depth_noise", "depth_edges"]


@dataclass(frozen=True)
class NoiseConfig:
    """Depth sensor noise (every term off by default: clean data).

    Applied in this order to the valid (> 0) pixels: multiplicative gamma noise, additive correlated Gaussian
    noise, then missing pixels. Missing pixels are set to 0.

    Attributes:
        gamma_shape: Shape k of the multiplicative gamma noise (mean 1, variance 1 / k), Dex-Net 2.0 uses
            k = 1000; None disables it.
        gaussian_sigma: Root mean square over the image of the additive correlated Gaussian noise, m
            (Dex-Net 2.0: 0.005); 0 disables it.
        gaussian_corr_length: Correlation length of that noise, px: i.i.d. samples on a grid with this spacing,
            bicubically upsampled to the image.
        dropout_prob: Probability that any valid pixel reads 0.
        edge_dropout_prob: Probability that a pixel at a depth discontinuity reads 0.
        edge_threshold: Depth jump to a 4-neighbour that makes a pixel a discontinuity, m.
    """

    gamma_shape: float | None = None
    gaussian_sigma: float = 0.0
    gaussian_corr_length: float = 8.0
    dropout_prob: float = 0.0
    edge_dropout_prob: float = 0.0
    edge_threshold: float = 0.01

    def __post_init__(self) -> None:
        if self.gamma_shape is not None and not self.gamma_shape > 0:
            raise RenderError(f"noise.gamma_shape: expected > 0 or None, got {self.gamma_shape}")
        if not self.gaussian_sigma >= 0:
            raise RenderError(f"noise.gaussian_sigma: expected >= 0, got {self.gaussian_sigma}")
        if not self.gaussian_corr_length >= 1:
            raise RenderError(f"noise.gaussian_corr_length: expected >= 1 px, got {self.gaussian_corr_length}")
        for name in ("dropout_prob", "edge_dropout_prob"):
            if not 0 <= getattr(self, name) <= 1:
                raise RenderError(f"noise.{name}: expected a probability in [0, 1], got {getattr(self, name)}")
        if not self.edge_threshold > 0:
            raise RenderError(f"noise.edge_threshold: expected > 0, got {self.edge_threshold}")

    @property
    def enabled(self) -> bool:
        """Whether any noise term is on."""
        return (self.gamma_shape is not None or self.gaussian_sigma > 0 or self.dropout_prob > 0
                or self.edge_dropout_prob > 0)


def _correlated_field(shape: tuple[int, int], corr: float, rng: np.random.Generator) -> np.ndarray:
    """(H, W) zero-mean Gaussian field with unit RMS over the image and correlation length ``corr`` px.

    i.i.d. N(0, 1) values on a grid spaced ``corr`` px, bicubically upsampled, scaled to unit root mean square
    (interpolation lowers the variance between grid nodes).
    """
    import cv2

    H, W = shape
    gh, gw = int(math.ceil(H / corr)) + 1, int(math.ceil(W / corr)) + 1
    low = rng.standard_normal((gh, gw)).astype(np.float32)
    big = cv2.resize(low, (int(round(gw * corr)), int(round(gh * corr))), interpolation=cv2.INTER_CUBIC)
    field = big[:H, :W].astype(np.float64)
    return field / max(float(np.sqrt(np.mean(field**2))), 1e-12)


def depth_edges(depth: np.ndarray, threshold: float) -> np.ndarray:
    """(H, W) bool: pixels whose depth differs from a 4-neighbour's by more than ``threshold`` (0s count)."""
    d = np.asarray(depth, dtype=np.float64)
    edge = np.zeros(d.shape, dtype=bool)
    jump_v = np.abs(np.diff(d, axis=0)) > threshold
    jump_h = np.abs(np.diff(d, axis=1)) > threshold
    edge[:-1] |= jump_v
    edge[1:] |= jump_v
    edge[:, :-1] |= jump_h
    edge[:, 1:] |= jump_h
    return edge


def apply_depth_noise(depth: np.ndarray, cfg: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """A noisy copy of a depth image (the input is not modified).

    Args:
        depth: (H, W) depth, m; 0 or NaN means no reading (kept as 0).
        cfg: The noise model.
        rng: Source of randomness; the same generator state gives the same image.

    Returns:
        (H, W) float32 depth, m, 0 where there is no reading.
    """
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise RenderError(f"apply_depth_noise: depth must be (H, W), got shape {d.shape}")
    valid = np.isfinite(d) & (d > 0)
    out = np.where(valid, d, 0.0)
    if cfg.gamma_shape is not None:
        k = cfg.gamma_shape
        out = out * rng.gamma(k, 1.0 / k, size=d.shape)
    if cfg.gaussian_sigma > 0:
        out = out + cfg.gaussian_sigma * _correlated_field(d.shape, cfg.gaussian_corr_length, rng)
    drop = np.zeros(d.shape, dtype=bool)
    if cfg.dropout_prob > 0:
        drop |= rng.random(d.shape) < cfg.dropout_prob
    if cfg.edge_dropout_prob > 0:
        drop |= depth_edges(np.where(valid, d, 0.0), cfg.edge_threshold) & (rng.random(d.shape) < cfg.edge_dropout_prob)
    keep = valid & ~drop & (out > 0)
    return np.where(keep, out, 0.0).astype(np.float32)
