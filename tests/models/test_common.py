"""The shared trainer (models.common.build_trainer): a resumed run appends to logs/metrics.csv."""

import csv

import lightning as L
import pytest
import torch
from torch.utils.data import DataLoader, TensorDataset

from models.common import TrainerConfig, build_trainer, resume_path


class _Line(L.LightningModule):
    def __init__(self) -> None:
        super().__init__()
        self.w = torch.nn.Linear(1, 1)

    def training_step(self, batch, batch_idx):
        x, y = batch
        loss = torch.nn.functional.mse_loss(self.w(x), y)
        self.log("train/loss", loss, on_step=False, on_epoch=True)
        return loss

    def validation_step(self, batch, batch_idx):
        x, y = batch
        self.log("val/loss", torch.nn.functional.mse_loss(self.w(x), y))

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def _fit(out, epochs: int, module: type[L.LightningModule] = _Line, rows: int = 16) -> None:
    torch.manual_seed(0)
    x = torch.linspace(0, 1, rows)[:, None]
    data = DataLoader(TensorDataset(x, 2 * x), batch_size=4)
    cfg = TrainerConfig(max_epochs=epochs, progress_bar=False, early_stopping_patience=0, log_every_n_steps=1)
    trainer, _ = build_trainer(cfg, out)
    trainer.fit(module(), train_dataloaders=data, val_dataloaders=data, ckpt_path=resume_path(cfg, out),
                weights_only=True)


def test_resume_appends_to_metrics_csv(tmp_path):
    _fit(tmp_path, 1)
    first = list(csv.DictReader(open(tmp_path / "logs" / "metrics.csv")))
    assert {int(r["epoch"]) for r in first} == {0}
    _fit(tmp_path, 2)  # resumes from last.ckpt and trains epoch 1 only
    rows = list(csv.DictReader(open(tmp_path / "logs" / "metrics.csv")))
    assert {int(r["epoch"]) for r in rows} == {0, 1}
    assert rows[: len(first)] == first  # the first run's rows are kept as they were
    assert sum(1 for r in rows if r.get("val/loss")) == 2  # one validation per epoch, none lost


class _Worsening(_Line):
    """Validation loss = the epoch number: the first epoch stays the best."""

    def validation_step(self, batch, batch_idx):
        self.log("val/loss", float(self.current_epoch))


def test_last_checkpoint_follows_every_epoch_not_only_the_best(tmp_path):
    _fit(tmp_path, 3, _Worsening, rows=8)
    ck = tmp_path / "checkpoints"
    assert torch.load(ck / "best.ckpt", weights_only=True)["epoch"] == 0
    last = torch.load(ck / "last.ckpt", weights_only=True)
    assert last["epoch"] == 2 and last["global_step"] == 6  # 2 steps per epoch
    _fit(tmp_path, 4, _Worsening, rows=8)  # resumes after epoch 2, not after the best (0): epoch 3 only
    rows = [r for r in csv.DictReader(open(tmp_path / "logs" / "metrics.csv")) if r.get("val/loss")]
    assert [int(r["epoch"]) for r in rows] == [0, 1, 2, 3]
    assert torch.load(ck / "best.ckpt", weights_only=True)["epoch"] == 0  # the restored best score still holds
    assert torch.load(ck / "last.ckpt", weights_only=True)["epoch"] == 3


class _Improving(_Line):
    """Validation loss = minus the epoch number: every epoch is a new best."""

    def validation_step(self, batch, batch_idx):
        self.log("val/loss", -float(self.current_epoch))


def test_last_checkpoint_carries_the_best_score_of_its_own_epoch(tmp_path):
    _fit(tmp_path, 3, _Improving, rows=8)
    states = torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=True)["callbacks"]
    best = [v for k, v in states.items() if "'monitor': 'val/loss'" in k]
    assert len(best) == 1 and float(best[0]["best_model_score"]) == -2.0  # written after the best callback


def test_resume_refuses_a_checkpoint_that_would_run_code(tmp_path):
    from models.checkpoint import CheckpointError
    from tests.models.planning.test_planner import write_malicious_checkpoint

    (tmp_path / "checkpoints").mkdir()
    write_malicious_checkpoint(tmp_path / "checkpoints" / "last.ckpt", tmp_path / "x")
    with pytest.raises(CheckpointError, match="last.ckpt: refused"):
        resume_path(TrainerConfig(), tmp_path)
    assert not (tmp_path / "x").exists()
    assert resume_path(TrainerConfig(resume=False), tmp_path) is None



def _evaluator_checkpoint(path, cfg, seed: int):
    from models.sixdof.train_evaluator import Config, EvaluatorModule
    from tests.models.planning.test_planner import _save_module_checkpoint

    torch.manual_seed(seed)
    module = EvaluatorModule(Config(model=cfg), cfg)
    _save_module_checkpoint(module, path)
    return module


def test_warm_start_loads_the_weights_of_the_same_architecture(tmp_path):
    from dataset_gen.config import to_dict
    from models.common import warm_start
    from tests.models.sixdof.test_grasp_frame import TINY

    src = _evaluator_checkpoint(tmp_path / "ev.ckpt", TINY, seed=1)
    fresh = _evaluator_checkpoint(tmp_path / "other.ckpt", TINY, seed=2)
    key = next(iter(src.state_dict()))
    assert not torch.equal(src.state_dict()[key], fresh.state_dict()[key])
    cfg = TrainerConfig(init_from=str(tmp_path / "ev.ckpt"))
    assert warm_start(fresh, cfg, tmp_path / "run", kind="evaluator", model_args=to_dict(TINY)) == cfg.init_from
    assert all(torch.equal(v, fresh.state_dict()[k]) for k, v in src.state_dict().items())
    assert warm_start(fresh, TrainerConfig(), tmp_path / "run", kind="evaluator", model_args=to_dict(TINY)) is None
    (tmp_path / "run" / "checkpoints").mkdir(parents=True)  # a run that resumes is not warm-started again
    torch.save({"state_dict": {}}, tmp_path / "run" / "checkpoints" / "last.ckpt")
    assert warm_start(fresh, cfg, tmp_path / "run", kind="evaluator", model_args=to_dict(TINY)) is None


def test_warm_start_refuses_another_kind_or_architecture(tmp_path):
    import dataclasses

    from dataset_gen.config import to_dict
    from models.checkpoint import CheckpointError
    from models.common import warm_start
    from tests.models.sixdof.test_grasp_frame import TINY

    module = _evaluator_checkpoint(tmp_path / "ev.ckpt", TINY, seed=1)
    cfg = TrainerConfig(init_from=str(tmp_path / "ev.ckpt"))
    with pytest.raises(CheckpointError, match="trainer.init_from: .*'evaluator' model, expected one of \\['vae'\\]"):
        warm_start(module, cfg, tmp_path / "run", kind="vae", model_args=to_dict(TINY))
    wider = dataclasses.replace(TINY, head=(16, 16))
    with pytest.raises(CheckpointError, match=r"init_from .*ev.ckpt: its model arguments differ in \['head'\]"):
        warm_start(module, cfg, tmp_path / "run", kind="evaluator", model_args=to_dict(wider))
    with pytest.raises(CheckpointError, match="trainer.init_from: .*none.ckpt: checkpoint not found"):
        warm_start(module, TrainerConfig(init_from=str(tmp_path / "none.ckpt")), tmp_path / "run",
                   kind="evaluator", model_args=to_dict(TINY))


def test_warm_start_reads_a_nested_field_newer_than_the_checkpoint_as_its_default(tmp_path):
    """The shipped evaluator predates ``GripperSpec.working_force``: its model arguments' gripper lacks the key, which
    then reads as the field's default (20 N), at any depth; any other value is still a difference, named by path."""
    import dataclasses
    from types import SimpleNamespace

    from dataset_gen.config import to_dict
    from models.checkpoint import CheckpointError
    from models.common import _model_config_class, warm_start, with_defaults
    from models.gqcnn.net import GQCNNConfig
    from models.sixdof.evaluator import EvaluatorModelConfig
    from tests.models.sixdof.test_grasp_frame import TINY

    src = _evaluator_checkpoint(tmp_path / "ev.ckpt", TINY, seed=1)
    raw = torch.load(tmp_path / "ev.ckpt", weights_only=True)
    del raw["graspq"]["model_args"]["gripper"]["working_force"]  # as a checkpoint written before the field
    del raw["graspq"]["model_args"]["merge"]  # and a top-level key (TINY leaves it at its default)
    torch.save(raw, tmp_path / "old.ckpt")
    old = with_defaults(raw["graspq"]["model_args"], EvaluatorModelConfig)
    assert old["gripper"]["working_force"] == 20.0 and old["merge"] == EvaluatorModelConfig().merge
    assert old == to_dict(TINY)  # exactly what inference's from_dict rebuilds
    fresh = _evaluator_checkpoint(tmp_path / "other.ckpt", TINY, seed=2)
    cfg = TrainerConfig(init_from=str(tmp_path / "old.ckpt"))
    assert warm_start(fresh, cfg, tmp_path / "run", kind="evaluator", model_args=to_dict(TINY)) == cfg.init_from
    assert all(torch.equal(v, fresh.state_dict()[k]) for k, v in src.state_dict().items())  # the weights loaded
    pressed = dataclasses.replace(TINY, gripper=dataclasses.replace(TINY.gripper, working_force=5.0))
    with pytest.raises(CheckpointError, match=r"differ in \['gripper.working_force'\]"):
        warm_start(fresh, cfg, tmp_path / "run", kind="evaluator", model_args=to_dict(pressed))
    assert with_defaults([1, 2], EvaluatorModelConfig) == [1, 2] and with_defaults({"a": 1}, None) == {"a": 1}
    assert with_defaults({"x": {"a": 1}}, dict[str, EvaluatorModelConfig]) == {"x": {"a": 1}}  # containers: as is
    assert _model_config_class(SimpleNamespace(model=SimpleNamespace(cfg=GQCNNConfig()))) is GQCNNConfig  # GQ-CNN
    assert _model_config_class(fresh) is EvaluatorModelConfig and _model_config_class(object()) is None


def test_warm_start_grows_a_zero_read_out_beside_the_evaluator_head(tmp_path):
    import dataclasses

    from dataset_gen.config import to_dict
    from models.checkpoint import CheckpointError
    from models.common import warm_start
    from models.sixdof.train_evaluator import Config, EvaluatorModule
    from tests.models.sixdof.test_grasp_frame import TINY

    src = _evaluator_checkpoint(tmp_path / "ev.ckpt", TINY, seed=1)
    skip = dataclasses.replace(TINY, head_skip=True)
    torch.manual_seed(2)
    grown = EvaluatorModule(Config(model=skip), skip)
    cfg = TrainerConfig(init_from=str(tmp_path / "ev.ckpt"))
    assert warm_start(grown, cfg, tmp_path / "run", kind="evaluator", model_args=to_dict(skip)) == cfg.init_from
    assert all(torch.equal(v, grown.state_dict()[k]) for k, v in src.state_dict().items())
    assert torch.count_nonzero(grown.model.skip.weight) == 0  # starts with the checkpoint's scores
    pts = torch.randn(1, 64, 3) * 0.03
    R = torch.eye(3).expand(1, 5, 3, 3).contiguous()
    t = torch.randn(1, 5, 3) * 0.01
    assert torch.equal(grown.model(pts, R, t), src.model(pts, R, t))
    # the other way round (dropping a read-out) and any other change are still refused
    _save = __import__("tests.models.planning.test_planner", fromlist=["x"])._save_module_checkpoint
    _save(grown, tmp_path / "grown.ckpt")
    with pytest.raises(CheckpointError, match=r"differ in \['head_skip'\]"):
        warm_start(src, TrainerConfig(init_from=str(tmp_path / "grown.ckpt")), tmp_path / "run2", kind="evaluator",
                   model_args=to_dict(TINY))
    with pytest.raises(CheckpointError, match=r"differ in \['head'\]"):
        warm_start(grown, cfg, tmp_path / "run3", kind="evaluator",
                   model_args=to_dict(dataclasses.replace(skip, head=(16, 16))))


def test_a_resumed_run_must_keep_its_config(tmp_path):
    """Resuming another config would silently continue (or, finished, return) the old run: refused by key."""
    import dataclasses

    import yaml

    from models.common import prepare_run

    @dataclasses.dataclass(frozen=True)
    class Run:
        out: str
        seed: int = 0
        max_minutes: float = 0.0
        sizes: tuple[int, ...] = (1, 2)
        trainer: TrainerConfig = TrainerConfig()

    out = tmp_path / "run"
    assert prepare_run(Run(str(out)), out) == out
    assert yaml.safe_load((out / "config.yaml").read_text())["seed"] == 0
    assert (out / "environment.json").is_file()  # recorded at the start: a run killed part-way names its machine
    prepare_run(Run(str(out), seed=1), out)  # nothing to resume yet: a new config is fine
    (out / "checkpoints").mkdir()
    (out / "checkpoints" / "last.ckpt").write_bytes(b"")
    prepare_run(Run(str(out), seed=1, max_minutes=5.0, trainer=TrainerConfig(max_epochs=30)), out)  # longer: ok
    with pytest.raises(ValueError, match=r"holds a run of another config \(seed: 1 -> 2\).*trainer.resume=false"):
        prepare_run(Run(str(out), seed=2), out)
    with pytest.raises(ValueError, match=r"trainer.lr: 0.001 -> 0.01"):
        prepare_run(Run(str(out), seed=1, trainer=TrainerConfig(lr=0.01)), out)
    prepare_run(Run(str(out), seed=2, trainer=TrainerConfig(resume=False)), out)  # starting over: allowed, and ...
    assert not (out / "checkpoints").exists() and (out / "checkpoints.previous" / "last.ckpt").is_file()
    (out / "checkpoints").mkdir()  # ... the old run cannot be resumed by a later plain rerun
    (out / "checkpoints" / "last.ckpt").write_bytes(b"")
    prepare_run(Run(str(out), seed=2, trainer=TrainerConfig(init_from="other.ckpt")), out)  # ignored on resume
    saved = yaml.safe_load((out / "config.yaml").read_text())
    del saved["sizes"]  # a key added to the config since that run was saved: its default is no change
    (out / "config.yaml").write_text(yaml.safe_dump(saved))
    prepare_run(Run(str(out), seed=2), out)
