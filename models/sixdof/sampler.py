"""6-DoF grasp sampling on a point cloud: VAE samples, evaluator scores, optional refinement.

Python API used by the planner::

    sampler = GraspSampler6DoF.from_checkpoints("runs/vae/checkpoints/best.ckpt",
                                                "runs/evaluator/checkpoints/best.ckpt")
    T_cam_grasp, width, score = sampler.sample(points_cam, num_samples=200, rng=0, refine_steps=10)

``points_cam`` is an (P, 3) object cloud in the camera frame (m). The cloud is resampled to the checkpoints'
``num_points`` and centred on its mean; the VAE decodes ``num_samples`` latents drawn from the prior; the
evaluator scores them and (``refine_steps > 0``) refines them; poses are moved back to the camera frame. Results
are sorted best first: ``T_cam_grasp`` (N, 4, 4) float64 (gripper frame: x closing axis, z approach), ``width``
(N,) m (VAE prediction, clipped to the gripper range) and ``score`` (N,) the evaluator's P(success).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from models.sixdof.evaluator import GraspEvaluator, load_evaluator
from models.sixdof.geometry import centre_cloud, resample_points
from models.sixdof.refine import RefineConfig, refine_grasps
from models.sixdof.vae import GraspVAE, load_vae, matrix_to_rot6d, rot6d_to_matrix

__all__ = ["CloudError", "SampledGrasps", "SampleDetail", "GraspSampler6DoF", "check_cloud", "as_rng"]

MIN_POINTS = 32
"""Fewest finite points a cloud must have (checkpoints may ask for more through ``stats.min_points``)."""


class CloudError(ValueError):
    """A point cloud the sampler cannot use (empty, wrong shape, NaN/inf, too few points)."""


class SampledGrasps(NamedTuple):
    """Grasps in the camera frame, best first (unpacks as ``T_cam_grasp, width, score``)."""

    T_cam_grasp: np.ndarray
    width: np.ndarray
    score: np.ndarray


@dataclasses.dataclass(frozen=True)
class SampleDetail:
    """One call's samples in sampling order (camera frame).

    Attributes:
        T_cam_grasp: (N, 4, 4) refined poses; width: (N,) m; score: (N,) P(success) after refinement.
        T_initial: (N, 4, 4) decoded poses before refinement; score_initial: (N,) their scores.
        history: (steps + 1, N) scores of the current poses after each refinement step.
    """

    T_cam_grasp: np.ndarray
    width: np.ndarray
    score: np.ndarray
    T_initial: np.ndarray
    score_initial: np.ndarray
    history: np.ndarray


def check_cloud(points: object, min_points: int = MIN_POINTS, name: str = "points") -> np.ndarray:
    """Validate a cloud and return it as (P, 3) float64.

    Raises:
        CloudError: Not an (P, 3) array, any non-finite value, or fewer than ``min_points`` points.
    """
    try:
        pts = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise CloudError(f"{name}: expected an (P, 3) array of points in metres, got {type(points).__name__}") from None
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise CloudError(f"{name}: expected shape (P, 3), got {pts.shape}")
    if len(pts) == 0:
        raise CloudError(f"{name}: empty point cloud (0 points); segment the object first")
    bad = ~np.all(np.isfinite(pts), axis=1)
    if bad.any():
        raise CloudError(f"{name}: {int(bad.sum())} of {len(pts)} points are NaN or inf; drop them before sampling")
    if len(pts) < min_points:
        raise CloudError(f"{name}: only {len(pts)} points, need at least {min_points}")
    return pts


def as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    """A numpy Generator from a Generator, a seed or None (fresh entropy)."""
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


class GraspSampler6DoF:
    """VAE sampler + evaluator (+ refinement) on object clouds in the camera frame.

    Args:
        vae: Trained VAE (eval mode).
        evaluator: Trained evaluator (eval mode).
        vae_points: Points fed to the VAE (its training ``num_points``).
        evaluator_points: Points fed to the evaluator.
        min_points: Fewest points accepted.
        refine: Refinement settings (``sample(refine_steps=...)`` overrides the step count).
        min_width, max_width: Width range of the gripper, m.
    """

    def __init__(self, vae: GraspVAE, evaluator: GraspEvaluator, *, vae_points: int = 1024,
                 evaluator_points: int = 1024, min_points: int = MIN_POINTS, refine: RefineConfig | None = None,
                 min_width: float = 0.0, max_width: float | None = None) -> None:
        self.vae, self.evaluator = vae.eval(), evaluator.eval()
        self.vae_points, self.evaluator_points, self.min_points = int(vae_points), int(evaluator_points), min_points
        self.refine = refine or RefineConfig()
        self.min_width = float(min_width)
        self.max_width = float(max_width if max_width is not None else vae.cfg.max_width)

    @property
    def num_points(self) -> int:
        """Points per cloud the VAE was trained on (a caller may subsample to this many)."""
        return self.vae_points

    @classmethod
    def from_checkpoints(cls, vae_ckpt: str | Path, evaluator_ckpt: str | Path,
                         refine: RefineConfig | None = None) -> GraspSampler6DoF:
        """Build from a ``vae`` and an ``evaluator`` checkpoint (each rebuilds its model alone).

        Raises:
            models.checkpoint.CheckpointError: A missing or unreadable file, or checkpoints of the wrong kinds.
        """
        vae, vmeta = load_vae(str(vae_ckpt))
        evaluator, emeta = load_evaluator(str(evaluator_ckpt))
        vstats, estats = vmeta.get("stats", {}), emeta.get("stats", {})
        gripper = evaluator.cfg.gripper
        return cls(vae, evaluator, vae_points=int(vstats.get("num_points", 1024)),
                   evaluator_points=int(estats.get("num_points", 1024)),
                   min_points=max(MIN_POINTS, int(vstats.get("min_points", 0)), int(estats.get("min_points", 0))),
                   refine=refine, min_width=gripper.min_opening, max_width=gripper.max_opening)

    def _centred(self, pts: np.ndarray, num: int, rng: np.random.Generator) -> tuple[torch.Tensor, np.ndarray]:
        sub = resample_points(pts, num, rng)
        centred, mean = centre_cloud(sub)
        return torch.from_numpy(centred.astype(np.float32))[None], mean

    @torch.no_grad()
    def sample(self, points: np.ndarray, num_samples: int = 200, rng: np.random.Generator | int | None = None,
               refine_steps: int | None = None, *, sort: bool = True) -> SampledGrasps:
        """Sample, score and refine grasps on one object cloud.

        Args:
            points: (P, 3) object points, camera frame, m.
            num_samples: Grasps to return.
            rng: numpy Generator or seed (resampling and latent draws); None: fresh entropy.
            refine_steps: Refinement steps (None: ``self.refine.steps``; 0: no refinement).
            sort: Sort by score, best first.

        Raises:
            CloudError: Empty cloud, NaN/inf points, wrong shape or too few points.
        """
        d = self.sample_detailed(points, num_samples, rng, refine_steps)
        order = np.argsort(-d.score, kind="stable") if sort else np.arange(num_samples)
        return SampledGrasps(d.T_cam_grasp[order], d.width[order], d.score[order])

    @torch.no_grad()
    def sample_detailed(self, points: np.ndarray, num_samples: int = 200,
                        rng: np.random.Generator | int | None = None, refine_steps: int | None = None
                        ) -> SampleDetail:
        """Like :meth:`sample` (unsorted) but also returns the grasps before refinement and the score history."""
        if num_samples < 1:
            raise ValueError(f"num_samples: expected >= 1, got {num_samples}")
        pts = check_cloud(points, self.min_points)
        rng = as_rng(rng)
        gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
        x_vae, mean_vae = self._centred(pts, self.vae_points, rng)
        z = self.vae.sample_prior(1, num_samples, gen)
        R, t, width = self.vae.decode(self.vae.prepare_decoder(x_vae), z)
        if self.evaluator_points == self.vae_points:
            x_ev, mean_ev = x_vae, mean_vae
        else:
            x_ev, mean_ev = self._centred(pts, self.evaluator_points, rng)
        t = t + torch.from_numpy((mean_vae - mean_ev).astype(np.float32))  # into the evaluator's centred frame
        cfg = self.refine if refine_steps is None else dataclasses.replace(self.refine, steps=int(refine_steps))
        cloud = self.evaluator.encode_cloud(x_ev)
        res = refine_grasps(self.evaluator, cloud, R, t, cfg, gen)
        w = np.clip(width[0].double().numpy(), self.min_width, self.max_width)
        history = torch.sigmoid(res.history[:, 0]).double().numpy()
        return SampleDetail(
            T_cam_grasp=_poses(res.R[0], res.t[0], mean_ev), width=w,
            score=torch.sigmoid(res.logit[0]).double().numpy(), T_initial=_poses(R[0], t[0], mean_ev),
            score_initial=history[0], history=history)

    @torch.no_grad()
    def score(self, points: np.ndarray, T_cam_grasp: np.ndarray, rng: np.random.Generator | int | None = None
              ) -> np.ndarray:
        """Evaluator P(success) (N,) of given grasps (N, 4, 4) ``T_cam_grasp`` on a cloud (P, 3), camera frame."""
        pts = check_cloud(points, self.min_points)
        T = np.asarray(T_cam_grasp, dtype=np.float64).reshape(-1, 4, 4)
        if len(T) == 0:
            return np.zeros(0)
        x, mean = self._centred(pts, self.evaluator_points, as_rng(rng))
        R = torch.from_numpy(T[:, :3, :3].astype(np.float32))[None]
        t = torch.from_numpy((T[:, :3, 3] - mean).astype(np.float32))[None]
        return torch.sigmoid(self.evaluator(x, R, t)[0]).double().numpy()


def _poses(R: torch.Tensor, t: torch.Tensor, mean: np.ndarray) -> np.ndarray:
    """(N, 4, 4) float64 camera-frame poses from centred-frame rotations (re-orthonormalised) and centres."""
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, :3, :3] = rot6d_to_matrix(matrix_to_rot6d(R.double())).numpy()
    T[:, :3, 3] = t.double().numpy() + mean
    return T
