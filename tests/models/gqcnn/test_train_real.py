"""GQ-CNN training on the REAL dataset job's output (not a copy of its layout): the trainer reads every row."""

from __future__ import annotations

import json

from dataset_gen.config import from_dict
from dataset_gen.job.storage import open_dataset
from models.gqcnn.data import scan_image_split
from models.gqcnn.train import Config, train
from models.label_rules import LabelConfig
from tests.reliability.real_dataset import real_tiny_dataset  # noqa: F401 (session fixture)

TINY_MODEL = {"conv_channels": [8, 8, 16, 16], "image_fc": 32, "pose_fc": 8, "merge_fc": 32}


def test_trains_on_the_real_job_output(real_tiny_dataset, tmp_path):  # noqa: F811
    root = real_tiny_dataset.root
    ds = open_dataset(root)
    label = LabelConfig()
    split, _ = scan_image_split(ds, "train", label)
    rows_on_disk = sum(s.count for s in ds.shards("image", "train"))
    assert split.n_rows == rows_on_disk > 0 and 0 < len(split.y) <= rows_on_disk
    cfg = from_dict(Config, {
        "out": str(tmp_path / "run"), "seed": 3, "model": TINY_MODEL,
        "trainer": {"max_epochs": 2, "batch_size": 32, "threads": 1, "progress_bar": False, "log_every_n_steps": 1,
                    "early_stopping_patience": 0},
        "data": {"root": str(root)},
    })
    best = train(cfg)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["epochs"] >= 1 and metrics["global_step"] > 0
    assert (tmp_path / "run" / "checkpoints" / "last.ckpt").is_file() and best
