"""A session fixture that runs the REAL dataset job on a tiny config, for tests that consume datasets.

Models tests import it (``from tests.reliability.real_dataset import real_tiny_dataset  # noqa: F401``) to train
and evaluate on what the job actually writes instead of a copy of its layout code; the job runs once per session.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pytest

__all__ = ["REAL_TINY_CONFIG", "RealDataset", "real_tiny_dataset", "make_real_tiny_dataset"]

REAL_TINY_CONFIG = {
    "name": "real_tiny",
    "seed": 11,
    "objects": {
        "name": "real_tiny",
        "sources": [
            {"kind": "random_urdfs", "ids": [0, 1, 2, 5]},  # ids from 000-849, never the held-out 850-999
            {"kind": "primitive", "shape": "box", "size": [0.03, 0.05, 0.08]},
            {"kind": "primitive", "shape": "cylinder", "size": [0.02, 0.09]},
        ],
        "max_stable_poses": 2,
        "split": {"train": 0.5, "val": 0.25, "test": 0.25},
    },
    "sampling": {"num_grasps": 16},
    "aligned": {"per_pose": 12, "max_poses": 2},
    "analytic": {"robust": {"num_samples": 4}, "gfo": {"noise": {"num_samples": 4}}},  # labels: not under test here
    "physics": {"num_trials": 1},
    "physics_labels": {"enabled": True, "max_grasps": 0},
    "camera": {"width": 320, "height": 240, "fx": 262.5, "fy": 262.5, "views_per_pose": 2},
    "max_poses": 2,
    "image": {"crop_size": 48, "out_size": 32, "planar_tol_deg": 15.0},
    "cloud": {"num_points": 256},
    "shard_size": 64,
}
"""Six objects (four concave random_urdfs meshes, a box, a cylinder), physics on, small images, small shards."""


@dataclass(frozen=True)
class RealDataset:
    """A dataset written by ``run_job``.

    Attributes:
        root: Its folder (manifest.json, config.yaml, objects/, image/, cloud/, previews/).
        config: The :class:`~dataset_gen.job.pipeline.DatasetConfig` it was made with.
    """

    root: Path
    config: object


_MADE: dict[str, RealDataset] = {}


def make_real_tiny_dataset(root: Path) -> RealDataset:
    """Run the job (1 worker, physics on) on ``REAL_TINY_CONFIG`` into ``root`` and return it."""
    from dataset_gen.config import from_dict
    from dataset_gen.job.pipeline import DatasetConfig, run_job

    cfg = from_dict(DatasetConfig, json.loads(json.dumps(REAL_TINY_CONFIG)), where="REAL_TINY_CONFIG")
    run_job(cfg, root, workers=1, progress=False)
    return RealDataset(Path(root), cfg)


@pytest.fixture(scope="session")
def real_tiny_dataset(tmp_path_factory) -> RealDataset:
    """The real job's output on ``REAL_TINY_CONFIG``, made once per session (read-only: copy before changing it)."""
    key = str(tmp_path_factory.getbasetemp())
    if key not in _MADE:
        _MADE[key] = make_real_tiny_dataset(tmp_path_factory.mktemp("real_tiny") / "data")
    return _MADE[key]
