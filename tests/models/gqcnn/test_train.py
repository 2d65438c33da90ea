"""GQ-CNN training: label definitions, the image data module, Lightning fit, checkpoints, determinism, train.py."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

import train as train_cli
from dataset_gen.config import ConfigError, from_dict
from dataset_gen.job.storage import open_dataset, read_shard
from models.gqcnn.data import (
    ImageAugmentConfig,
    ImageBatchDataset,
    ImageDataConfig,
    ImageDataError,
    ImageDataModule,
    scan_image_split,
)
from models.gqcnn.net import GQCNN
from models.gqcnn.train import Config, GQCNNLitModule, train
from models.label_rules import LabelConfig, LabelError, apply_label, describe_label
from tests.models.synth_image import gqcnn_rebuild, write_synthetic_image_dataset

TINY_MODEL = {"conv_channels": [8, 8, 16, 16], "image_fc": 32, "pose_fc": 8, "merge_fc": 32}


def _cfg(root, out, **trainer) -> Config:
    t = {"max_epochs": 8, "batch_size": 64, "lr": 0.003, "threads": 1, "progress_bar": False,
         "log_every_n_steps": 4, "early_stopping_patience": 0, **trainer}
    return from_dict(Config, {"out": str(out), "seed": 7, "model": TINY_MODEL, "trainer": t,
                              "data": {"root": str(root), "augment": {"rotate_180": 0.5}}})


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    return write_synthetic_image_dataset(tmp_path_factory.mktemp("synth") / "data", shards_per_object=2, seed=1)


@pytest.fixture(scope="module")
def run(data_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("run_a")
    return _cfg(data_root, out), train(_cfg(data_root, out))


# ----------------------------------------------------------------------------------------------- labels
def test_label_parsing_and_errors():
    text = """
    rules:
      analytic/robust_epsilon: {">": 0.002}
      physics/success_rate: {">=": 0.5, "<": 2}
    combine: any
    """
    cfg = from_dict(LabelConfig, yaml.safe_load(text))
    assert cfg.conditions() == [("label/analytic/robust_epsilon", ">", 0.002),
                                ("label/physics/success_rate", ">=", 0.5), ("label/physics/success_rate", "<", 2.0)]
    assert describe_label(cfg) == "analytic/robust_epsilon > 0.002 or physics/success_rate >= 0.5 or " \
                                  "physics/success_rate < 2"
    with pytest.raises(ConfigError, match=r"unknown op '=>'"):
        from_dict(LabelConfig, {"rules": {"analytic/epsilon": {"=>": 1}}})
    with pytest.raises(ConfigError, match=r"expected one of \['all', 'any'\]"):
        from_dict(LabelConfig, {"combine": "most"})
    with pytest.raises(LabelError, match="at least one"):
        LabelConfig(rules={})
    with pytest.raises(LabelError, match="finite number"):
        LabelConfig(rules={"a/b": {">": float("nan")}})
    with pytest.raises(LabelError, match=r"'label/physics/success_rate' not present; available: \['label/a/b'\]"):
        apply_label({"label/a/b": np.zeros(3)}, LabelConfig(rules={"physics/success_rate": {">": 0}}))


def test_label_values_and_nan_handling():
    eps = np.array([0.001, 0.003, np.nan, 0.003, np.nan, 0.001])
    sr = np.array([0.9, 0.2, 0.9, np.nan, np.nan, np.nan])
    cols = {"label/analytic/robust_epsilon": eps, "label/physics/success_rate": sr}
    rules = {"analytic/robust_epsilon": {">": 0.002}, "physics/success_rate": {">=": 0.5}}
    r = apply_label(cols, LabelConfig(rules=rules, combine="all"))
    assert r.defined.tolist() == [True, True, False, False, False, False]
    assert r.y.tolist() == [False, False, False, False, False, False]
    r = apply_label(cols, LabelConfig(rules=rules, combine="any"))
    assert r.y.tolist() == [True, True, False, False, False, False] and r.n_dropped == 4
    # kleene: "any" is decided by one known-true condition, "all" by one known-false condition
    r = apply_label(cols, LabelConfig(rules=rules, combine="any", nan_policy="kleene"))
    assert r.defined.tolist() == [True, True, True, True, False, False]
    assert r.y.tolist() == [True, True, True, True, False, False]
    r = apply_label(cols, LabelConfig(rules=rules, combine="all", nan_policy="kleene"))
    assert r.defined.tolist() == [True, True, False, False, False, True]
    assert r.y.tolist() == [False, False, False, False, False, False] and r.n_pos == 0
    r = apply_label(cols, LabelConfig(rules={"analytic/robust_epsilon": {">": 0.002}}))
    assert r.y.tolist() == [False, True, False, True, False, False] and r.n_pos == 2 and r.n_dropped == 2


# ----------------------------------------------------------------------------------------------- data
def _all_rows(root, split):
    ds = open_dataset(root)
    parts = [ds.read(s) for s in ds.shards("image", split)]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def test_scan_counts_drops_and_fits_stats(data_root):
    ds = open_dataset(data_root)
    label = LabelConfig()
    sp, stats = scan_image_split(ds, "train", label, fit_stats="grasp_depth")
    rows = _all_rows(data_root, "train")
    eps = rows["label/analytic/robust_epsilon"]
    keep = np.isfinite(eps)
    assert sp.n_rows == eps.size == 4 * 2 * 64
    assert sp.n == keep.sum() and sp.summary()["dropped_nan"] == (~keep).sum() > 0
    assert sp.n_pos == (eps[keep] > 0.00025).sum()
    np.testing.assert_array_equal(sp.y, (eps[keep] > 0.00025).astype(np.float32))
    assert sp.in_memory and sp.summary()["objects"] == 4
    crop, d = rows["crop"][keep], rows["grasp_depth"][keep]
    rel = np.where(crop > 0, crop, d[:, None, None]) - d[:, None, None]
    assert stats.n_crops == sp.n
    np.testing.assert_allclose([stats.crop_mean, stats.crop_std], [rel.mean(), rel.std()], rtol=1e-5)
    np.testing.assert_allclose([stats.depth_mean, stats.depth_std], [d.mean(), d.std()], rtol=1e-5)
    assert sp.in_memory and not scan_image_split(ds, "train", label, cache_max_mb=0.1)[0].in_memory
    with pytest.raises(ValueError, match=r"crops are 32x32, expected 28x28"):
        scan_image_split(ds, "train", label, im_size=(28, 28))


def test_streamed_and_in_memory_batches_hold_the_same_rows(data_root):
    ds = open_dataset(data_root)
    mem, _ = scan_image_split(ds, "train", LabelConfig())
    stream, _ = scan_image_split(ds, "train", LabelConfig(), cache_max_mb=0.0)
    seen = {}
    for sp in (mem, stream):
        data = ImageBatchDataset(sp, ds, batch_size=50, seed=3, shuffle=True, stream_shards=3)
        batches = [data[(2, b)] for b in range(len(data))]
        again = data[(2, 1)]
        assert torch.equal(again["crop"], batches[1]["crop"])  # a pure function of (seed, epoch, batch)
        assert not torch.equal(data[(3, 1)]["crop"], batches[1]["crop"])  # another epoch, another order
        crops = torch.cat([b["crop"] for b in batches]).numpy()
        ys = torch.cat([b["y"] for b in batches]).numpy()
        order = np.lexsort(crops.reshape(len(crops), -1).T[:8])
        seen[sp.in_memory] = (crops[order], ys[order])
        assert len(crops) == sp.n and ys.sum() == sp.n_pos  # every kept row once per epoch
    np.testing.assert_array_equal(seen[True][0], seen[False][0])
    np.testing.assert_array_equal(seen[True][1], seen[False][1])


def test_augmentation_rotates_by_180_and_adds_noise(data_root):
    ds = open_dataset(data_root)
    sp, _ = scan_image_split(ds, "train", LabelConfig())
    plain = ImageBatchDataset(sp, ds, batch_size=64, seed=0, shuffle=True, augment=ImageAugmentConfig(rotate_180=0))
    rot = ImageBatchDataset(sp, ds, batch_size=64, seed=0, shuffle=True, augment=ImageAugmentConfig(rotate_180=0.5))
    a, b = plain[(0, 0)]["crop"].numpy(), rot[(0, 0)]["crop"].numpy()
    same = np.all(a == b, axis=(1, 2))
    flipped = np.all(a[:, ::-1, ::-1] == b, axis=(1, 2))
    assert np.all(same | flipped) and 10 < flipped.sum() < 54
    noisy = ImageBatchDataset(sp, ds, batch_size=64, seed=0, shuffle=True,
                              augment=ImageAugmentConfig(rotate_180=0, depth_noise_std=0.002))
    diff = noisy[(0, 0)]["crop"].numpy() - a
    assert abs(diff.std() - 0.002) < 1e-4 and abs(diff.mean()) < 1e-4


def test_mirror_augmentation_flips_across_the_jaw_axis(data_root):
    ds = open_dataset(data_root)
    sp, _ = scan_image_split(ds, "train", LabelConfig())
    rot = ImageAugmentConfig(rotate_180=0.5)
    a = ImageBatchDataset(sp, ds, batch_size=64, seed=0, shuffle=True, augment=rot)[(0, 0)]["crop"].numpy()
    both = ImageBatchDataset(sp, ds, batch_size=64, seed=0, shuffle=True,
                             augment=ImageAugmentConfig(rotate_180=0.5, mirror=0.5))[(0, 0)]
    b = both["crop"].numpy()
    same = np.all(a == b, axis=(1, 2))
    mirrored = np.all(a[:, ::-1, :] == b, axis=(1, 2))  # rows flipped: the jaw axis (columns) stays in place
    assert np.all(same | mirrored) and 10 < mirrored.sum() < 54
    assert np.array_equal(both["y"].numpy(), ImageBatchDataset(sp, ds, batch_size=64, seed=0, shuffle=True,
                                                                augment=rot)[(0, 0)]["y"].numpy())
    with pytest.raises(ImageDataError, match="mirror"):
        ImageAugmentConfig(mirror=1.5)


def test_balanced_sampler_draws_classes_equally(data_root):
    ds = open_dataset(data_root)
    sp, _ = scan_image_split(ds, "train", LabelConfig())
    data = ImageBatchDataset(sp, ds, batch_size=sp.n, seed=0, shuffle=True, balance_sampling=True)
    assert sp.n_pos / sp.n < 0.45
    fracs = [data[(e, 0)]["y"].numpy().mean() for e in range(10)]
    assert abs(np.mean(fracs) - 0.5) < 0.03


def test_datamodule_pos_weight_and_errors(data_root, tmp_path):
    dm = ImageDataModule(ImageDataConfig(root=str(data_root)), batch_size=32, seed=0)
    dm.setup()
    sp = dm.train_split
    assert dm.pos_weight == pytest.approx((sp.n - sp.n_pos) / sp.n_pos)
    assert dm.summary()["val"]["objects"] == 1 and dm.summary()["val"]["source"] == "val"
    one_class = ImageDataConfig(root=str(data_root), label=LabelConfig(rules={"analytic/robust_epsilon": {">": 1}}))
    with pytest.raises(ValueError, match="only one class"):
        ImageDataModule(one_class, batch_size=32, seed=0).setup()
    bad = ImageDataConfig(root=str(data_root), label=LabelConfig(rules={"physics/nope": {">": 1}}))
    with pytest.raises(LabelError, match="physics/nope"):
        ImageDataModule(bad, batch_size=32, seed=0).setup()
    no_val = write_synthetic_image_dataset(tmp_path / "noval", splits=("train", "train", "test"))
    dm = ImageDataModule(ImageDataConfig(root=str(no_val)), batch_size=32, seed=0)
    dm.setup()
    assert dm.val_split is dm.train_split and dm.summary()["val"]["source"] == "train"


# ----------------------------------------------------------------------------------------------- training
def test_training_overfits_and_writes_outputs(run, data_root):
    cfg, best = run
    out = Path(cfg.out)
    assert best == str(out / "checkpoints" / "best.ckpt")
    assert (out / "checkpoints" / "last.ckpt").is_file() and (out / "logs" / "metrics.csv").is_file()
    saved = yaml.safe_load((out / "config.yaml").read_text())
    assert saved["data"]["root"] == str(data_root) and saved["kind"] == "gqcnn" and saved["seed"] == 7
    model = GQCNN.from_checkpoint(best)
    rows = _all_rows(data_root, "train")
    eps = rows["label/analytic/robust_epsilon"]
    keep = np.isfinite(eps)
    p = model.predict(rows["crop"][keep], rows["grasp_depth"][keep])
    train_acc = np.mean((p >= 0.5) == (eps[keep] > 0.00025))
    assert train_acc >= 0.98
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["final"]["val/acc"] >= 0.9 and metrics["epochs"] == 8
    assert metrics["data"]["train"]["kept"] == keep.sum()


def test_checkpoint_embeds_config_args_and_stats(run):
    cfg, best = run
    ckpt = torch.load(best, map_location="cpu", weights_only=True)
    meta = ckpt["graspq"]
    assert meta["kind"] == "gqcnn" and meta["config"]["seed"] == 7
    assert meta["config"]["data"]["label"]["rules"] == {"analytic/gfo_margin": {">=": 1.0}}
    assert meta["model_args"]["conv_channels"] == [8, 8, 16, 16]
    metrics = json.loads((Path(cfg.out) / "metrics.json").read_text())
    assert meta["stats"] == metrics["data"]["stats"]
    model = GQCNN.from_checkpoint(best)
    assert model.stats().to_dict() == meta["stats"]


def test_lightning_checkpoint_round_trip_is_bitwise(run, data_root, tmp_path):
    _, best = run
    model = GQCNN.from_checkpoint(best)
    module = GQCNNLitModule(model, rebuild=gqcnn_rebuild(), config={"x": 1})
    ckpt = {"state_dict": module.state_dict()}
    module.on_save_checkpoint(ckpt)
    torch.save(ckpt, tmp_path / "again.ckpt")
    rows = _all_rows(data_root, "test")
    a = model.predict(rows["crop"], rows["grasp_depth"])
    b = GQCNN.from_checkpoint(tmp_path / "again.ckpt").predict(rows["crop"], rows["grasp_depth"])
    assert a.dtype == b.dtype and np.array_equal(a, b)


def test_same_seed_gives_identical_metrics_and_weights(run, data_root, tmp_path):
    cfg_a, best_a = run
    best_b = train(_cfg(data_root, tmp_path / "run_b"))
    out_a = Path(cfg_a.out)
    ma = json.loads((out_a / "metrics.json").read_text())
    mb = json.loads((tmp_path / "run_b" / "metrics.json").read_text())
    assert ma["final"] == mb["final"] and ma["best_score"] == mb["best_score"]
    assert (out_a / "logs" / "metrics.csv").read_text() == (tmp_path / "run_b" / "logs" / "metrics.csv").read_text()
    sa = torch.load(best_a, weights_only=True)["state_dict"]
    sb = torch.load(best_b, weights_only=True)["state_dict"]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_fine_tune_starts_from_the_checkpoint_weights(run, data_root, tmp_path, capsys):
    _, best = run
    out = tmp_path / "ft"
    # lr 0: one epoch of fine-tuning keeps the loaded weights exactly
    train(_cfg(data_root, out, max_epochs=1, lr=0.0, init_from=best))
    src = torch.load(best, weights_only=True)["state_dict"]
    got = torch.load(out / "checkpoints" / "last.ckpt", weights_only=True)
    assert got["epoch"] == 0 and all(torch.equal(src[k], got["state_dict"][k]) for k in src)
    args = ["--config", "configs/train/gqcnn_tiny.yaml", f"data.root={data_root}", f"out={tmp_path / 'other'}",
            f"trainer.init_from={best}", "trainer.progress_bar=false", "model.conv_channels=[4,4,8,8]"]
    assert train_cli.main(args) == 2
    assert "its model arguments differ in ['conv_channels'" in capsys.readouterr().err


def test_train_cli_override_and_resume(data_root, tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["--config", "configs/train/gqcnn_tiny.yaml", f"data.root={data_root}", f"out={out}",
            "trainer.max_epochs=2", "trainer.threads=1", "trainer.progress_bar=false", "model.conv_channels=[4,4,8,8]"]
    assert train_cli.main(args) == 0
    assert "train.py: done:" in capsys.readouterr().out
    assert yaml.safe_load((out / "config.yaml").read_text())["model"]["conv_channels"] == [4, 4, 8, 8]
    step2 = torch.load(out / "checkpoints" / "last.ckpt", weights_only=True)["global_step"]
    # resume: the same run asked for one more epoch continues from last.ckpt
    assert train_cli.main(args[:-4] + ["trainer.max_epochs=3", "trainer.threads=1", "trainer.progress_bar=false",
                                       "model.conv_channels=[4,4,8,8]"]) == 0
    last = torch.load(out / "checkpoints" / "last.ckpt", weights_only=True)
    assert last["epoch"] == 2 and last["global_step"] == step2 * 3 // 2
    rows = list(csv.DictReader(open(out / "logs" / "metrics.csv")))  # the first run's rows are kept
    assert {int(r["epoch"]) for r in rows} == {0, 1, 2} and not list((out / "logs").glob("metrics.*.csv"))
    # errors are reported, not raised
    assert train_cli.main(["--config", "configs/train/gqcnn_tiny.yaml", f"data.root={tmp_path / 'none'}",
                           f"out={tmp_path / 'x'}"]) == 2
    assert "no manifest" in capsys.readouterr().err
    assert train_cli.main(["--config", "configs/train/gqcnn_tiny.yaml", "data.colour=1"]) == 2
    assert "unknown key(s) ['colour']" in capsys.readouterr().err


def test_read_shard_is_what_training_reads(data_root):
    """The synthetic helper writes the documented layout (dtypes and shapes) and checksums verify."""
    ds = open_dataset(data_root)
    rec = ds.shards("image", "train")[0]
    arrays = read_shard(data_root / rec.path, rec.sha256)
    assert arrays["crop"].dtype == np.float32 and arrays["crop"].shape == (64, 32, 32)
    assert arrays["grasp_depth"].shape == (64,) and arrays["object_index"].dtype == np.int32
    assert ds.label_keys("image") == ["label/analytic/epsilon", "label/analytic/gfo_margin",
                                      "label/analytic/robust_epsilon",
                                      "label/physics/success", "label/physics/success_rate"]
