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

The planner uses :meth:`GraspSampler6DoF.plan` (the collision-aware order): decode ``num_decode`` latents (cheap),
drop the ones whose swept gripper collides with the table or the cloud at the opening the physics check executes
(:mod:`models.sixdof.collision`), score the others, refine only the ``refine_top_k`` best of them with a
step-rejecting collision test (refinement never adds a collision), check again, return best first. On several
object clouds it calls the batched halves, :meth:`GraspSampler6DoF.propose_many` and
:meth:`GraspSampler6DoF.finish_many`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from dataset_gen.gripper import GripperSpec
from models.sixdof.collision import CollisionCheckConfig, clear_of, collision_free, collision_tests
from models.sixdof.evaluator import Evaluator, cache_cat, cache_rows, load_evaluator
from models.sixdof.geometry import centre_cloud, resample_points
from models.sixdof.refine import RefineConfig, refine_grasps
from models.sixdof.vae import GraspVAE, load_vae, matrix_to_rot6d, rot6d_to_matrix

__all__ = ["CloudError", "SampledGrasps", "SampleDetail", "PlanConfig", "PlanResult", "Proposal", "Scene",
           "GraspSampler6DoF", "check_cloud", "as_rng"]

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


@dataclasses.dataclass(frozen=True)
class PlanConfig:
    """The 6-DoF planning order (:meth:`GraspSampler6DoF.plan`).

    Attributes:
        num_decode: Latents decoded and scored per plan (cheap: ~16 ms per 200 on 2 cores); more than the grasps
            returned, so that enough survive the collision test.
        refine_top_k: Collision-free grasps refined (the best-scored ones); the other collision-free grasps are
            returned unrefined behind them.
        refine_steps: Refinement steps of those (0: none).
        collision: Gripper collision test (opening, approach sweep, table clearance).
    """

    num_decode: int = 200
    refine_top_k: int = 10
    refine_steps: int = 10
    collision: CollisionCheckConfig = dataclasses.field(default_factory=CollisionCheckConfig)

    def __post_init__(self) -> None:
        if self.num_decode < 1 or self.refine_top_k < 0 or self.refine_steps < 0:
            raise ValueError(f"plan: num_decode >= 1, refine_top_k >= 0 and refine_steps >= 0 expected, got {self}")


@dataclasses.dataclass(frozen=True)
class Scene:
    """What a grasp must not hit, camera frame.

    Attributes:
        points: (P, 3) observed points, m (None: the object cloud handed to the sampler).
        plane_normal: (3,) unit normal of the table plane ``n . p + offset = 0``, towards the camera (None: no
            table).
        plane_offset: Its offset, m.
        depth: (H, W) depth image the points came from, m, with ``K`` (3, 3) its intrinsics: grasps whose boxes
            reach behind an observed surface are dropped too (``CollisionCheckConfig.shadow_margin``). None: no
            depth test.
        structure: (S, 3) observed points of container walls, the robot and specks, m, kept clear by
            ``CollisionCheckConfig.structure_margin`` more than ``points`` (None: none).
    """

    points: np.ndarray | None = None
    plane_normal: np.ndarray | None = None
    plane_offset: float = 0.0
    depth: np.ndarray | None = None
    K: np.ndarray | None = None
    structure: np.ndarray | None = None

    @classmethod
    def on_table(cls, points: np.ndarray, T_cam_obj: np.ndarray, T_table_obj: np.ndarray) -> Scene:
        """The cloud and the table plane (z = 0 of the resting pose ``T_table_obj``, (4, 4)) of an object at
        ``T_cam_obj`` (4, 4), camera frame."""
        T_cam_table = np.asarray(T_cam_obj, dtype=float) @ np.linalg.inv(T_table_obj)
        n = T_cam_table[:3, 2]
        return cls(points=points, plane_normal=n, plane_offset=-float(n @ T_cam_table[:3, 3]))


@dataclasses.dataclass
class Proposal:
    """What :meth:`GraspSampler6DoF.propose` found on one cloud: its clear grasps, best first, and what
    :meth:`GraspSampler6DoF.finish` needs to refine them.

    Attributes:
        T: (C, 4, 4) clear grasps, camera frame; ``width`` (C,) m; ``score`` (C,) evaluator P(success).
        R, t: (1, C, 3, 3) / (1, C, 3) the same poses in the evaluator's centred frame; ``mean`` (3,) its origin.
        cloud: The evaluator's cache of the cloud.
        clear: The collision test, ``(T (M, 4, 4), width (M,)) -> (M,) bool``.
        generator: torch generator of the refinement; ``refine_steps``: its steps.
        num_decoded: Latents decoded.
        view: (3, 3) rotation of the cloud the networks saw (camera frame -> their frame, about ``mean``:
            :func:`models.planning.geometry.view_rotation`), or None (the camera frame's axes).
        blocked: When no decoded grasp is clear: how many each collision test blocked
            (:func:`models.sixdof.collision.collision_tests`; a grasp may fail several); empty otherwise.
    """

    T: np.ndarray
    width: np.ndarray
    score: np.ndarray
    R: torch.Tensor
    t: torch.Tensor
    cloud: object
    mean: np.ndarray
    clear: Callable[[np.ndarray, np.ndarray], np.ndarray]
    generator: torch.Generator
    refine_steps: int
    num_decoded: int
    blocked: dict[str, int] = dataclasses.field(default_factory=dict)
    view: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class PlanResult:
    """Collision-free grasps of one plan, best first (camera frame), and what the order did.

    Attributes:
        T_cam_grasp: (N, 4, 4) poses; width: (N,) m; score: (N,) evaluator P(success); refined: (N,) bool.
        num_decoded: Latents decoded.
        num_clear_decoded: Decoded grasps that were collision-free.
        num_refined: Grasps refined.
        num_clear_refined: Refined grasps still collision-free (always ``num_refined``: the step test).
        score_before: (num_refined,) scores of the refined grasps before refinement.
    """

    T_cam_grasp: np.ndarray
    width: np.ndarray
    score: np.ndarray
    refined: np.ndarray
    num_decoded: int
    num_clear_decoded: int
    num_refined: int
    num_clear_refined: int
    score_before: np.ndarray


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

    def __init__(self, vae: GraspVAE, evaluator: Evaluator, *, vae_points: int = 1024,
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
        return cls.from_models(vae, vmeta, evaluator, emeta, refine)

    @classmethod
    def from_models(cls, vae: Any, vmeta: dict, evaluator: Any, emeta: dict,
                    refine: RefineConfig | None = None) -> GraspSampler6DoF:
        """Build from rebuilt models and their checkpoints' metadata (``models.loading.LoadedModel``: read once)."""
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
                        rng: np.random.Generator | int | None = None, refine_steps: int | None = None, *,
                        scene: Scene | None = None, collision: CollisionCheckConfig | None = None,
                        gripper: GripperSpec | None = None) -> SampleDetail:
        """Like :meth:`sample` (unsorted) but also returns the grasps before refinement and the score history.

        With ``collision`` the refinement rejects steps that make a clear grasp collide with ``scene`` (default:
        the cloud itself) at the executed opening (:func:`models.sixdof.collision.collision_free`).
        """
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
        w = np.clip(width[0].double().numpy(), self.min_width, self.max_width)
        feasible = None
        if collision is not None:
            if collision.opening == "width" and 0 < cfg.top_k < num_samples:
                raise ValueError("sample_detailed: collision.opening 'width' needs refine.top_k 0 (the widths of a "
                                 "refined subset are not known to the test); use plan() for top-k refinement")
            scene = scene or Scene()
            obstacles = pts if scene.points is None else np.asarray(scene.points, dtype=float).reshape(-1, 3)
            grip = gripper or self.evaluator.cfg.gripper

            def feasible(Rc: torch.Tensor, tc: torch.Tensor) -> torch.Tensor:
                Tc = _poses(Rc.reshape(-1, 3, 3), tc.reshape(-1, 3), mean_ev)
                wid = w if len(Tc) == len(w) else np.full(len(Tc), np.nan)  # a top-k subset: opening "max" only
                ok = collision_free(Tc, wid, grip, collision, points=obstacles, plane_normal=scene.plane_normal,
                                    plane_offset=scene.plane_offset, structure=scene.structure)
                return torch.from_numpy(ok).reshape(tc.shape[:-1])

        res = refine_grasps(self.evaluator, cloud, R, t, cfg, gen, feasible)
        history = torch.sigmoid(res.history[:, 0]).double().numpy()
        return SampleDetail(
            T_cam_grasp=_poses(res.R[0], res.t[0], mean_ev), width=w,
            score=torch.sigmoid(res.logit[0]).double().numpy(), T_initial=_poses(R[0], t[0], mean_ev),
            score_initial=history[0], history=history)

    @torch.no_grad()
    def plan(self, points: np.ndarray, cfg: PlanConfig | None = None, rng: np.random.Generator | int | None = None,
             *, scene: Scene | None = None, gripper: GripperSpec | None = None) -> PlanResult:
        """Collision-aware sampling: decode, drop colliding grasps, refine the best clear ones, check again.

        Args:
            points: (P, 3) object points, camera frame, m.
            cfg: Counts and collision test (default :class:`PlanConfig`).
            rng: numpy Generator or seed.
            scene: Points and table plane the gripper must clear (default: the object cloud, no table).
            gripper: Gripper whose boxes are checked (default: the evaluator's).

        Raises:
            CloudError: A bad cloud (see :func:`check_cloud`).
        """
        cfg = cfg or PlanConfig()
        return self.finish(self.propose(points, cfg, rng, scene=scene, gripper=gripper), cfg.refine_top_k)

    @torch.no_grad()
    def propose(self, points: np.ndarray, cfg: PlanConfig | None = None, rng: np.random.Generator | int | None = None,
                *, scene: Scene | None = None, gripper: GripperSpec | None = None,
                view: np.ndarray | None = None) -> Proposal:
        """The first half of :meth:`plan`: decode ``cfg.num_decode`` latents, find the clear ones, score those
        (``view``: as :meth:`propose_many`'s ``views``).

        :meth:`finish` refines the best clear ones. A caller planning on several objects proposes on each
        (:meth:`propose_many`), then spends one refinement budget on the best grasps of all of them
        (:meth:`finish_many`; ``models.planning.planner``).
        """
        return self.propose_many([points], [cfg or PlanConfig()], [rng], [scene], gripper=gripper, views=[view])[0]

    @torch.no_grad()
    def propose_many(self, clouds: Sequence[np.ndarray], cfgs: Sequence[PlanConfig],
                     rngs: Sequence[np.random.Generator | int | None], scenes: Sequence[Scene | None], *,
                     gripper: GripperSpec | None = None,
                     views: Sequence[np.ndarray | None] | None = None) -> list[Proposal]:
        """:meth:`propose` on several clouds with one call of each network.

        The clouds' VAE and evaluator encodings run as one batch and their decoded grasps are scored as one flat
        batch, each grasp on its own cloud (:func:`models.sixdof.evaluator.cache_rows`). Each cloud keeps its own
        random draws (``rngs[i]``), so proposal ``i`` is :meth:`propose` on cloud ``i`` alone, up to float rounding.

        Args:
            clouds: (P_i, 3) object points per cloud, camera frame, m.
            cfgs: Each cloud's counts and collision test; ``rngs``: its numpy Generator or seed; ``scenes``: what its
                grasps must clear (None: its own cloud, no table).
            gripper: Gripper whose boxes are checked (default: the evaluator's).
            views: Per cloud, a (3, 3) rotation the networks see it under (camera frame -> their frame, about the
                cloud's centroid; :func:`models.planning.geometry.view_rotation`) or None; the grasps come back
                in the camera frame, and the collision tests run there.
        """
        n = len(clouds)
        if n == 0 or not len(cfgs) == len(rngs) == len(scenes) == n:
            raise ValueError(f"propose_many: one cfg, rng and scene per cloud expected, got {n} clouds, "
                             f"{len(cfgs)} cfgs, {len(rngs)} rngs, {len(scenes)} scenes")
        gripper = gripper or self.evaluator.cfg.gripper
        pts = [check_cloud(p, self.min_points) for p in clouds]
        views = list(views) if views is not None else [None] * n
        if len(views) != n:
            raise ValueError(f"propose_many: one view per cloud expected, got {len(views)} for {n} clouds")
        gens, x_vae, mean_vae, z = [], [], [], []
        counts = [int(c.num_decode) for c in cfgs]
        rngs = [as_rng(r) for r in rngs]
        for p, r, c, v in zip(pts, rngs, counts, views):  # per cloud, in the order of a single proposal
            gens.append(torch.Generator().manual_seed(int(r.integers(2**62))))
            x, m = self._centred(p, self.vae_points, r)
            x_vae.append(_rotated(x, v))
            mean_vae.append(m)
            z.append(self.vae.sample_prior(1, c, gens[-1]))
        if self.evaluator_points == self.vae_points:
            x_ev, mean_ev = x_vae, mean_vae
        else:
            x_ev, mean_ev = map(list, zip(*[self._centred(p, self.evaluator_points, r) for p, r in zip(pts, rngs)]))
            x_ev = [_rotated(x, v) for x, v in zip(x_ev, views)]
        z_all = torch.zeros((n, max(counts), z[0].shape[-1]), dtype=z[0].dtype)
        for i, zi in enumerate(z):
            z_all[i, : counts[i]] = zi[0]
        R, t, width = self.vae.decode(self.vae.prepare_decoder(torch.cat(x_vae)), z_all)
        shift = [a - b if v is None else v @ (a - b) for a, b, v in zip(mean_vae, mean_ev, views)]  # network frame
        t = t + torch.from_numpy(np.stack(shift).astype(np.float32))[:, None]
        tests, widths, poses, clear, blocked = [], [], [], [], []  # the collision test first: only clear ones scored
        for i, c in enumerate(counts):
            tests.append(self._clear_test(pts[i], scenes[i] or Scene(), cfgs[i].collision, gripper))
            widths.append(np.clip(width[i, :c].double().numpy(), self.min_width, self.max_width))
            poses.append(_poses(R[i, :c], t[i, :c], mean_ev[i], views[i]))
            verdicts = collision_tests(poses[-1], widths[-1], gripper, cfgs[i].collision,
                                       **self._scene_args(pts[i], scenes[i] or Scene()))
            clear.append(torch.from_numpy(np.flatnonzero(clear_of(verdicts, c))))
            blocked.append({} if len(clear[-1]) else {k: int(v.sum()) for k, v in verdicts.items()})  # none: why
        encoded = self.evaluator.encode_cloud(torch.cat(x_ev))
        caches = [encoded] if n == 1 else [cache_rows(encoded, torch.tensor([i])) for i in range(n)]
        logits = self._logits(caches, [R[i, sel] for i, sel in enumerate(clear)],
                              [t[i, sel] for i, sel in enumerate(clear)])
        out = []
        for i, (sel, lg) in enumerate(zip(clear, logits)):
            order = torch.from_numpy(np.argsort(-lg.numpy(), kind="stable"))
            sel, lg = sel[order].numpy(), lg[order]
            out.append(Proposal(T=poses[i][sel], width=widths[i][sel], score=torch.sigmoid(lg).double().numpy(),
                                R=R[i:i + 1, sel], t=t[i:i + 1, sel], cloud=caches[i], mean=mean_ev[i],
                                clear=tests[i], generator=gens[i], refine_steps=int(cfgs[i].refine_steps),
                                num_decoded=counts[i], blocked=blocked[i], view=views[i]))
        return out

    @staticmethod
    def _scene_args(pts: np.ndarray, scene: Scene) -> dict[str, Any]:
        """The keyword arguments of :func:`collision_free` for grasps on cloud ``pts`` in ``scene``."""
        obstacles = pts if scene.points is None else np.asarray(scene.points, dtype=float).reshape(-1, 3)
        return {"points": obstacles, "plane_normal": scene.plane_normal, "plane_offset": scene.plane_offset,
                "depth": scene.depth, "K": scene.K, "structure": scene.structure}

    @classmethod
    def _clear_test(cls, pts: np.ndarray, scene: Scene, collision: CollisionCheckConfig, gripper: GripperSpec
                    ) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        args = cls._scene_args(pts, scene)

        def clear(T: np.ndarray, wid: np.ndarray) -> np.ndarray:
            return collision_free(T, wid, gripper, collision, **args)
        return clear

    def _logits(self, caches: list, R: list[torch.Tensor], t: list[torch.Tensor]) -> list[torch.Tensor]:
        """Logits (S_i,) of grasps R[i] (S_i, 3, 3), t[i] (S_i, 3) on cloud ``caches[i]``: one evaluator call
        (one cloud: the usual (1, S) batch; several: a flat (sum S_i, 1) batch of each grasp's own cloud)."""
        if sum(len(ti) for ti in t) == 0:
            return [torch.zeros(0) for _ in t]
        if len(caches) == 1:
            return [self.evaluator.logits(caches[0], R[0][None], t[0][None])[0]]
        flat = _flat_cache(caches, [len(ti) for ti in t])
        logit = self.evaluator.logits(flat, torch.cat(R)[:, None], torch.cat(t)[:, None])[:, 0]
        return list(logit.split([len(ti) for ti in t]))

    @torch.no_grad()
    def finish(self, prop: Proposal, refine_top_k: int) -> PlanResult:
        """The second half of :meth:`plan`: refine the ``refine_top_k`` best clear proposals (never into a
        collision), check them again and return every clear grasp, best first."""
        return self.finish_many([prop], [refine_top_k])[0]

    @torch.no_grad()
    def finish_many(self, props: Sequence[Proposal], refine_top_k: Sequence[int]) -> list[PlanResult]:
        """:meth:`finish` on several proposals, their refinements run as one flat batch (each grasp on its own
        cloud; a Metropolis refinement then draws from the first proposal's generator)."""
        if len(props) != len(refine_top_k):
            raise ValueError(f"finish_many: one refine_top_k per proposal expected, got {len(props)} proposals and "
                             f"{len(refine_top_k)} counts")
        n_top = [min(max(int(k), 0), len(p.T)) for p, k in zip(props, refine_top_k)]
        groups: dict[int, list[int]] = {}  # refinement steps -> proposals refined with them
        for i, p in enumerate(props):
            if n_top[i] and p.refine_steps > 0:
                groups.setdefault(p.refine_steps, []).append(i)
        refined: dict[int, tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = {}
        for steps, idx in groups.items():
            refined.update(zip(idx, self._refine([props[i] for i in idx], [n_top[i] for i in idx], steps)))
        out = []
        for i, (prop, k) in enumerate(zip(props, n_top)):
            T_out, s_out, w = prop.T.copy(), prop.score.copy(), prop.width
            before = s_out[:k].copy()
            n_clear_ref = k
            if i in refined:
                R, t, logit = refined[i]
                T_ref = _poses(R, t, prop.mean, prop.view)
                ok_ref = prop.clear(T_ref, w[:k])
                n_clear_ref = int(ok_ref.sum())
                T_out[:k] = np.where(ok_ref[:, None, None], T_ref, T_out[:k])
                s_out[:k] = np.where(ok_ref, torch.sigmoid(logit).double().numpy(), before)
            flags = np.zeros(len(T_out), dtype=bool)
            flags[:k] = prop.refine_steps > 0
            order = np.argsort(-s_out, kind="stable")
            out.append(PlanResult(T_cam_grasp=T_out[order], width=w[order], score=s_out[order], refined=flags[order],
                                  num_decoded=prop.num_decoded, num_clear_decoded=len(prop.T), num_refined=k,
                                  num_clear_refined=n_clear_ref, score_before=before))
        return out

    def _refine(self, props: list[Proposal], ks: list[int], steps: int
                ) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
        """Refine the first ``ks[i]`` grasps of each proposal with a step-rejecting collision test: per proposal
        the refined rotations (k, 3, 3), centres (k, 3) (centred frame) and logits (k,)."""
        rcfg = dataclasses.replace(self.refine, steps=steps, top_k=0)
        bounds = np.cumsum([0, *ks])
        if len(props) == 1:  # the usual (1, k) batch
            cloud, R, t = props[0].cloud, props[0].R[:, : ks[0]], props[0].t[:, : ks[0]]
        else:  # a flat (sum k, 1) batch, each grasp on its own cloud's row
            cloud = _flat_cache([p.cloud for p in props], ks)
            R = torch.cat([p.R[0, :k] for p, k in zip(props, ks)])[:, None]
            t = torch.cat([p.t[0, :k] for p, k in zip(props, ks)])[:, None]

        def feasible(Rc: torch.Tensor, tc: torch.Tensor) -> torch.Tensor:
            Rf, tf = Rc.reshape(-1, 3, 3), tc.reshape(-1, 3)
            ok = np.concatenate([p.clear(_poses(Rf[a:b], tf[a:b], p.mean, p.view), p.width[: b - a])
                                 for p, a, b in zip(props, bounds[:-1], bounds[1:])])
            return torch.from_numpy(ok).reshape(tc.shape[:-1])

        res = refine_grasps(self.evaluator, cloud, R, t, rcfg, props[0].generator, feasible)
        Rr, tr, lr = res.R.reshape(-1, 3, 3), res.t.reshape(-1, 3), res.logit.reshape(-1)
        return [(Rr[a:b], tr[a:b], lr[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]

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


def _flat_cache(caches: list, counts: list[int]) -> object:
    """One-cloud caches, cloud ``i`` repeated ``counts[i]`` times: row ``j`` of a flat (sum counts, 1) grasp batch is
    the cloud of grasp ``j``."""
    return cache_cat([cache_rows(c, torch.zeros(k, dtype=torch.long)) for c, k in zip(caches, counts)])


def _poses(R: torch.Tensor, t: torch.Tensor, mean: np.ndarray, view: np.ndarray | None = None) -> np.ndarray:
    """(N, 4, 4) float64 camera-frame poses from centred-frame rotations (re-orthonormalised) and centres; with a
    ``view`` (3, 3) the centred frame is the camera's rotated by it (``x_net = view x_cam``), and is rotated back."""
    T = np.tile(np.eye(4), (len(t), 1, 1))
    rot, centre = rot6d_to_matrix(matrix_to_rot6d(R.double())).numpy(), t.double().numpy()
    if view is not None:
        rot, centre = np.asarray(view).T @ rot, centre @ np.asarray(view)
    T[:, :3, :3] = rot
    T[:, :3, 3] = centre + mean
    return T


def _rotated(x: torch.Tensor, view: np.ndarray | None) -> torch.Tensor:
    """A centred cloud (1, P, 3) as the networks see it under ``view`` (``x_net = view x_cam``; None: as is)."""
    return x if view is None else x @ torch.from_numpy(np.asarray(view, dtype=np.float32).T)
