"""Where each work unit's files live and where its random streams come from.

Dataset job, shared by both stages: file names of the object, image, cloud and preview shards, and the
per-object seed from which every stage's generator is spawned (a function of the global seed and the object id).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import numpy as np

__all__ = [
    "JobError", "STREAMS", "object_seed", "stage_rngs", "object_file", "image_file", "cloud_file", "preview_file",
    "scene_image_file", "scene_cloud_file",
]



class JobError(ValueError):
    """The job cannot start or continue (bad output folder, config mismatch on resume, ...)."""


STREAMS = ("sample", "analytic", "physics", "render", "aligned")  # append only: order fixes each stream


def object_seed(seed: int, object_id: str) -> np.random.SeedSequence:
    """Seed sequence of one object: a function of the global seed and the object id only."""
    digest = hashlib.sha256(object_id.encode()).digest()
    return np.random.SeedSequence([int(seed), *np.frombuffer(digest[:16], dtype=np.uint32).tolist()])


def stage_rngs(seed: int, object_id: str, names: Sequence[str]) -> dict[str, np.random.Generator]:
    """One generator per stream name, spawned in order from :func:`object_seed`."""
    children = object_seed(seed, object_id).spawn(len(names))
    return {n: np.random.default_rng(c) for n, c in zip(names, children)}


def object_file(index: int) -> str:
    """Path of object ``index``'s grasps-and-labels shard, relative to the dataset root."""
    return f"objects/obj_{index:05d}.npz"


def image_file(index: int, part: int) -> str:
    """Path of part ``part`` of object ``index``'s GQ-CNN crop shards."""
    return f"image/obj_{index:05d}_{part:03d}.npz"


def cloud_file(index: int, part: int) -> str:
    """Path of part ``part`` of object ``index``'s point-cloud shards."""
    return f"cloud/obj_{index:05d}_{part:03d}.npz"


def preview_file(index: int) -> str:
    """Path of object ``index``'s preview (one full depth image and its grasps)."""
    return f"previews/obj_{index:05d}.npz"


def scene_image_file(scene: int) -> str:
    """Path of scene ``scene``'s GQ-CNN crop shard (stage 3)."""
    return f"image/scene_{scene:05d}.npz"


def scene_cloud_file(scene: int) -> str:
    """Path of scene ``scene``'s point-cloud shard (stage 3)."""
    return f"cloud/scene_{scene:05d}.npz"
