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


def _fit(out, epochs: int) -> None:
    torch.manual_seed(0)
    x = torch.linspace(0, 1, 16)[:, None]
    data = DataLoader(TensorDataset(x, 2 * x), batch_size=4)
    cfg = TrainerConfig(max_epochs=epochs, progress_bar=False, early_stopping_patience=0, log_every_n_steps=1)
    trainer, _ = build_trainer(cfg, out)
    trainer.fit(_Line(), train_dataloaders=data, val_dataloaders=data, ckpt_path=resume_path(cfg, out),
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


def test_resume_refuses_a_checkpoint_that_would_run_code(tmp_path):
    from models.checkpoint import CheckpointError
    from tests.models.planning.test_planner import write_malicious_checkpoint

    (tmp_path / "checkpoints").mkdir()
    write_malicious_checkpoint(tmp_path / "checkpoints" / "last.ckpt", tmp_path / "x")
    with pytest.raises(CheckpointError, match="last.ckpt: refused"):
        resume_path(TrainerConfig(), tmp_path)
    assert not (tmp_path / "x").exists()
    assert resume_path(TrainerConfig(resume=False), tmp_path) is None

