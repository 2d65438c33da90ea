"""The planner's settings (:class:`PlannerConfig`): one frozen dataclass, read by ``configs/eval/*.yaml``'s
``planner:`` sections and ``GraspPlanner(config=...)``; the model-specific settings come from the checkpoint.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from models.planning.cem import CEMConfig
from models.planning.image_sampler import ImageSamplerConfig, SegmentationConfig
from models.planning.scene_model import SceneModelConfig
from models.planning.segmentation import WorkspaceBox
from models.sixdof.collision import CollisionCheckConfig

__all__ = ["PlannerConfig"]


@dataclass(frozen=True)
class PlannerConfig:
    """Planner settings (the model-specific ones come from the checkpoint).

    Attributes:
        top_k: Grasps returned by default.
        seed: Seed of each ``plan`` call's random generator (same input, same grasps).
        segmentation: Table plane and object segmentation (size filter, border components).
        scene: The scene model used when no mask, ROI or workspace is given (support with a gravity prior,
            containers, robot / border, objects; :mod:`models.planning.scene_model`); ``enabled=False``: the plain
            table segmentation.
        workspace: Only surfaces inside this box are grasped (camera frame, or table frame with the plane).
        roi: Default region of interest, pixels ``(x0, y0, x1, y1)`` (x1, y1 exclusive); ``plan(roi=...)`` overrides.
        sampler: Antipodal image sampler.
        cem: Cross-entropy refinement (planar mode).
        use_cem: Refine the planar candidates with CEM (off: rank the sampled candidates only).
        crop_size: GQ-CNN crop window in source pixels (None: the checkpoint's ``inputs.crop_size``).
        inpaint: Inpaint missing pixels before cropping (None: the checkpoint's ``inputs.inpaint``).
        nms_px: Planar grasps closer than this (centre, px) and ``nms_angle`` to a better one are dropped.
        nms_angle: Angle tolerance of that suppression, rad.
        nms_m: 6-DoF grasps whose centres are closer than this to a better one's are dropped, m.
        num_samples_6dof: VAE latents decoded and scored per 6-DoF plan (decoding is cheap: ~16 ms per 200); the
            colliding ones are dropped before any refinement (``models.sixdof.sampler.PlanConfig.num_decode``).
        refine_steps: Evaluator refinement steps of the 6-DoF sampler (applied to ``refine_top_k_6dof`` grasps).
        refine_top_k_6dof: Best-scored collision-free 6-DoF samples refined (the others are ranked unrefined).
        collision_6dof: 6-DoF gripper collision test: the jaws at the opening the physics check executes
            (``opening``/``open_margin`` of ``dataset_gen.sim.physics.PhysicsConfig``: fully open by default), swept
            back along the approach by its ``pregrasp_offset`` (``models.sixdof.collision``); its
            ``table_clearance`` is replaced by ``table_clearance`` below.
        cloud_points: Points fed to the 6-DoF models (None: the checkpoint's ``inputs.num_points``).
        min_cloud_points: Fewer object points than this is no object (6-DoF mode).
        table_clearance: 6-DoF grasps whose swept gripper boxes come closer to the table plane than this are
            dropped, m (negative: allow that much penetration). 3 mm, as the planar sampler's fingertips keep: the
            physics check fails any touch of the table on the approach, and the RANSAC plane is only so exact (it
            was -2 mm, which let 17 of 95 packed-clutter attempts graze the table).
        cloud_collision: Drop 6-DoF grasps whose swept gripper boxes (``collision_6dof``) contain observed object
            points or reach behind an observed surface (``collision_6dof.shadow_margin``), and refine with a step
            test that keeps them clear.
        max_depth: Largest plausible depth reading, m (larger values are reported as probably millimetres).
        score_batch: GQ-CNN batch size.
        share_budget: With N > 1 objects, each gets ``sampler.max_edge_pixels / sqrt(N)`` edge pixels and
            ``sampler.num_pairs / sqrt(N)`` pairs: the pair search costs what one object's does and the candidates
            grow as sqrt(N) (off: every object gets the full budget).
        per_object_6dof: With several segmented objects, sample each object's own cloud (6-DoF GraspNet's
            instance-wise use in clutter; the neighbours' clouds, thinned to every 4th point, stay obstacles)
            instead of one cloud of all of them; ``num_samples_6dof`` is shared out by pixel area,
            ``refine_top_k_6dof`` goes to the best clear grasps of all objects.
        min_decode_6dof: The least latents decoded per object then.
        retries_6dof: When every decoded 6-DoF grasp collides, decode again with fresh latents this many times (the
            samples are random: on the real white_mug capture of ``../shared/data/real_tabletop`` 1 seed in 6 left
            none clear, with or without the scene model).
        structure_fallback_6dof: When no 6-DoF grasp is clear after the retries and the structure test blocked
            any of them (with or without other tests), decode once more with ``collision_6dof.structure_margin``
            lowered to this, m (the walls' observed points still block; equal to the margin: no such try). The 4 mm
            margin ended the policy's wall grazes in the bin benchmark, but it leaves no clear grasp on some
            objects lying against a tray's slope or a wall. None: no such try.
        upright_view_6dof: The 6-DoF networks see a cloud whose support plane is tilted more than this from the
            camera's axis (rad) rotated upright (:func:`models.planning.geometry.view_rotation`), and their grasps
            rotated back: they were trained on views within 10 degrees of vertical. Synthetic tables seen 30-65
            degrees from vertical (tuning objects random_urdfs 700-719, 100 scenes, no mask): the 6-DoF policy
            planned on an object in 89 of 100 scenes without it, 100 with it (rotated to 10 / 15 / 29 degrees
            instead of upright: 98 / 96 / 87). Views within it (the clutter benchmark's, within 10 degrees) are not
            rotated. None: never rotate.
        retries_planar: When no antipodal candidate survives the jaw check, sample again this many times, the k-th
            with 4^k x the edge pixels and pairs of every object and no budget sharing (only then: the cost is paid
            where the first search came back empty: of 11 such images of the bin benchmark, 7 had a feasible grasp
            under a 4x search, 4 of them also under another draw of the normal one).
        jit: Trace and freeze the GQ-CNN for inference (~1 s once at load; outputs match ``GQCNN.predict`` to
            1e-5). About 2x faster on isolated large batches, but no faster inside the planner (bench_planner), so
            off by default.
    """

    top_k: int = 5
    seed: int = 0
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    scene: SceneModelConfig = field(default_factory=SceneModelConfig)
    workspace: WorkspaceBox | None = None
    roi: tuple[int, int, int, int] | None = None
    sampler: ImageSamplerConfig = field(default_factory=ImageSamplerConfig)
    cem: CEMConfig = field(default_factory=CEMConfig)
    use_cem: bool = True
    crop_size: int | None = None
    inpaint: bool | None = None
    nms_px: float = 4.0
    nms_angle: float = 0.3
    nms_m: float = 0.01
    num_samples_6dof: int = 200
    refine_steps: int = 10
    refine_top_k_6dof: int = 10
    collision_6dof: CollisionCheckConfig = field(default_factory=CollisionCheckConfig)
    cloud_points: int | None = None
    min_cloud_points: int = 32
    table_clearance: float = 0.003
    cloud_collision: bool = True
    max_depth: float = 20.0
    score_batch: int = 1024
    jit: bool = False
    share_budget: bool = True
    per_object_6dof: bool = True
    min_decode_6dof: int = 32
    retries_6dof: int = 1
    structure_fallback_6dof: float | None = 0.0
    upright_view_6dof: float | None = 0.2618  # 15 degrees
    retries_planar: int = 1

    def __post_init__(self) -> None:
        if self.upright_view_6dof is not None and not 0.0 <= self.upright_view_6dof < 1.5:
            raise ValueError(f"planner: upright_view_6dof must be null or in [0, 1.5) rad, got "
                             f"{self.upright_view_6dof}")
        fb = self.structure_fallback_6dof
        if fb is not None and not 0 <= fb <= self.collision_6dof.structure_margin:
            raise ValueError(f"planner: structure_fallback_6dof must be null or in [0, collision_6dof.structure_margin "
                             f"= {self.collision_6dof.structure_margin}] m (it lowers that margin), got {fb}")
        if self.retries_6dof < 0 or self.retries_planar < 0:
            raise ValueError(f"planner: retries_6dof and retries_planar must be >= 0, got {self.retries_6dof}, "
                             f"{self.retries_planar}")
