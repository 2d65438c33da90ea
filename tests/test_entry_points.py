"""train.py / eval.py: dispatch by kind, one-line errors, non-zero exit codes."""

import eval as eval_cli
import train as train_cli


def test_missing_config_and_unknown_kind(tmp_path, capsys):
    assert train_cli.main(["--config", str(tmp_path / "nope.yaml")]) == 2
    assert "config file not found" in capsys.readouterr().err
    cfg = tmp_path / "c.yaml"
    cfg.write_text("kind: resnet\n")
    assert train_cli.main(["--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "unknown or missing 'kind' 'resnet'" in err and "evaluator" in err and "gqcnn" in err
    assert eval_cli.main(["--config", str(cfg)]) == 2
    assert "policy" in capsys.readouterr().err


def test_unknown_keys_and_bad_overrides_name_the_file(capsys):
    assert eval_cli.main(["--config", "configs/eval/gqcnn_tiny.yaml", "bogus=1"]) == 2
    err = capsys.readouterr().err
    assert "configs/eval/gqcnn_tiny.yaml" in err and "unknown key(s) ['bogus']" in err
    assert train_cli.main(["--config", "configs/train/gqcnn_tiny.yaml", "trainer.max_epochs=many"]) == 2
    assert "trainer.max_epochs: expected an integer" in capsys.readouterr().err


def test_every_shipped_config_parses():
    """Each config under configs/ builds its typed Config (unknown keys would fail here)."""
    from pathlib import Path

    from dataset_gen.config import from_dict, load_yaml
    from dataset_gen.job.pipeline import DatasetConfig
    from models.registry import EVAL_TASKS, TRAIN_TASKS, task_module

    for path in sorted(Path("configs/dataset").glob("*.yaml")):
        data = load_yaml(path)
        if data.get("kind") == "onpolicy":  # the on-policy mining job (python -m models.sixdof.onpolicy)
            from models.sixdof.onpolicy import Config as OnPolicyConfig

            from_dict(OnPolicyConfig, data, where=str(path))
        else:
            from_dict(DatasetConfig, data, where=str(path))
    for table, folder in ((TRAIN_TASKS, "train"), (EVAL_TASKS, "eval")):
        for path in sorted(Path(f"configs/{folder}").glob("*.yaml")):
            data = load_yaml(path)
            from_dict(task_module(table, data.get("kind"), str(path)).Config, data, where=str(path))


def test_out_of_range_training_and_eval_values_name_the_field(capsys):
    """Values Lightning or numpy would trip over deep inside (a traceback) are refused up front, by field."""
    cases = [
        (train_cli, "configs/train/gqcnn_tiny.yaml", "trainer.batch_size=0", "batch_size: expected >= 1, got 0"),
        (train_cli, "configs/train/gqcnn_tiny.yaml", "trainer.monitor_mode=best", "monitor_mode: expected 'min'"),
        (train_cli, "configs/train/gqcnn_tiny.yaml", "trainer.monitor=val/nosuch",
         "trainer.monitor: 'val/nosuch' is not logged by this model; expected one of ['val/loss'"),
        (train_cli, "configs/train/vae_tiny.yaml", "trainer.lr=-1", "lr: expected a finite number >= 0, got -1.0"),
        (train_cli, "configs/train/evaluator_tiny.yaml", "max_minutes=-2", "max_minutes: expected >= 0"),
        (train_cli, "configs/train/vae_tiny.yaml", "prior_samples=0", "prior_samples: expected >= 1, got 0"),
        (eval_cli, "configs/eval/gqcnn_tiny.yaml", "threshold=2", "threshold: expected a probability in [0, 1], got 2"),
        (eval_cli, "configs/eval/gqcnn_tiny.yaml", "reliability_bins=-3", "reliability_bins: expected >= 1, got -3"),
    ]
    for cli, config, override, expected in cases:
        assert cli.main(["--config", config, override, "out=/nonexistent/never_written"]) == 2, override
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and config in err and expected in err, (override, err)


def test_dataset_job_refuses_an_empty_config(tmp_path, capsys):
    from dataset_gen.__main__ import main

    (tmp_path / "empty.yaml").write_text("# nothing\n")
    assert main(["--config", str(tmp_path / "empty.yaml"), "--out", str(tmp_path / "d")]) == 2
    assert "empty.yaml: the config is empty" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_out_of_range_dataset_values_name_the_field():
    import pytest

    from dataset_gen.config import ConfigError, from_dict
    from dataset_gen.job.pipeline import DatasetConfig
    from dataset_gen.objects import ObjectLoadError

    cases = {
        "shard_size": ({"shard_size": 0}, "shard_size >= 1"),
        "max_poses": ({"max_poses": -1}, "max_poses >= 1"),
        "crop": ({"image": {"crop_size": -96}}, "image: crop_size >= 1"),
        "points": ({"cloud": {"num_points": 0}}, "cloud: num_points >= 1"),
        "size": ({"objects": {"size_range": [0.2, 0.1]}}, r"objects.size_range: expected \[min, max\]"),
        "friction": ({"analytic": {"friction": float("inf")}}, "analytic.friction: expected a finite number"),
        "budget": ({"physics_labels": {"max_grasps": -1}}, "physics_labels.max_grasps: expected >= 0"),
    }
    for data, expected in cases.values():
        with pytest.raises((ConfigError, ObjectLoadError), match=expected):
            from_dict(DatasetConfig, data, where="d.yaml")
