"""Grasp planning on one depth image: ``GraspPlanner.from_checkpoint(ckpt).plan(depth, K) -> PlanarGrasps``.

Modes (picked by the checkpoint's kind):

``planar`` (a ``gqcnn`` checkpoint; Dex-Net 2.0/2.1 policy)
    segment the object (a given mask, or the pixels above a RANSAC table plane) -> antipodal pairs on its depth
    edges (:mod:`models.planning.image_sampler`) -> crops by the dataset's own
    :func:`dataset_gen.observe.views.crop_grasps`
    -> GQ-CNN P(success) -> cross-entropy refinement (:mod:`models.planning.cem`) over (u, v, angle, depth) -> top-k
    (non-maximum suppressed) with poses from :func:`dataset_gen.observe.views.planar_grasp_pose`.
``6dof`` (a ``vae`` + an ``evaluator`` checkpoint; 6-DoF GraspNet policy)
    segment -> back-project (:func:`depth_to_points`) -> farthest point sampling to the model's cloud size (per
    segmented object when there are several: ``per_object_6dof``) -> ``num_samples_6dof`` VAE samples scored by the
    evaluator -> those whose swept gripper boxes (at the opening the physics check executes) hit the table plane,
    the cloud or the space behind the observed depth dropped (``GraspSampler6DoF.propose``) -> the clear top
    ``refine_top_k_6dof`` of all objects refined without entering a collision -> checked again (``finish``) ->
    top-k; (u, v, depth) by projecting the grasp centre, angle = the closing axis projected into the image.
``random`` (no checkpoint; the benchmark's baseline)
    a uniformly random antipodal image candidate (quality NaN).

Without a mask, ROI or workspace, "segment" is the scene model (:mod:`models.planning.scene_model`: the support
with a gravity prior, bin / tray walls and the robot excluded from the targets but kept as obstacles, holes not free
for the planar fingers). ``GraspPlanner.plan_cloud(points_cam)`` plans the 6-DoF mode on a camera-frame point cloud
with the same scene model.

``GraspPlanner.pretrained(mode)`` builds a mode on the shipped models of ``pretrained/`` (:mod:`models.pretrained`).

Every bad input raises :class:`PlanningError` (a ``ValueError``): see :func:`check_inputs` for the contract.
Frames and units: DESIGN.md (camera OpenCV, metres, radians; ``pose`` = ``T_cam_grasp``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from dataset_gen.camera import IntrinsicsError, check_intrinsics
from dataset_gen.gripper import GripperSpec
from dataset_gen.observe.views import (
    PlanarGrasps,
    crop_grasps,
    inpaint_depth,
    planar_grasp_pose,
)
from models.checkpoint import CheckpointError, read_checkpoint
from models.loading import load_model, model_from_checkpoint, settle_gripper
from models.planning.cem import cem_maximize
from models.planning.geometry import boxes_clear_of_plane, boxes_clear_of_points, project_poses, select_top_k
from models.planning.image_sampler import (
    Plane,
    fingertip_depth_cap,
    jaw_check,
    obstacle_image,
    sample_image_antipodal_grasps,
    wrap_angle,
)
from models.planning.plan6dof import plan_6dof
from models.planning.planner_config import PlannerConfig
from models.planning.scene_model import SceneModel, build_scene_model, cloud_image, fit_support_plane
from models.planning.segmentation import roi_mask, segment_objects, split_components
from models.planning.types import PlanningError, PlanningMode, check_inputs
from models.pretrained import require_pretrained
from models.sixdof.sampler import GraspSampler6DoF

__all__ = [
    "PlannerConfig",
    "CropSpec",
    "GraspPlanner",
    "PlanningError",
    "PlanarGrasps",
    "PlanarScorer",
    "CloudGraspSampler",
    "check_inputs",
    "select_top_k",
    "project_poses",
    "boxes_clear_of_plane",
    "boxes_clear_of_points",
    "gqcnn_scorer",
]


class PlanarScorer(Protocol):
    """Scores planar grasps from their crops: (N, H, W) float32 depth m + (N,) grasp depths m -> (N,) P(success)."""

    def __call__(self, crops: np.ndarray, depths: np.ndarray) -> np.ndarray: ...


class CloudGraspSampler(Protocol):
    """6-DoF sampler + evaluator (``models.sixdof.sampler.GraspSampler6DoF``): camera-frame points (P, 3) ->
    (T_cam_grasp (N, 4, 4), width (N,), score (N,)); ``rng`` a seed; a bad cloud raises a ValueError. A sampler
    that also has ``propose`` / ``finish`` (as GraspSampler6DoF does, with the batched ``propose_many`` /
    ``finish_many``) is used through them: the collision-aware order."""

    def sample(self, points: np.ndarray, num_samples: int = ..., rng: int | None = ...,
               refine_steps: int | None = ...) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


def _planar_features(g: PlanarGrasps) -> np.ndarray:
    """(N, 5) CEM features (u, v, cos 2a, sin 2a, depth): the angle doubled so a pi flip is the same grasp."""
    return np.stack([g.u, g.v, np.cos(2 * g.angle), np.sin(2 * g.angle), g.depth], axis=1)


def _planar_from_features(x: np.ndarray) -> PlanarGrasps:
    angle = wrap_angle(0.5 * np.arctan2(x[:, 3], x[:, 2]))
    return PlanarGrasps(u=x[:, 0].copy(), v=x[:, 1].copy(), angle=angle, depth=x[:, 4].copy(),
                       width=np.full(len(x), np.nan))


# ---------------------------------------------------------------------------------------------
# The planner
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CropSpec:
    """How the scorer's crops are cut (a checkpoint's ``inputs``; defaults only for directly built planners).

    Attributes:
        crop_size: Crop window in source pixels (Dex-Net 2.0: 96).
        out_size: Output crop side, px (the GQ-CNN's ``im_size``).
        inpaint: Inpaint missing depth before cropping.
    """

    crop_size: int = 96
    out_size: int = 32
    inpaint: bool = False


class GraspPlanner:
    """Plans grasps on depth images in one of three modes (see the module docstring).

    Build it with :meth:`from_checkpoint`, :meth:`pretrained` (the shipped models) or :meth:`random`; the
    constructor takes the parts directly (tests, custom scorers).

    Args:
        mode: "planar", "6dof" or "random".
        gripper: The gripper the grasps are for.
        config: Planner settings.
        scorer: Planar mode: crops + depths -> P(success).
        crop: Planar mode: crop window / output size / inpainting the scorer was trained with.
        cloud_sampler: 6-DoF mode: sampler + evaluator.
        cloud_points: 6-DoF mode: points per cloud the models expect.
    """

    def __init__(self, mode: PlanningMode, *, gripper: GripperSpec | None = None, config: PlannerConfig | None = None,
                 scorer: PlanarScorer | None = None, crop: CropSpec | None = None,
                 cloud_sampler: CloudGraspSampler | None = None, cloud_points: int = 1024) -> None:
        if mode not in self._MODES:
            raise PlanningError(f"mode: expected one of {sorted(self._MODES)}, got {mode!r}")
        if mode == "planar" and scorer is None:
            raise PlanningError("planar mode needs a scorer (a GQ-CNN)")
        if mode == "6dof" and cloud_sampler is None:
            raise PlanningError("6dof mode needs a cloud sampler (VAE + evaluator)")
        self.mode: PlanningMode = mode
        self.gripper = gripper or GripperSpec()
        self.config = config or PlannerConfig()
        self.scorer = scorer
        self.crop = crop or CropSpec()
        self.cloud_sampler = cloud_sampler
        self.cloud_points = int(self.config.cloud_points or cloud_points)

    # ----------------------------------------------------------------- construction
    @classmethod
    def random(cls, gripper: GripperSpec | None = None, config: PlannerConfig | None = None) -> GraspPlanner:
        """The random antipodal baseline (no model)."""
        return cls("random", gripper=gripper, config=config)

    @classmethod
    def from_checkpoint(cls, checkpoint: str | Path, evaluator_checkpoint: str | Path | None = None, *,
                        config: PlannerConfig | None = None, gripper: GripperSpec | None = None,
                        on_kind: Callable[[str], None] | None = None) -> GraspPlanner:
        """A planner from checkpoint file(s), each read once (:func:`models.loading.load_model`); the first
        checkpoint's kind picks the mode.

        Args:
            checkpoint: A ``gqcnn`` checkpoint (planar mode), or a ``vae`` / ``evaluator`` checkpoint (6-DoF mode).
            evaluator_checkpoint: 6-DoF mode: the other of the two (VAE and evaluator, either order).
            config: Planner settings.
            gripper: Gripper (default: the one recorded in the checkpoint(s), which must agree).
            on_kind: Called with the first checkpoint's kind as soon as it is read, before anything is rebuilt (a
                command line checks its ``--mode`` there; what it raises passes through).

        Raises:
            PlanningError: Missing, corrupt, unsafe, incomplete (written before ``graspq-checkpoint/2``: retrain)
                or wrong-kind checkpoint (wraps ``CheckpointError``), or a 6-DoF checkpoint without its partner.
        """
        try:  # read each file once; the usage checks come before the rebuild's
            first = read_checkpoint(checkpoint, ("gqcnn", "vae", "evaluator"))
            kind = first["graspq"]["kind"]
            if on_kind is not None:
                on_kind(kind)
            if kind == "gqcnn" and evaluator_checkpoint is not None:
                raise PlanningError(f"{evaluator_checkpoint}: a gqcnn checkpoint plans alone; drop the "
                                    f"evaluator checkpoint")
            if kind != "gqcnn" and evaluator_checkpoint is None:
                raise PlanningError(f"{checkpoint}: a {kind!r} checkpoint needs its partner for 6-DoF planning "
                                    f"(both a vae and an evaluator checkpoint; --evaluator-checkpoint on the CLI)")
            read = [(first, checkpoint)]
            if evaluator_checkpoint is not None:
                other = read_checkpoint(evaluator_checkpoint, ("vae", "evaluator"))
                if other["graspq"]["kind"] == kind:
                    raise PlanningError(f"{checkpoint}, {evaluator_checkpoint}: both are {kind!r} checkpoints; 6-DoF "
                                        f"planning needs one vae and one evaluator")
                read.append((other, evaluator_checkpoint))
            models = [model_from_checkpoint(ckpt, path) for ckpt, path in read]
        except CheckpointError as exc:
            raise PlanningError(str(exc)) from None
        return cls.from_loaded(models, config=config, gripper=gripper)

    @classmethod
    def from_loaded(cls, models: Sequence[Any], *, config: PlannerConfig | None = None,
                    gripper: GripperSpec | None = None) -> GraspPlanner:
        """A planner from :class:`models.loading.LoadedModel` s: one ``gqcnn`` (planar), or one ``vae`` and one
        ``evaluator`` in either order (6-DoF). The gripper is settled once (``gripper``, else the checkpoints',
        which must agree: :func:`models.loading.settle_gripper`).

        Raises:
            PlanningError: Another combination of kinds, checkpoints trained for different grippers, or a GQ-CNN whose
                inputs metadata disagrees with its model.
        """
        config = config or PlannerConfig()
        kinds = sorted(m.kind for m in models)
        if kinds not in (["gqcnn"], ["evaluator", "vae"]):  # usage errors before the gripper's
            cls._refuse_kinds(models, kinds)
        try:
            grip = settle_gripper(models, gripper)
        except CheckpointError as exc:
            raise PlanningError(str(exc)) from None
        if kinds == ["gqcnn"]:
            return cls._planar(models[0], config, grip)
        if kinds == ["evaluator", "vae"]:
            by_kind = {m.kind: m for m in models}
            return cls._6dof(by_kind["vae"], by_kind["evaluator"], config, grip)
        cls._refuse_kinds(models, kinds)

    @staticmethod
    def _refuse_kinds(models: Sequence[Any], kinds: list[str]) -> None:
        """Raise the usage error of a combination of checkpoint kinds that plans nothing."""
        if "gqcnn" in kinds:
            raise PlanningError(f"{[str(m.path) for m in models if m.kind != 'gqcnn']}: a gqcnn checkpoint plans "
                                f"alone; drop the evaluator checkpoint")
        if len(models) == 2 and kinds[0] == kinds[1]:
            raise PlanningError(f"{models[0].path}, {models[1].path}: both are {kinds[0]!r} checkpoints; 6-DoF "
                                f"planning needs one vae and one evaluator")
        raise PlanningError(f"checkpoints of kinds {kinds}: expected one gqcnn, or one vae and one evaluator")

    @classmethod
    def pretrained(cls, mode: PlanningMode = "planar", *, config: PlannerConfig | None = None,
                   gripper: GripperSpec | None = None, root: str | Path | None = None) -> GraspPlanner:
        """A planner on the shipped pretrained models (:mod:`models.pretrained`: ``pretrained/``,
        ``$GRASPQ_PRETRAINED_DIR`` or ``root``), built as :meth:`from_checkpoint` builds it from the same files.

        Args:
            mode: "planar" (``gqcnn.ckpt``), "6dof" (``vae.ckpt`` + ``evaluator.ckpt``) or "random" (no file).
            config: Planner settings.
            gripper: Gripper (default: the one recorded in the checkpoint).
            root: Folder of the pretrained files (default: :func:`models.pretrained.pretrained_dir`).

        Raises:
            PlanningError: Unknown mode; a missing file (``models.pretrained.PretrainedError``: "run `make
                pretrained` or pass --checkpoint"); a file of another kind, corrupt, unsafe or incomplete.
        """
        if mode == "random":
            return cls.random(gripper, config)
        if mode not in ("planar", "6dof"):
            raise PlanningError(f"mode: expected one of {sorted(cls._MODES)}, got {mode!r}")
        try:
            if mode == "planar":
                models = [load_model(require_pretrained("gqcnn", root), ("gqcnn",))]
            else:
                models = [load_model(require_pretrained("vae", root), ("vae",)),
                          load_model(require_pretrained("evaluator", root), ("evaluator",))]
        except CheckpointError as exc:
            raise PlanningError(str(exc)) from None
        return cls.from_loaded(models, config=config, gripper=gripper)

    @classmethod
    def _planar(cls, model: Any, config: PlannerConfig, gripper: GripperSpec) -> GraspPlanner:
        inputs, net = model.inputs, model.module
        if int(inputs["out_size"]) != int(net.cfg.im_size):
            raise PlanningError(f"{model.path}: inputs.out_size {inputs['out_size']} differs from the model's im_size "
                                f"{net.cfg.im_size}")
        crop = CropSpec(crop_size=int(config.crop_size or inputs["crop_size"]), out_size=int(inputs["out_size"]),
                         inpaint=bool(inputs["inpaint"] if config.inpaint is None else config.inpaint))
        scorer = gqcnn_scorer(net, batch_size=config.score_batch, jit=config.jit)
        return cls("planar", gripper=gripper, config=config, scorer=scorer, crop=crop)

    @classmethod
    def _6dof(cls, vae: Any, evaluator: Any, config: PlannerConfig, gripper: GripperSpec) -> GraspPlanner:
        sampler = GraspSampler6DoF.from_models(vae.module, vae.meta, evaluator.module, evaluator.meta)
        return cls("6dof", gripper=gripper, config=config, cloud_sampler=sampler,
                   cloud_points=int(vae.inputs["num_points"]))

    # ----------------------------------------------------------------- planning
    def plan(self, depth: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None, top_k: int | None = None,
             *, rng: np.random.Generator | None = None, image_size: tuple[int, int] | None = None,
             roi: tuple[int, int, int, int] | np.ndarray | None = None,
             target: tuple[float, float] | None = None) -> PlanarGrasps:
        """Ranked grasps on one depth image, over every object in view (or the one at ``target``).

        Objects are the connected components above the RANSAC table plane (or of ``mask``), size-filtered, inside
        the ROI and ``config.workspace``; segmented components touching the image border are dropped
        (``config.segmentation.drop_border``). Fingers are checked against every depth pixel, so a grasp whose
        finger would land on a neighbour is rejected.

        Args:
            depth: (H, W) or (H, W, 1) float depth, metres along camera z (0 or NaN = no reading).
            K: (3, 3) intrinsics, px.
            mask: Optional (H, W) object mask (non-zero = object; several blobs = several objects); default:
                segment against the table plane.
            top_k: How many grasps (default ``config.top_k``); fewer come back when fewer distinct ones exist.
            rng: Random generator (default: a fresh one seeded with ``config.seed``, so plans are repeatable).
            image_size: The (height, width) the intrinsics were calibrated for, when known: must match ``depth``.
            roi: Region of interest: pixels ``(x0, y0, x1, y1)`` (x1, y1 exclusive) or an (H, W) bool mask
                (default ``config.roi``); only objects' pixels inside it are grasped.
            target: Pixel (u, v): plan only on the object under it (or the nearest one).

        Returns:
            PlanarGrasps with ``quality``, ``pose`` and ``mode`` set, best first.

        Raises:
            PlanningError: Bad input (see :func:`check_inputs`) or no graspable object in the scene.
        """
        k = self.config.top_k if top_k is None else top_k
        d, Km, m = check_inputs(depth, K, mask, k, max_depth=self.config.max_depth, image_size=image_size)
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise PlanningError(f"rng: expected a numpy.random.Generator (numpy.random.default_rng(seed)) or None, "
                                f"got {type(rng).__name__}")
        rng = rng if rng is not None else np.random.default_rng(self.config.seed)
        region = roi_mask(self.config.roi if roi is None else roi, d.shape)
        seg = segment_objects(d, Km, rng, mask=m, roi=region, workspace=self.config.workspace,
                              cfg=self.config.segmentation, scene=self.config.scene)
        if len(seg) == 0 and seg.scene is not None:
            sc = seg.scene
            what = "no support plane found within scene.max_tilt_deg of scene.up" if sc.support is None else \
                f"the support, {sc.containers} container(s) and {sc.dropped_border} border / robot component(s) " \
                f"excluded"
            raise PlanningError(f"no graspable object: nothing rises above the table plane ({what}; height threshold "
                                f"{self.config.segmentation.height_threshold} m, at least "
                                f"{self.config.segmentation.min_object_pixels} px); pass a mask, --roi or --workspace")
        if len(seg) == 0:
            why = f"; {seg.dropped_border} touching the image border dropped" if seg.dropped_border else ""
            raise PlanningError("no graspable object: nothing rises above the table plane inside the ROI / workspace "
                                f"(height threshold {self.config.segmentation.height_threshold} m, at least "
                                f"{self.config.segmentation.min_object_pixels} px{why}); pass a mask")
        if target is None:
            obj = seg.mask
        else:
            try:
                tu, tv = (float(c) for c in target)
            except (TypeError, ValueError):
                raise PlanningError(f"target: expected a pixel (u, v), got {target!r}") from None
            if not (np.isfinite(tu) and np.isfinite(tv)):
                raise PlanningError(f"target: expected finite pixel coordinates, got {target!r}")
            h, w = d.shape[:2]
            if not (0 <= tu < w and 0 <= tv < h):
                raise PlanningError(f"target: pixel ({tu:g}, {tv:g}) lies outside the {w} x {h} image")
            obj = seg.object_mask(seg.object_at(tu, tv))
        return self._MODES[self.mode](self, d, Km, obj, seg.plane, int(k), rng, seg.scene)

    def plan_cloud(self, points_cam: np.ndarray, *, top_k: int | None = None, rng: np.random.Generator | None = None,
                   K: np.ndarray | None = None, image_size: tuple[int, int] | None = None) -> PlanarGrasps:
        """Ranked 6-DoF grasps on a point cloud in the camera frame, with the same scene model as :meth:`plan`.

        The support plane is fitted on the points (gravity prior, ``config.scene``; or ``config.scene.table``); the
        cloud is z-buffered into a depth image (:func:`models.planning.scene_model.cloud_image`: the camera ``K``
        when given, else a virtual pinhole) on which the scene model finds the objects, containers and robot, and
        the 6-DoF policy plans as on a depth image.

        Args:
            points_cam: (N, 3) float points, camera frame (OpenCV: z forward), m; rows with NaN / inf or all zeros
                (no reading) are dropped.
            top_k: How many grasps (default ``config.top_k``).
            rng: Random generator (default: seeded with ``config.seed``).
            K: (3, 3) intrinsics of the camera the cloud came from (optional): ``u, v`` are then its pixels.
            image_size: (H, W) of that camera (optional, with ``K``).

        Returns:
            PlanarGrasps as :meth:`plan` returns them (``pose`` = ``T_cam_grasp``, best first); ``u, v, angle`` refer
            to ``K``, or to the virtual camera without it.

        Raises:
            PlanningError: Not the 6-DoF mode, not an (N, 3) float array, points at or behind the camera, fewer
                than ``min_cloud_points`` points, or no graspable object.
        """
        if self.mode != "6dof":
            raise PlanningError(f"plan_cloud: the {self.mode!r} policy plans on depth images; a point cloud needs the "
                                f"6-DoF policy (a vae + an evaluator checkpoint)")
        k = self.config.top_k if top_k is None else top_k
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise PlanningError(f"top_k: expected an integer >= 1, got {k!r}")
        if not isinstance(points_cam, np.ndarray) or points_cam.ndim != 2 or points_cam.shape[1] != 3 \
                or not np.issubdtype(points_cam.dtype, np.number):
            what = points_cam.shape if isinstance(points_cam, np.ndarray) else type(points_cam).__name__
            raise PlanningError(f"points_cam: expected an (N, 3) array of camera-frame points in metres, got {what}")
        p = points_cam.astype(float)
        p = p[np.all(np.isfinite(p), axis=1) & np.any(p != 0, axis=1)]
        if (p[:, 2] <= 0).any():
            raise PlanningError(f"points_cam: {int((p[:, 2] <= 0).sum())} points lie at or behind the camera (z <= 0);"
                                f" expected points in the camera frame (OpenCV: z forward)")
        if float(p[:, 2].max(initial=0.0)) > self.config.max_depth:
            raise PlanningError(f"points_cam: points up to {float(p[:, 2].max()):.4g} m away exceed "
                                f"{self.config.max_depth} m; expected metres (millimetres? divide by 1000)")
        if len(p) < self.config.min_cloud_points:
            raise PlanningError(f"points_cam: only {len(p)} valid points (need {self.config.min_cloud_points})")
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise PlanningError(f"rng: expected a numpy.random.Generator (numpy.random.default_rng(seed)) or None, "
                                f"got {type(rng).__name__}")
        rng = rng if rng is not None else np.random.default_rng(self.config.seed)
        scfg, seg = self.config.scene, self.config.segmentation
        if K is not None:
            try:
                K = check_intrinsics(K, image_size=image_size)
            except IntrinsicsError as exc:
                raise PlanningError(str(exc)) from None
        plane = scfg.table_plane()
        if plane is None:
            sub = p[rng.integers(0, len(p), size=min(seg.plane_points, len(p)))]
            plane = fit_support_plane(sub, rng, seg, scfg)
        depth, Kc = cloud_image(p, K, image_size, rng=rng)
        model = build_scene_model(depth, Kc, rng, scfg, seg, support=plane)
        if len(model.areas) == 0:
            why = "no support plane found in the cloud" if plane is None else "nothing stands on the support plane"
            raise PlanningError(f"no graspable object: {why} (height threshold {seg.height_threshold} m, at least "
                                f"{seg.min_object_pixels} px of the cloud's image)")
        return self._plan_6dof(depth, Kc, model.labels > 0, plane, int(k), rng, model)

    def _candidates(self, d: np.ndarray, K: np.ndarray, mask: np.ndarray, plane: Plane | None,
                    rng: np.random.Generator, obstacles: np.ndarray | None = None) -> PlanarGrasps:
        """Antipodal candidates on each object (connected component) of ``mask``, jaw-checked on the whole image."""
        if obstacles is None:
            obstacles = obstacle_image(d, K, self.config.sampler, plane)
        labels, areas = split_components(mask)
        base = self.config.sampler
        sampler = base
        if self.config.share_budget and len(areas) > 1:  # the pair search costs what one object's does
            f = 1.0 / np.sqrt(len(areas))
            sampler = replace(base, max_edge_pixels=max(int(np.ceil(base.max_edge_pixels * f)), 32),
                              num_pairs=max(int(np.ceil(base.num_pairs * f)), 8))
        cands = PlanarGrasps.empty()
        for attempt in range(1 + self.config.retries_planar):
            if attempt:  # the first search found nothing feasible: a wider one (4x per object, per retry)
                m = 4 ** attempt
                sampler = replace(base, max_edge_pixels=base.max_edge_pixels * m, num_pairs=base.num_pairs * m)
            found = [sample_image_antipodal_grasps(d, K, labels == i + 1, self.gripper, rng, sampler, plane=plane,
                                                   obstacles=obstacles) for i in range(len(areas))]
            cands = PlanarGrasps.concat(found) if found else PlanarGrasps.empty()
            if len(cands):
                break
        if len(cands) == 0:
            raise PlanningError(f"no graspable object: no antipodal grasp candidate fits the {self.gripper.name!r} "
                                f"gripper ({self.gripper.max_opening} m opening) on the segmented object")
        return cands

    def _inpaint_near(self, d: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """``d`` with its missing pixels inpainted in the window the crops of grasps on ``mask`` read (the objects'
        bounding box grown by a rotated crop's half-diagonal and 16 px of CEM drift; the whole image costs ~130 ms
        at 640 x 480 when a third of it is out of range)."""
        if not mask.any() or (d > 0).all():
            return d
        x, y, w, h = cv2.boundingRect(mask.astype(np.uint8))
        m = int(np.ceil(self.crop.crop_size * np.sqrt(0.5))) + self.crop.crop_size // self.crop.out_size + 20
        v0, v1, u0, u1 = max(y - m, 0), min(y + h + m, d.shape[0]), max(x - m, 0), min(x + w + m, d.shape[1])
        out = d.copy()
        out[v0:v1, u0:u1] = inpaint_depth(d[v0:v1, u0:u1])
        return out

    def _score(self, d_crop: np.ndarray, g: PlanarGrasps) -> np.ndarray:
        """GQ-CNN P(success) of planar grasps on the (already inpainted, if the model wants it) image."""
        # crop from a window around the centres only: crop_grasps box-filters its whole input, and no sample (nor
        # its filter support) comes within `margin` of the window's inner edges, so the crops are identical
        h, w = d_crop.shape
        margin = int(np.ceil(self.crop.crop_size * np.sqrt(0.5))) + self.crop.crop_size // self.crop.out_size + 4
        c = g.centers.astype(np.float32)
        u0, v0 = max(int(np.floor(c[:, 0].min())) - margin, 0), max(int(np.floor(c[:, 1].min())) - margin, 0)
        u1, v1 = min(int(np.ceil(c[:, 0].max())) + margin + 1, w), min(int(np.ceil(c[:, 1].max())) + margin + 1, h)
        crops = crop_grasps(d_crop[v0:v1, u0:u1], c - np.array([u0, v0], np.float32), g.angle,
                            crop_size=self.crop.crop_size, out_size=self.crop.out_size)
        return np.asarray(self.scorer(crops, g.depth.astype(np.float32)), dtype=float)

    def _obstacles(self, d: np.ndarray, K: np.ndarray, plane: Plane | None, scene: SceneModel | None) -> np.ndarray:
        """The jaw check's obstacle image: with a scene model, missing pixels are not free (``scene.filled``)."""
        return obstacle_image(d if scene is None else scene.filled, K, self.config.sampler, plane)

    def _plan_planar(self, d: np.ndarray, K: np.ndarray, mask: np.ndarray, plane: Plane | None, k: int,
                     rng: np.random.Generator, scene: SceneModel | None = None) -> PlanarGrasps:
        obstacles = self._obstacles(d, K, plane, scene)
        cands = self._candidates(d, K, mask, plane, rng, obstacles)
        if self.crop.inpaint:  # once per image, as crop_grasps(inpaint=True) would do on every call
            d_crop = inpaint_depth(d)
        elif scene is not None and self.config.scene.inpaint_crops:
            d_crop = self._inpaint_near(d, mask)
        else:
            d_crop = d
        scores = self._score(d_crop, cands)
        pool = cands
        if self.config.use_cem and self.config.cem.num_iters > 0:
            pool, scores = self._refine(d, d_crop, K, plane, cands, scores, rng, obstacles)
        axes = np.stack([np.cos(pool.angle), np.sin(pool.angle)], axis=1)
        idx = select_top_k(scores, k, centers=np.stack([pool.u, pool.v], 1), axes=axes, min_dist=self.config.nms_px,
                           max_axis_angle=self.config.nms_angle)
        g = pool[idx]
        pose = planar_grasp_pose(g.u, g.v, g.angle, g.depth, K).reshape(-1, 4, 4)
        return g.replace(quality=scores[idx], pose=pose, mode="planar")

    def _refine(self, d: np.ndarray, d_crop: np.ndarray, K: np.ndarray, plane: Plane | None, seeds: PlanarGrasps,
                seed_scores: np.ndarray, rng: np.random.Generator, obstacles: np.ndarray | None = None
                ) -> tuple[PlanarGrasps, np.ndarray]:
        """CEM over (u, v, cos 2a, sin 2a, depth); infeasible samples (jaw check on every object) score NaN."""
        h, w = d.shape
        lo_d = float(seeds.depth.min()) - self.config.sampler.max_depth_offset
        hi_d = float(seeds.depth.max())
        made: list[PlanarGrasps] = []

        def project(x: np.ndarray) -> np.ndarray:
            x = x.copy()
            x[:, 0] = np.clip(x[:, 0], 0, w - 1)
            x[:, 1] = np.clip(x[:, 1], 0, h - 1)
            n = np.maximum(np.hypot(x[:, 2], x[:, 3]), 1e-9)
            x[:, 2], x[:, 3] = x[:, 2] / n, x[:, 3] / n
            x[:, 4] = np.clip(x[:, 4], lo_d, hi_d)
            if plane is not None:
                g = _planar_from_features(x)
                x[:, 4] = np.minimum(x[:, 4], fingertip_depth_cap(np.stack([g.u, g.v], 1), g.angle, K, plane,
                                                                  self.gripper, self.config.sampler))
            return x

        def score(x: np.ndarray) -> np.ndarray:
            g = _planar_from_features(x)
            width, ok = jaw_check(d, K, g, self.gripper, self.config.sampler, plane=plane, obstacles=obstacles)
            g = g.replace(width=width)
            s = np.full(len(g), np.nan)
            if ok.any():
                s[ok] = self._score(d_crop, g[np.flatnonzero(ok)])
            made.append(g)
            return s

        res = cem_maximize(score, _planar_features(seeds), rng, self.config.cem, seed_scores=seed_scores,
                           project=project)
        return PlanarGrasps.concat([seeds, *made]), res.scores

    def _plan_random(self, d: np.ndarray, K: np.ndarray, mask: np.ndarray, plane: Plane | None, k: int,
                     rng: np.random.Generator, scene: SceneModel | None = None) -> PlanarGrasps:
        cands = self._candidates(d, K, mask, plane, rng, self._obstacles(d, K, plane, scene))
        g = cands[rng.permutation(len(cands))[:k]]
        pose = planar_grasp_pose(g.u, g.v, g.angle, g.depth, K).reshape(-1, 4, 4)
        return g.replace(quality=np.full(len(g), np.nan), pose=pose, mode="random")

    def _plan_6dof(self, d: np.ndarray, K: np.ndarray, mask: np.ndarray, plane: Plane | None, k: int,
                   rng: np.random.Generator, scene: SceneModel | None = None) -> PlanarGrasps:
        """The 6-DoF step (:func:`models.planning.plan6dof.plan_6dof`)."""
        return plan_6dof(self, d, K, mask, plane, k, rng, scene)

    _MODES: dict[str, Callable[..., PlanarGrasps]] = {
        "planar": _plan_planar,
        "6dof": _plan_6dof,
        "random": _plan_random,
    }


def gqcnn_scorer(model: Any, *, batch_size: int = 1024, jit: bool = False) -> PlanarScorer:
    """A :class:`PlanarScorer` around a ``models.gqcnn.net.GQCNN`` (eval mode, no gradients).

    With ``jit`` the model is traced, frozen and optimised for inference (falling back to ``model.predict`` if
    tracing fails); probabilities match ``model.predict``.
    """
    import torch  # deferred: torch.jit only for a traced GQ-CNN scorer

    model = model.eval()
    if not jit:
        return lambda crops, depths: model.predict(crops, depths, batch_size=batch_size)
    side = int(model.cfg.im_size)
    try:
        import warnings  # deferred: only when tracing

        with warnings.catch_warnings(), torch.inference_mode():
            warnings.simplefilter("ignore")  # the shape checks become trace constants: inputs are checked below
            ex = (torch.full((2, side, side), 0.7), torch.full((2,), 0.69))
            traced = torch.jit.optimize_for_inference(torch.jit.freeze(torch.jit.trace(model, ex)))
    except Exception:  # noqa: BLE001 - any tracing failure falls back to the eager model
        return lambda crops, depths: model.predict(crops, depths, batch_size=batch_size)

    def score(crops: np.ndarray, depths: np.ndarray) -> np.ndarray:
        c = torch.from_numpy(np.ascontiguousarray(crops, dtype=np.float32))
        d = torch.from_numpy(np.ascontiguousarray(depths, dtype=np.float32))
        if c.ndim != 3 or c.shape[1:] != (side, side) or d.shape != (c.shape[0],):
            return model.predict(crops, depths, batch_size=batch_size)  # raises its own clear error
        with torch.inference_mode():
            out = [torch.sigmoid(traced(c[i:i + batch_size], d[i:i + batch_size]))
                   for i in range(0, c.shape[0], batch_size)]
        return torch.cat(out).numpy() if out else np.zeros(0, np.float32)

    return score

