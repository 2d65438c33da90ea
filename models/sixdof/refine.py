"""Grasp refinement with a learned evaluator: gradient ascent on the pose and/or Metropolis-Hastings.

Poses are ``(R, t)`` in the evaluator's (centred) cloud frame. Both methods move a grasp in the tangent space of
SE(3) at its current pose: ``R <- R Exp(w)`` (``w`` (3,) a rotation vector in the gripper frame, so the update
does not depend on the cloud frame) and ``t <- t + d`` (``d`` (3,) in the cloud frame, m).

* ``gradient``: the gradient of ``log P(success)`` with respect to ``(d, w)`` at zero is taken through the
  first-order retraction ``R (I + [w]x)`` (exact at ``w = 0``); each step moves along the normalised gradient by
  ``step_translation`` (m) and ``step_rotation_deg`` (degrees), both shrinking by ``decay`` per step
  (normalised steps keep the motion in metres and degrees whatever the logit scale).
* ``metropolis``: Gaussian proposals in ``(d, w)``; a proposal is accepted with probability
  ``min(1, (P_new / P_old) ** (1 / temperature))``.

With ``keep_best`` each grasp ends at the best-scoring pose seen (so refinement never lowers the score).
With a ``feasible`` test (e.g. the gripper's collision check, :mod:`models.sixdof.collision`) a step that turns a
feasible pose infeasible is rejected (the grasp keeps its last feasible pose), and a feasible pose always beats an
infeasible one in ``keep_best``: refinement never adds a collision.
The per-cloud part of the evaluator (the evaluator's ``encode_cloud``) is computed once by the caller.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Literal

import torch
import torch.nn.functional as F

from models.sixdof.evaluator import Evaluator, EvaluatorCache

__all__ = ["RefineConfig", "RefineResult", "Feasible", "hat", "so3_exp", "refine_grasps", "REFINERS"]


@dataclass(frozen=True)
class RefineConfig:
    """How to refine sampled grasps.

    Attributes:
        method: "gradient", "metropolis" or "none".
        steps: Refinement steps.
        step_translation: Gradient: first step length, m.
        step_rotation_deg: Gradient: first step angle, degrees.
        decay: Gradient: step-size factor per step.
        sigma_translation: Metropolis: proposal std of the translation, m.
        sigma_rotation_deg: Metropolis: proposal std of the rotation angle per axis, degrees.
        temperature: Metropolis: acceptance temperature (1: plain MH on P(success)).
        keep_best: Return the best-scoring pose seen for each grasp.
        top_k: Refine only the ``top_k`` best-scored grasps of each cloud (0: all); the others keep their pose.
    """

    method: Literal["gradient", "metropolis", "none"] = "gradient"
    steps: int = 10
    step_translation: float = 0.002
    step_rotation_deg: float = 2.0
    decay: float = 0.9
    sigma_translation: float = 0.004
    sigma_rotation_deg: float = 4.0
    temperature: float = 1.0
    keep_best: bool = True
    top_k: int = 0

    def __post_init__(self) -> None:
        if self.steps < 0 or self.step_translation < 0 or self.step_rotation_deg < 0 or not 0 < self.decay <= 1:
            raise ValueError(f"refine: steps >= 0, step sizes >= 0 and 0 < decay <= 1 expected, got {self}")
        if self.top_k < 0:
            raise ValueError(f"refine.top_k: expected >= 0 (0: refine all), got {self.top_k}")
        if self.sigma_translation < 0 or self.sigma_rotation_deg < 0 or self.temperature <= 0:
            raise ValueError(f"refine: sigmas >= 0 and temperature > 0 expected, got {self}")


@dataclass(frozen=True)
class RefineResult:
    """Refined grasps (centred cloud frame).

    Attributes:
        R: (B, S, 3, 3) rotations.
        t: (B, S, 3) centres, m.
        logit: (B, S) evaluator logits at the returned poses.
        history: (steps + 1, B, S) logits of the current poses after each step (entry 0: the input).
    """

    R: torch.Tensor
    t: torch.Tensor
    logit: torch.Tensor
    history: torch.Tensor


def hat(w: torch.Tensor) -> torch.Tensor:
    """Skew-symmetric matrices [w]x (..., 3, 3) of vectors w (..., 3)."""
    z = torch.zeros_like(w[..., 0])
    return torch.stack([
        torch.stack([z, -w[..., 2], w[..., 1]], -1),
        torch.stack([w[..., 2], z, -w[..., 0]], -1),
        torch.stack([-w[..., 1], w[..., 0], z], -1),
    ], dim=-2)


def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rotation matrices Exp(w) (..., 3, 3) of rotation vectors w (..., 3) (Rodrigues; exact at w = 0)."""
    theta = w.norm(dim=-1, keepdim=True).unsqueeze(-1)  # (..., 1, 1)
    K = hat(w)
    small = theta < 1e-8
    safe = torch.where(small, torch.ones_like(theta), theta)
    a = torch.where(small, torch.ones_like(theta), torch.sin(safe) / safe)
    b = torch.where(small, torch.full_like(theta, 0.5), (1 - torch.cos(safe)) / safe**2)
    eye = torch.eye(3, dtype=w.dtype).expand_as(K)
    return eye + a * K + b * (K @ K)


Poses = Iterator[tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]]
Feasible = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""(R (B, S, 3, 3), t (B, S, 3)) in the evaluator's centred frame -> (B, S) bool, True = allowed pose."""


def _ok(feasible: Feasible | None, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    if feasible is None:
        return torch.ones(t.shape[:-1], dtype=torch.bool)
    return torch.as_tensor(feasible(R, t), dtype=torch.bool).reshape(t.shape[:-1])


def _gradient(evaluator: Evaluator, cloud: EvaluatorCache, R: torch.Tensor, t: torch.Tensor, cfg: RefineConfig,
              generator: torch.Generator | None, feasible: Feasible | None = None) -> Poses:
    step_t, step_r = cfg.step_translation, math.radians(cfg.step_rotation_deg)
    ok = _ok(feasible, R, t)
    for _ in range(cfg.steps):
        with torch.enable_grad():
            d = torch.zeros_like(t, requires_grad=True)
            w = torch.zeros_like(t, requires_grad=True)
            logit = evaluator.logits(cloud, R + R @ hat(w), t + d)  # R (I + [w]x): R Exp(w) to first order
            g_d, g_w = torch.autograd.grad(F.logsigmoid(logit).sum(), [d, w])
        yield R, t, logit.detach(), ok
        t_new = t + step_t * g_d / g_d.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        R_new = R @ so3_exp(step_r * g_w / g_w.norm(dim=-1, keepdim=True).clamp_min(1e-12))
        if feasible is None:
            R, t = R_new, t_new
        else:  # reject a step that makes a feasible pose infeasible
            ok_new = _ok(feasible, R_new, t_new)
            take = ok_new | ~ok
            R = torch.where(take[..., None, None], R_new, R)
            t = torch.where(take[..., None], t_new, t)
            ok = torch.where(take, ok_new, ok)
        step_t, step_r = step_t * cfg.decay, step_r * cfg.decay
    yield R, t, evaluator.logits(cloud, R, t), ok


def _metropolis(evaluator: Evaluator, cloud: EvaluatorCache, R: torch.Tensor, t: torch.Tensor,
                cfg: RefineConfig, generator: torch.Generator | None, feasible: Feasible | None = None) -> Poses:
    logit = evaluator.logits(cloud, R, t)
    ok = _ok(feasible, R, t)
    yield R, t, logit, ok
    sr = math.radians(cfg.sigma_rotation_deg)
    for _ in range(cfg.steps):
        dt = torch.randn(t.shape, generator=generator, dtype=t.dtype) * cfg.sigma_translation
        dw = torch.randn(t.shape, generator=generator, dtype=t.dtype) * sr
        R_new, t_new = R @ so3_exp(dw), t + dt
        new = evaluator.logits(cloud, R_new, t_new)
        log_ratio = (F.logsigmoid(new) - F.logsigmoid(logit)) / cfg.temperature
        u = torch.rand(logit.shape, generator=generator, dtype=t.dtype)
        accept = torch.log(u.clamp_min(1e-12)) < log_ratio
        if feasible is not None:
            ok_new = _ok(feasible, R_new, t_new)
            accept &= ok_new | ~ok
            ok = torch.where(accept, ok_new, ok)
        R = torch.where(accept[..., None, None], R_new, R)
        t = torch.where(accept[..., None], t_new, t)
        logit = torch.where(accept, new, logit)
        yield R, t, logit, ok


def _none(evaluator: Evaluator, cloud: EvaluatorCache, R: torch.Tensor, t: torch.Tensor, cfg: RefineConfig,
          generator: torch.Generator | None, feasible: Feasible | None = None) -> Poses:
    yield R, t, evaluator.logits(cloud, R, t), _ok(feasible, R, t)


REFINERS: dict[str, Callable[..., Poses]] = {
    "gradient": _gradient,
    "metropolis": _metropolis,
    "none": _none,
}
"""Method -> generator of (R, t, logit, feasible) for the input pose and the pose after each step."""


@torch.no_grad()
def refine_grasps(evaluator: Evaluator, cloud: EvaluatorCache, R: torch.Tensor, t: torch.Tensor,
                  cfg: RefineConfig, generator: torch.Generator | None = None,
                  feasible: Feasible | None = None) -> RefineResult:
    """Refine grasps (B, S) on cached clouds with the evaluator (its weights are not changed).

    Cost: ``steps`` evaluator forward + backward passes and one forward pass (gradient), ``steps + 1`` forward
    passes (Metropolis).

    Args:
        evaluator: The evaluator (use eval mode).
        cloud: The evaluator's ``encode_cloud`` of the (centred) clouds.
        R: (B, S, 3, 3) rotations; t: (B, S, 3) centres, m.
        cfg: Method, steps and step sizes (``steps == 0`` or method "none": score only).
        generator: Random source of Metropolis proposals.
        feasible: Optional pose test (e.g. collision-free); refinement never turns a feasible grasp infeasible.
    """
    method = "none" if cfg.steps == 0 else cfg.method
    S = t.shape[1]
    if method != "none" and 0 < cfg.top_k < S:
        return _refine_top_k(evaluator, cloud, R, t, cfg, generator, feasible)
    history = []
    best_R = best_t = best = best_ok = None
    for cur_R, cur_t, logit, ok in REFINERS[method](evaluator, cloud, R, t, cfg, generator, feasible):
        history.append(logit)
        if best is None or not cfg.keep_best:
            best_R, best_t, best, best_ok = cur_R, cur_t, logit, ok
            continue
        better = ((logit > best) & (ok | ~best_ok)) | (ok & ~best_ok)  # a feasible pose beats an infeasible one
        best_R = torch.where(better[..., None, None], cur_R, best_R)
        best_t = torch.where(better[..., None], cur_t, best_t)
        best = torch.where(better, logit, best)
        best_ok = torch.where(better, ok, best_ok)
    assert best_R is not None and best_t is not None and best is not None
    return RefineResult(best_R, best_t, best, torch.stack(history))


def _refine_top_k(evaluator: Evaluator, cloud: EvaluatorCache, R: torch.Tensor, t: torch.Tensor,
                  cfg: RefineConfig, generator: torch.Generator | None, feasible: Feasible | None) -> RefineResult:
    """Refine the ``cfg.top_k`` best-scored grasps of each cloud; the others keep their pose and score."""
    logit = evaluator.logits(cloud, R, t)
    top = logit.topk(cfg.top_k, dim=1).indices  # (B, k)
    pick = lambda x: torch.gather(x, 1, top.reshape(*top.shape, *[1] * (x.dim() - 2)).expand(  # noqa: E731
        *top.shape, *x.shape[2:]))
    sub = refine_grasps(evaluator, cloud, pick(R), pick(t), replace(cfg, top_k=0), generator, feasible)
    R_out, t_out, logit_out = R.clone(), t.clone(), logit.clone()
    rows = torch.arange(R.shape[0]).unsqueeze(1)
    R_out[rows, top], t_out[rows, top], logit_out[rows, top] = sub.R, sub.t, sub.logit
    history = logit.unsqueeze(0).repeat(sub.history.shape[0], 1, 1)
    history[:, rows, top] = sub.history
    return RefineResult(R_out, t_out, logit_out, history)
