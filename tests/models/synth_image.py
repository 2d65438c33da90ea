"""A small SYNTHETIC image dataset in the exact on-disk format (manifest + ``image/*.npz`` shards), for tests.

The signal is learnable by a small CNN in a few epochs: every crop shows a table ``table_offset`` behind the grasp
depth and a block whose top surface is just in front of it. Positive grasps have a narrow block centred between
the jaws (half-width 3-8.5 px along u); negatives have a block too wide for the jaws (9.5-15 px) or one shifted off
the grasp centre. ``label/analytic/robust_epsilon`` is high for positives and low for negatives,
``label/physics/success_rate`` agrees with it 90 % of the time; a fraction of labels is NaN.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dataset_gen.job.storage import Manifest, ShardRecord, write_shard

__all__ = ["write_synthetic_image_dataset", "synthetic_crops", "write_gqcnn_checkpoint", "gqcnn_rebuild",
           "SYNTH_IMAGE_CONFIG", "SYNTH_DATASET_INFO"]

SYNTH_DATASET_INFO = {"root": "synthetic", "name": "synthetic", "config_hash": "synthetic"}
"""Checkpoint ``dataset`` metadata of models made in tests without a dataset."""

SYNTH_IMAGE_CONFIG = {"crop_size": 96, "out_size": 32, "inpaint": False}
"""The image settings the synthetic manifest states (what a real dataset job records under ``config.image``)."""


def gqcnn_rebuild(out_size: int = 32, crop_size: int = 96, inpaint: bool = False, root: str = "synthetic") -> dict:
    """Checkpoint rebuild metadata (gripper, label, inputs, dataset) of a GQ-CNN trained on a synthetic set."""
    from dataset_gen.config import to_dict
    from dataset_gen.gripper import GripperSpec
    from models.label_rules import LabelConfig

    return {"gripper": to_dict(GripperSpec()), "label": to_dict(LabelConfig()),
            "inputs": {"crop_size": crop_size, "out_size": out_size, "inpaint": inpaint},
            "dataset": {**SYNTH_DATASET_INFO, "root": str(root)}}


def synthetic_crops(rng: np.random.Generator, n: int, im_size: int = 32, pos_fraction: float = 0.4,
                    table_offset: float = 0.03) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Crops (n,H,W) float32 m, grasp depths (n,) float32 m and the true class (n,) bool."""
    depth = rng.uniform(0.5, 0.8, n).astype(np.float32)
    pos = rng.random(n) < pos_fraction
    u = np.arange(im_size)[None, :] - (im_size - 1) / 2.0
    v = np.arange(im_size)[:, None] - (im_size - 1) / 2.0
    crops = np.empty((n, im_size, im_size), np.float32)
    for i in range(n):
        if pos[i]:
            half_w, shift = rng.uniform(3, 8.5), rng.uniform(-1.5, 1.5)
        elif rng.random() < 0.5:
            half_w, shift = rng.uniform(9.5, 15), rng.uniform(-1.5, 1.5)
        else:
            half_w, shift = rng.uniform(3, 8.5), rng.choice([-1, 1]) * rng.uniform(7, 13)
        half_h = rng.uniform(6, 14)
        block = (np.abs(u - shift) <= half_w) & (np.abs(v) <= half_h)
        top = depth[i] - rng.uniform(0.003, 0.01)
        crops[i] = np.where(block, top, depth[i] + table_offset)
    crops += rng.normal(0.0, 0.0007, crops.shape).astype(np.float32)
    crops[rng.random(crops.shape) < 0.01] = 0.0  # missing readings
    return crops, depth, pos


def write_synthetic_image_dataset(root: str | Path, *, splits: tuple[str, ...] = ("train",) * 4 + ("val", "test"),
                                  shards_per_object: int = 1, crops_per_shard: int = 64, im_size: int = 32,
                                  seed: int = 0, nan_fraction: float = 0.05, physics: bool = True,
                                  physics_all_nan: bool = False) -> Path:
    """Write a synthetic dataset with one object per entry of ``splits``; returns ``root``.

    Args:
        root: Output folder (created).
        splits: Split name of each object (object-wise split as in a real manifest).
        shards_per_object: Image shards per object.
        crops_per_shard: Crops per shard.
        im_size: Crop side in pixels.
        seed: Seed of everything.
        nan_fraction: Fraction of rows whose analytic and physics labels are NaN (independently).
        physics: Write ``label/physics/*`` columns.
        physics_all_nan: Write them, but all NaN (physics not computed).
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    records, objects = [], []
    for obj, split in enumerate(splits):
        objects.append({"id": f"synthetic/{obj:03d}", "index": obj, "split": split, "summary": {}})
        for k in range(shards_per_object):
            m = crops_per_shard
            crops, depth, pos = synthetic_crops(rng, m, im_size)
            eps = np.where(pos, rng.uniform(0.0003, 0.001, m), rng.uniform(0.0, 0.00015, m)).astype(np.float32)
            agree = rng.random(m) < 0.9
            success = np.where(pos == agree, rng.uniform(0.6, 1.0, m), rng.uniform(0.0, 0.4, m)).astype(np.float32)
            eps[rng.random(m) < nan_fraction] = np.nan
            arrays = {
                "crop": crops, "grasp_depth": depth,
                "center": np.full((m, 2), (im_size - 1) / 2.0, np.float32), "angle": rng.uniform(-np.pi, np.pi, m),
                "width": np.full(m, 0.05, np.float32),
                "object_index": np.full(m, obj, np.int32), "pose_index": np.zeros(m, np.int32),
                "view_index": np.full(m, k, np.int32), "grasp_index": np.arange(m, dtype=np.int32),
                "label/analytic/robust_epsilon": eps,
                "label/analytic/gfo_margin": np.where(np.isnan(eps), np.nan,
                                                      np.where(pos, 2.0, 0.5)).astype(np.float32),
                "label/analytic/epsilon": (eps * 1.3).astype(np.float32),
            }
            if physics:
                success[rng.random(m) < nan_fraction] = np.nan
                if physics_all_nan:
                    success[:] = np.nan
                arrays["label/physics/success_rate"] = success
                arrays["label/physics/success"] = np.where(np.isnan(success), np.nan,
                                                           (success >= 0.5).astype(np.float32))
            path = f"image/obj_{obj:05d}_{k:03d}.npz"
            sha = write_shard(root / path, arrays)
            records.append(ShardRecord(path=path, kind="image", object_index=obj, count=m, sha256=sha))
    from dataset_gen.config import to_dict
    from dataset_gen.gripper import GripperSpec

    image_cfg = {**SYNTH_IMAGE_CONFIG, "out_size": im_size}
    config = {"synthetic": True, "seed": seed, "gripper": to_dict(GripperSpec()), "image": image_cfg}
    Manifest(config=config, config_hash=f"synthetic-{seed}", version="0.1.0",
             objects=objects, shards=records).save(root)
    return root


def write_gqcnn_checkpoint(model, path: str | Path, config: dict | None = None, root: str | Path = "synthetic"
                           ) -> Path:
    """Save ``model`` (a :class:`models.gqcnn.net.GQCNN`) as a Lightning-style checkpoint through the training module's
    own ``on_save_checkpoint`` hook, without running a Trainer; ``root`` is the dataset folder it records."""
    import torch

    from models.gqcnn.train import GQCNNLitModule

    module = GQCNNLitModule(model, rebuild=gqcnn_rebuild(int(model.cfg.im_size), root=str(root)), config=config or {})
    ckpt = {"state_dict": module.state_dict()}
    module.on_save_checkpoint(ckpt)
    torch.save(ckpt, path)
    return Path(path)
