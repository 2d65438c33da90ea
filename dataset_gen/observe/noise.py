"""Depth sensor noise: per-image gamma scale, additive correlated Gaussian noise, a projector-camera triangulation
(disparity quantisation, projector shadows) and missing pixels; named presets per sensor kind.

Observation stage: applied by the dataset job (and the benchmarks) to the rendered depth of ``observe.render``
before crops and clouds are cut from it. Depth is float32 metres, 0 = no reading.

Presets (:data:`NOISE_PRESETS`, usable in configs as ``noise: giga_dex`` or ``noise: {preset: industrial,
dropout_prob: 0.01}``; a plain mapping of fields still works): ``clean``, ``giga_dex`` (GIGA's ``--add-noise dex``),
``structured_light`` (Primesense / Kinect v1) and ``industrial`` (PhoXi-like). docs/observations.md gives their
fields and where each number comes from.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from dataset_gen.config import ConfigError, from_dict, to_dict
from dataset_gen.observe.viewpoints import RenderError

__all__ = [
    "TriangulationConfig",
    "NoiseConfig",
    "NOISE_PRESETS",
    "make_noise",
    "pick_noise",
    "apply_depth_noise",
    "depth_edges",
    "projector_shadow",
    "quantize_disparity",
    "bilinear_grid_field",
]


@dataclass(frozen=True)
class TriangulationConfig:
    """A rectified projector-camera pair (structured light): disparity quantisation and projector shadows.

    The projector sits ``baseline`` along camera +x (``projector_side: right``, the Kinect v1 / Primesense layout:
    the IR projector is 7.5 cm from the IR camera) or -x (``left``); image rows are its epipolar lines. A surface
    point at depth z has disparity ``d = focal_baseline / z`` px, so a disparity resolution of ``disparity_step`` px
    gives depth steps of ``z^2 disparity_step / focal_baseline`` (growing with z^2).

    Attributes:
        focal_baseline: Focal length x baseline, px m (Primesense: 525 px x 0.075 m = 39.375).
        disparity_step: Disparity resolution, px (Kinect v1 / Primesense: 1/8 px, Khoshelham & Elberink 2012,
            "Accuracy and resolution of Kinect depth data"); 0: depth is not quantised.
        shadow: Pixels the projector cannot light (hidden from it by a nearer surface) read 0.
        projector_side: ``right`` (camera +x) or ``left`` (camera -x); shadows fall on the other side of objects.
    """

    focal_baseline: float = 39.375
    disparity_step: float = 0.125
    shadow: bool = True
    projector_side: Literal["right", "left"] = "right"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.focal_baseline) and self.focal_baseline > 0):
            raise RenderError(f"noise.triangulation.focal_baseline: expected > 0 px m, got {self.focal_baseline}")
        if not (math.isfinite(self.disparity_step) and self.disparity_step >= 0):
            raise RenderError(f"noise.triangulation.disparity_step: expected >= 0 px, got {self.disparity_step}")
        if self.projector_side not in ("right", "left"):
            raise RenderError(f"noise.triangulation.projector_side: expected 'right' or 'left', "
                              f"got {self.projector_side!r}")

    def depth_step(self, z: float) -> float:
        """Depth difference between two neighbouring disparity levels at depth ``z`` m (first order), m."""
        return z * z * self.disparity_step / self.focal_baseline


@dataclass(frozen=True)
class NoiseConfig:
    """Depth sensor noise (every term off by default: clean data).

    Applied in this order to the valid (> 0) pixels: the multiplicative gamma factor, the additive Gaussian field,
    disparity quantisation, then missing pixels (random dropout, dropped depth edges, projector shadows), set to 0.
    Edges and shadows are found on the clean depth (they come from the scene's geometry).

    Attributes:
        gamma_shape: Shape k of the multiplicative gamma noise: ONE factor g ~ Gamma(k, 1/k) (mean 1, variance
            1 / k) scales the whole image, as in Dex-Net 2.0 (gqcnn's trainer draws one per image) and GIGA
            (``apply_dex_noise``: ``np.random.gamma(1000, 0.001)``); k = 1000 there; None disables it. (Up to
            graspq 0.x this drew one factor per pixel; no shipped config set it, so no dataset changed.)
        gaussian_sigma: Strength of the additive correlated Gaussian noise, m (Dex-Net 2.0 / GIGA: 0.005); 0
            disables it. ``bicubic`` grid: the RMS over the image; ``bilinear``: the std of each grid node.
        gaussian_corr_length: Grid spacing of that noise, px (``bilinear``: the image is divided by it, GIGA's
            ``gp_scale`` = 4).
        gaussian_prob: Probability that an image gets the Gaussian term at all (GIGA / Dex-Net: 0.5); 1: always
            (no random number is drawn for the choice).
        gaussian_grid: ``bicubic``: i.i.d. N(0, 1) nodes spaced ``gaussian_corr_length`` px, bicubically upsampled
            and rescaled to RMS ``gaussian_sigma``; ``bilinear``: GIGA's / Dex-Net's field, int(H / c) x int(W / c)
            nodes of N(0, sigma^2), bilinearly upsampled with zeros beyond the border, not rescaled
            (:func:`bilinear_grid_field`).
        triangulation: Disparity quantisation and projector shadows of a structured-light sensor; None: off.
        dropout_prob: Probability that any valid pixel reads 0.
        edge_dropout_prob: Probability that a pixel at a depth discontinuity reads 0.
        edge_threshold: Depth jump to a 4-neighbour that makes a pixel a discontinuity, m.
    """

    gamma_shape: float | None = None
    gaussian_sigma: float = 0.0
    gaussian_corr_length: float = 8.0
    gaussian_prob: float = 1.0
    gaussian_grid: Literal["bicubic", "bilinear"] = "bicubic"
    triangulation: TriangulationConfig | None = None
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
        if self.gaussian_grid not in ("bicubic", "bilinear"):
            raise RenderError(f"noise.gaussian_grid: expected 'bicubic' or 'bilinear', got {self.gaussian_grid!r}")
        for name in ("gaussian_prob", "dropout_prob", "edge_dropout_prob"):
            if not 0 <= getattr(self, name) <= 1:
                raise RenderError(f"noise.{name}: expected a probability in [0, 1], got {getattr(self, name)}")
        if not self.edge_threshold > 0:
            raise RenderError(f"noise.edge_threshold: expected > 0, got {self.edge_threshold}")
        if self.triangulation is not None and not isinstance(self.triangulation, TriangulationConfig):
            raise RenderError(f"noise.triangulation: expected a TriangulationConfig or None, "
                              f"got {self.triangulation!r}")

    @property
    def enabled(self) -> bool:
        """Whether any noise term is on."""
        return (self.gamma_shape is not None or (self.gaussian_sigma > 0 and self.gaussian_prob > 0)
                or self.triangulation is not None or self.dropout_prob > 0 or self.edge_dropout_prob > 0)

    def terms(self) -> tuple[str, ...]:
        """The names of the terms that are on, in the order they are applied (for reports and cards)."""
        tri = self.triangulation
        return tuple(name for name, on in (
            ("gamma", self.gamma_shape is not None),
            ("Gaussian", self.gaussian_sigma > 0 and self.gaussian_prob > 0),
            ("quantisation", tri is not None and tri.disparity_step > 0),
            ("shadows", tri is not None and tri.shadow),
            ("dropout", self.dropout_prob > 0),
            ("edge dropout", self.edge_dropout_prob > 0)) if on)

    def preset_name(self) -> str | None:
        """The name of the preset this model equals, or None (a custom model)."""
        return next((name for name, preset in NOISE_PRESETS.items() if preset == self), None)

    # --- config -------------------------------------------------------------------------------
    @classmethod
    def _from_config_value(cls, value: Any, where: str) -> NoiseConfig | None:
        """Config hook: ``noise: structured_light`` or ``noise: {preset: industrial, dropout_prob: 0.01}``.

        Returns None for a plain mapping of fields, which the config loader then builds itself.
        """
        if isinstance(value, str):
            return _from_preset(value, {}, where)
        if isinstance(value, Mapping) and "preset" in value:
            return _from_preset(value["preset"], {k: v for k, v in value.items() if k != "preset"}, where)
        if isinstance(value, Mapping):
            return None
        raise ConfigError(f"{where}: expected a noise preset name {sorted(NOISE_PRESETS)} or a mapping, got {value!r}")


NOISE_PRESETS: dict[str, NoiseConfig] = {
    # No noise: the renderer's exact depth.
    "clean": NoiseConfig(),
    # GIGA's `--add-noise dex` (UT-Austin-RPL/GIGA src/vgn/utils/misc.py::apply_dex_noise, Dex-Net 2.0's values):
    # one Gamma(1000, 0.001) factor per image; with probability 0.5 a 5 mm Gaussian drawn on a grid at a quarter of
    # the resolution, bilinearly upsampled.
    "giga_dex": NoiseConfig(gamma_shape=1000.0, gaussian_sigma=0.005, gaussian_corr_length=4.0, gaussian_prob=0.5,
                            gaussian_grid="bilinear"),
    # Primesense Carmine / Kinect v1 (camera preset `primesense`): 1/8 px disparity steps with f b = 525 px x
    # 0.075 m (1.56 mm at 0.7 m, 3.2 mm at 1 m), the projector's shadow beside foreground edges, half the depth
    # edges dropped, 0.5 % random holes and 1 mm correlated noise (its axial noise is ~1.4 mm at 0.7 m, Nguyen et
    # al. 2012, of which the quantisation gives ~0.45 mm).
    "structured_light": NoiseConfig(gaussian_sigma=0.001, gaussian_corr_length=4.0,
                                    triangulation=TriangulationConfig(), dropout_prob=0.005, edge_dropout_prob=0.5),
    # PhoXi-like industrial structured light (camera preset `phoxi`): 1 % sparse missing pixels stored as 0,
    # 0.25 mm nearly independent noise, 10 % of the depth edges dropped, no visible quantisation, projector shadows
    # for an assumed 0.2 m baseline at 552.5 px (110.5 px m; not a datasheet figure).
    "industrial": NoiseConfig(gaussian_sigma=0.00025, gaussian_corr_length=2.0,
                              triangulation=TriangulationConfig(focal_baseline=110.5, disparity_step=0.0),
                              dropout_prob=0.01, edge_dropout_prob=0.1),
}
"""Named sensor noise models (module docstring); :func:`make_noise` builds one with fields overridden."""


def _from_preset(preset: Any, overrides: Mapping[str, Any], where: str) -> NoiseConfig:
    if not isinstance(preset, str) or preset not in NOISE_PRESETS:
        raise ConfigError(f"{where}: unknown noise preset {preset!r}; known presets: {sorted(NOISE_PRESETS)}")
    base = NOISE_PRESETS[preset]
    if not overrides:
        return base
    data = to_dict(base)
    for key, value in overrides.items():
        nested = data.get(key)
        data[key] = {**nested, **value} if isinstance(nested, dict) and isinstance(value, Mapping) else value
    return from_dict(NoiseConfig, data, where=where)


def make_noise(preset: str = "clean", **overrides: Any) -> NoiseConfig:
    """A preset noise model with some fields overridden (a ``triangulation`` mapping updates the preset's).

    Raises:
        ConfigError: Unknown preset, unknown field or an invalid value.
    """
    return _from_preset(preset, overrides, "noise")


def pick_noise(noise: NoiseConfig, mix: tuple[NoiseConfig, ...], rng: np.random.Generator) -> NoiseConfig:
    """The noise model of one image: ``noise`` when ``mix`` is empty (nothing is drawn, so a dataset without a
    mixture stays bit-identical), else one model of ``mix`` drawn uniformly (one integer from ``rng``).

    A training set rendered through a mixture of sensor models (``DatasetConfig.noise_mix``) holds images of each,
    as real deployments see one sensor or another.
    """
    if not mix:
        return noise
    return mix[int(rng.integers(len(mix)))]


# ---------------------------------------------------------------------------------------------
# Terms
# ---------------------------------------------------------------------------------------------


def _correlated_field(shape: tuple[int, int], corr: float, rng: np.random.Generator) -> np.ndarray:
    """(H, W) zero-mean Gaussian field with unit RMS over the image and correlation length ``corr`` px.

    i.i.d. N(0, 1) values on a grid spaced ``corr`` px, bicubically upsampled, scaled to unit root mean square
    (interpolation lowers the variance between grid nodes).
    """
    import cv2  # deferred: cv2 (heavy; the views and the planner types load without it)

    H, W = shape
    gh, gw = int(math.ceil(H / corr)) + 1, int(math.ceil(W / corr)) + 1
    low = rng.standard_normal((gh, gw)).astype(np.float32)
    big = cv2.resize(low, (int(round(gw * corr)), int(round(gh * corr))), interpolation=cv2.INTER_CUBIC)
    field = big[:H, :W].astype(np.float64)
    return field / max(float(np.sqrt(np.mean(field**2))), 1e-12)


def _linear_weights(n_out: int, n_in: int) -> np.ndarray:
    """(n_out, n_in) weights of 1-D linear interpolation with pixel-centre alignment and zeros outside.

    Output sample i sits at input coordinate x = (i + 0.5) n_in / n_out - 0.5; nodes outside [0, n_in) read 0.
    """
    x = (np.arange(n_out) + 0.5) * (n_in / n_out) - 0.5
    lo = np.floor(x).astype(int)
    t = x - lo
    A = np.zeros((n_out, n_in))
    rows = np.arange(n_out)
    for node, w in ((lo, 1.0 - t), (lo + 1, t)):
        ok = (node >= 0) & (node < n_in)
        A[rows[ok], node[ok]] += w[ok]
    return A


def bilinear_grid_field(shape: tuple[int, int], scale: float, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """(H, W) float64 Gaussian field of GIGA's / Dex-Net 2.0's ``apply_dex_noise``.

    ``int(H / scale) x int(W / scale)`` i.i.d. N(0, sigma^2) nodes (one ``rng.standard_normal`` call), resized to
    (H, W) as ``skimage.transform.resize(order=1, mode="constant", anti_aliasing=False)`` does (that is,
    ``scipy.ndimage.zoom(order=1, mode="grid-constant", grid_mode=True)``): bilinear, pixel-centre aligned, zeros
    beyond the border (the outer half cell fades towards 0). Not rescaled: between nodes the std drops to
    2/3 sigma at the cell centres.
    """
    H, W = shape
    gh, gw = max(int(H / scale), 1), max(int(W / scale), 1)
    nodes = rng.standard_normal((gh, gw)) * sigma
    return _linear_weights(H, gh) @ nodes @ _linear_weights(W, gw).T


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


def projector_shadow(depth: np.ndarray, tri: TriangulationConfig) -> np.ndarray:
    """(H, W) bool: valid pixels the projector cannot light because a nearer surface hides them from it.

    With the projector along camera +x, a surface point seen at column u with disparity d(u) = fb / z lies on the
    projector's column p(u) = u - d(u) of the same row. It is hidden when a pixel further right projects at or left
    of it, p(u') < p(u) for some u' > u (then d(u') > d(u) + (u' - u): a nearer surface between it and the
    projector). The shadow beside a foreground edge is fb (1/z_near - 1/z_far) px wide, on the side away from the
    projector. Missing pixels (0 / NaN) neither cast nor receive shadows.
    """
    d = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    if tri.projector_side == "left":  # mirror the columns: the same test with the projector on the right
        return projector_shadow(d[:, ::-1], TriangulationConfig(tri.focal_baseline, tri.disparity_step,
                                                                tri.shadow, "right"))[:, ::-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(valid, np.arange(d.shape[1])[None, :] - tri.focal_baseline / d, np.inf)
    right_min = np.minimum.accumulate(p[:, ::-1], axis=1)[:, ::-1]  # min over columns >= u
    beyond = np.full_like(p, np.inf)
    beyond[:, :-1] = right_min[:, 1:]  # min over columns > u
    return valid & (beyond < p)


def quantize_disparity(depth: np.ndarray, tri: TriangulationConfig) -> np.ndarray:
    """Depth rounded to the nearest disparity level: z' = fb / (step round(fb / (z step))); 0 stays 0 (float64)."""
    d = np.asarray(depth, dtype=np.float64)
    if tri.disparity_step <= 0:
        return d.copy()
    valid = np.isfinite(d) & (d > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        disp = np.round(tri.focal_baseline / d / tri.disparity_step) * tri.disparity_step
        out = tri.focal_baseline / disp
    return np.where(valid & (disp > 0), out, 0.0)


def apply_depth_noise(depth: np.ndarray, cfg: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """A noisy copy of a depth image (the input is not modified).

    Random draws, in this order (so a term that is off draws nothing and the others stay bit-identical): the gamma
    factor (one scalar), the Gaussian term's coin (only when 0 < ``gaussian_prob`` < 1), its grid, the dropout
    uniforms, the edge-dropout uniforms.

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
    clean = np.where(valid, d, 0.0)
    out = clean
    if cfg.gamma_shape is not None:
        k = cfg.gamma_shape
        out = out * rng.gamma(k, 1.0 / k)
    p = cfg.gaussian_prob
    if cfg.gaussian_sigma > 0 and p > 0 and (p >= 1 or rng.random() < p):
        if cfg.gaussian_grid == "bilinear":
            out = out + bilinear_grid_field(d.shape, cfg.gaussian_corr_length, cfg.gaussian_sigma, rng)
        else:
            out = out + cfg.gaussian_sigma * _correlated_field(d.shape, cfg.gaussian_corr_length, rng)
    drop = np.zeros(d.shape, dtype=bool)
    tri = cfg.triangulation
    if tri is not None:
        out = quantize_disparity(np.where(valid & (out > 0), out, 0.0), tri)
        if tri.shadow:
            drop |= projector_shadow(clean, tri)
    if cfg.dropout_prob > 0:
        drop |= rng.random(d.shape) < cfg.dropout_prob
    if cfg.edge_dropout_prob > 0:
        drop |= depth_edges(clean, cfg.edge_threshold) & (rng.random(d.shape) < cfg.edge_dropout_prob)
    keep = valid & ~drop & (out > 0)
    return np.where(keep, out, 0.0).astype(np.float32)
