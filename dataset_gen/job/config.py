"""The dataset job's config (``configs/dataset/*.yaml``): :class:`DatasetConfig` and its job-level sections.

Pipeline stages 1-3 read it: :mod:`dataset_gen.job.pipeline` (the job), :mod:`~dataset_gen.job.render_stage` and
:mod:`~dataset_gen.job.scene_stage` (which ``pipeline`` re-exports these names for). Every other section's schema
lives with the part it configures (objects, sampler, labels, physics, camera, noise).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from dataset_gen.analytic.labels import ROBUST_EPSILON_THRESHOLD, AnalyticLabelConfig
from dataset_gen.gripper import GripperSpec
from dataset_gen.job.layout import JobError
from dataset_gen.objects import ObjectSetConfig
from dataset_gen.observe.render import CameraConfig, NoiseConfig
from dataset_gen.sample.aligned import AlignedGraspConfig
from dataset_gen.sample.antipodal import SamplerConfig
from dataset_gen.sim.physics import PhysicsConfig

__all__ = ["DatasetConfig", "ImageDatasetConfig", "CloudDatasetConfig", "PhysicsLabelConfig", "SceneDatasetConfig"]


@dataclass(frozen=True)
class SceneDatasetConfig:
    """Cluttered scenes added to the image and cloud datasets (stage 3).

    Attributes:
        count: Number of scenes (0: no scene stage).
        objects_per_scene: Objects dropped per scene (VGN: 5); fewer when a split has fewer labelled objects.
        kinds: Scene kinds, used in turn (scene k is ``kinds[k % len(kinds)]``): ``pile``, ``packed``, ``bin``,
            ``tray`` (the containers are :class:`~dataset_gen.sim.scene.SceneConfig`'s defaults: docs/scenes.md).
        views_per_scene: Depth images rendered per scene (the dataset's ``camera``, looking at the workspace centre).
        workspace_size: Side of the square workspace, m (the clutter benchmark's 0.30).
    """

    count: int = 0
    objects_per_scene: int = 5
    kinds: tuple[Literal["pile", "packed", "bin", "tray"], ...] = ("pile", "packed")
    views_per_scene: int = 2
    workspace_size: float = 0.30

    def __post_init__(self) -> None:
        if self.count < 0:
            raise JobError(f"scenes.count: expected >= 0, got {self.count}")
        if self.objects_per_scene < 1:
            raise JobError(f"scenes.objects_per_scene: expected >= 1, got {self.objects_per_scene}")
        if self.views_per_scene < 1:
            raise JobError(f"scenes.views_per_scene: expected >= 1, got {self.views_per_scene}")
        bad = [k for k in self.kinds if k not in ("pile", "packed", "bin", "tray")]
        if not self.kinds or bad:
            raise JobError(f"scenes.kinds: expected a non-empty list of 'pile' / 'packed' / 'bin' / 'tray', got "
                           f"{list(self.kinds)}")
        if not self.workspace_size > 0:
            raise JobError(f"scenes.workspace_size: expected > 0, got {self.workspace_size}")

    @property
    def has_containers(self) -> bool:
        """Whether some scene kind has container walls (then scene rows carry ``scene/wall_collision``)."""
        return any(k in ("bin", "tray") for k in self.kinds)


@dataclass(frozen=True)
class ImageDatasetConfig:
    """GQ-CNN image dataset.

    Attributes:
        enabled: Write the image dataset.
        crop_size: Side of the square crop around each grasp in the full image, px.
        out_size: Side of the stored crop after resizing, px.
        planar_tol_deg: Largest angle between the closing axis and the image plane, degrees.
        inpaint: Inpaint missing depth pixels before cropping.
    """

    enabled: bool = True
    crop_size: int = 96
    out_size: int = 32
    planar_tol_deg: float = 10.0
    inpaint: bool = False

    def __post_init__(self) -> None:
        if self.crop_size < 1 or self.out_size < 1 or not 0 <= self.planar_tol_deg <= 90:
            raise ValueError(f"image: crop_size >= 1, out_size >= 1 (px) and planar_tol_deg in [0, 90] expected, "
                             f"got {self.crop_size}, {self.out_size}, {self.planar_tol_deg}")


@dataclass(frozen=True)
class CloudDatasetConfig:
    """Point-cloud dataset (6-DoF grasps in the camera frame).

    Attributes:
        enabled: Write the cloud dataset.
        num_points: Points per cloud after farthest point sampling.
        table_clearance: Grasps whose gripper boxes come closer than this to the table are dropped, m.
        clean_depth: Back-project the clouds from the noise-free render, while the images keep the sensor noise
            (``noise`` / ``noise_mix``): the 6-DoF models then train on clean clouds (a VAE trained on the sensor
            mixture's clouds planned worse in the clutter benchmark: docs/experiments/2026-12-24-vae-ablations.md).
            The noise draws are the same, so the image shards are those of the noisy-cloud dataset, except after a
            view whose noisy cloud has fewer than 16 points but whose clean one has more (its farthest point
            sampling then draws once more). False: the clouds come from the noisy depth, as the images do.
    """

    enabled: bool = True
    num_points: int = 1024
    table_clearance: float = 0.0
    clean_depth: bool = False

    def __post_init__(self) -> None:
        if self.num_points < 1 or not np.isfinite(self.table_clearance):
            raise ValueError(f"cloud: num_points >= 1 and a finite table_clearance expected, got {self.num_points}, "
                             f"{self.table_clearance}")


@dataclass(frozen=True)
class PhysicsLabelConfig:
    """Whether and how physics labels are computed (the protocol itself is ``physics``)."""

    enabled: bool = True
    max_grasps: int = 0  # 0: every valid grasp; otherwise the first N valid grasps (the rest get NaN)

    def __post_init__(self) -> None:
        if self.max_grasps < 0:
            raise ValueError(f"physics_labels.max_grasps: expected >= 0 (0: every grasp), got {self.max_grasps}")


@dataclass(frozen=True)
class DatasetConfig:
    """Everything the dataset job needs; saved next to the dataset as config.yaml and in the manifest.

    Attributes:
        name: Dataset name.
        seed: Global seed; every object's streams derive from (seed, object id).
        objects: Object set and its split.
        gripper: Gripper spec (a preset name or fields).
        sampling: Antipodal sampler (6-DoF grasps).
        aligned: Stable-pose-aligned top-down grasps added per stable pose (the planar grasps of the image set).
        analytic: Analytic labels (epsilon, robust epsilon, ...).
        physics: pybullet trial protocol.
        physics_labels: Physics label switch and budget.
        camera: Intrinsics, view sphere and views per stable pose.
        noise: Depth sensor noise (off by default).
        noise_mix: Sensor noise models to draw from, one per rendered image (uniformly, from the view's stream):
            e.g. ``[structured_light, industrial, giga_dex]`` so that the training images hold each real sensor's
            noise; empty (the default): every image gets ``noise``. Needs ``noise`` left clean.
        max_poses: Stable poses rendered per object (most probable first).
        image: Image dataset options.
        cloud: Cloud dataset options.
        shard_size: Records per image shard / views per cloud shard.
        scenes: Cluttered scenes of stage 3 (none by default).
        summary_thresholds: Label -> threshold used for the positive rates in the summary.
    """

    name: str = "tiny"
    seed: int = 0
    objects: ObjectSetConfig = field(default_factory=ObjectSetConfig)
    gripper: GripperSpec = field(default_factory=GripperSpec)
    sampling: SamplerConfig = field(default_factory=SamplerConfig)
    aligned: AlignedGraspConfig = field(default_factory=AlignedGraspConfig)
    analytic: AnalyticLabelConfig = field(default_factory=AnalyticLabelConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    physics_labels: PhysicsLabelConfig = field(default_factory=PhysicsLabelConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    noise_mix: tuple[NoiseConfig, ...] = ()
    max_poses: int = 3
    image: ImageDatasetConfig = field(default_factory=ImageDatasetConfig)
    cloud: CloudDatasetConfig = field(default_factory=CloudDatasetConfig)
    shard_size: int = 2000
    scenes: SceneDatasetConfig = field(default_factory=SceneDatasetConfig)
    summary_thresholds: dict[str, float] = field(default_factory=lambda: {
        "analytic/force_closure": 0.5,
        "analytic/robust_epsilon": ROBUST_EPSILON_THRESHOLD,
        "analytic/gfo_margin": 1.0,  # holds the physics protocol's loads (docs/labels.md: the best label)
        "analytic/p_force_closure": 0.5,
        "physics/success_rate": 0.5,
    })

    def __post_init__(self) -> None:
        if self.max_poses < 1 or self.shard_size < 1:
            raise ValueError(f"max_poses >= 1 and shard_size >= 1 expected, got {self.max_poses}, {self.shard_size}")
        if self.noise_mix and self.noise.enabled:
            raise ValueError("noise_mix: each image draws its noise from the mixture, so noise must be left clean "
                             "(set one or the other)")


# ---------------------------------------------------------------------------------------------
# Stage 1: labels in the object frame
# ---------------------------------------------------------------------------------------------
