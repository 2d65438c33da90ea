"""Train a GQ-CNN on a dataset's image shards: ``python train.py --config configs/train/gqcnn.yaml``.

Components vs module (lightning-hydra-template): :class:`models.gqcnn.net.GQCNN` is a plain ``nn.Module``;
:class:`GQCNNLitModule` receives it and owns the loss, metrics and optimiser. Every checkpoint (best and last)
embeds the full config, the model arguments and the normalisation statistics (``graspq`` entry), so
``GQCNN.from_checkpoint(path)`` rebuilds the model from the file alone.

Outputs under ``out``: ``config.yaml`` (the resolved config), ``checkpoints/{best,last}.ckpt``,
``logs/metrics.csv`` (CSV logger; a resumed run appends its rows) and
``metrics.json`` (final metrics, data summary, timing).
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from typing import Literal

import lightning as L
import torch
import torch.nn.functional as F

from dataset_gen.config import to_dict
from models.checkpoint import attach_metadata
from models.common import (
    TrainerConfig,
    build_trainer,
    check_task_config,
    keep_freed_memory,
    prepare_run,
    resume_path,
    seed_everything,
    set_threads,
    time_limit_callbacks,
    warm_start,
)
from models.gqcnn.data import ImageDataConfig, ImageDataModule
from models.gqcnn.net import GQCNN, KIND, GQCNNConfig
from models.metrics import expected_calibration_error, roc_auc
from models.report import json_safe

__all__ = ["Config", "GQCNNLitModule", "train"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Config:
    """The whole GQ-CNN training config (``configs/train/gqcnn*.yaml``).

    Attributes:
        kind: Always ``gqcnn`` (picks this module in ``train.py``).
        out: Run folder (checkpoints, logs, config.yaml, metrics.json).
        seed: Seed of weight init, batch order and augmentation.
        data: Dataset, label definition, balance, augmentation, caching.
        model: Network size and input normalisation.
        trainer: Epochs, batch size, learning rate, early stopping, threads, resume.
        max_minutes: Wall-clock limit of the fit in minutes (0: none); stops at the end of a batch.
    """

    kind: Literal["gqcnn"] = "gqcnn"
    out: str = "runs/gqcnn"
    seed: int = 0
    data: ImageDataConfig = field(default_factory=ImageDataConfig)
    model: GQCNNConfig = field(default_factory=GQCNNConfig)
    trainer: TrainerConfig = field(default_factory=lambda: TrainerConfig(monitor="val/loss"))
    max_minutes: float = 0.0

    def __post_init__(self) -> None:
        check_task_config(self, ("val/loss", "val/acc", "val/auc", "val/ece"))


class GQCNNLitModule(L.LightningModule):
    """Binary cross-entropy training of a :class:`GQCNN` on ``{"crop", "depth", "y"}`` batches.

    Logs ``{train,val}/loss`` and ``{train,val}/acc`` (threshold 0.5) and, per validation epoch, ``val/auc`` and
    ``val/ece``.
    """

    def __init__(self, model: GQCNN, *, rebuild: dict, lr: float = 1e-3, weight_decay: float = 0.0,
                 pos_weight: float = 1.0, config: dict | None = None) -> None:
        super().__init__()
        self.save_hyperparameters(ignore=["model", "rebuild"])
        self.model = model
        self.rebuild = rebuild  # gripper, label, inputs, dataset (ImageDataModule.rebuild_metadata)
        self._val_prob: list[torch.Tensor] = []
        self._val_y: list[torch.Tensor] = []

    def forward(self, crop: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        return self.model(crop, depth)

    def _common_step(self, batch: dict[str, torch.Tensor], stage: str) -> tuple[torch.Tensor, torch.Tensor]:
        y = batch["y"]
        logits = self.model(batch["crop"], batch["depth"])
        pos_weight = torch.tensor(self.hparams.pos_weight, dtype=logits.dtype)
        loss = F.binary_cross_entropy_with_logits(logits, y, pos_weight=pos_weight)
        acc = ((logits >= 0) == (y > 0.5)).float().mean()
        n = int(y.shape[0])
        self.log(f"{stage}/loss", loss, on_step=stage == "train", on_epoch=True, prog_bar=True, batch_size=n)
        self.log(f"{stage}/acc", acc, on_step=False, on_epoch=True, prog_bar=stage == "val", batch_size=n)
        return loss, logits

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        return self._common_step(batch, "train")[0]

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        _, logits = self._common_step(batch, "val")
        self._val_prob.append(torch.sigmoid(logits).detach())
        self._val_y.append(batch["y"])

    def on_validation_epoch_end(self) -> None:
        if not self._val_prob:
            return
        prob = torch.cat(self._val_prob).double().numpy()
        y = torch.cat(self._val_y).numpy() > 0.5
        self._val_prob.clear()
        self._val_y.clear()
        self.log("val/auc", roc_auc(y, prob), prog_bar=True)  # NaN (not 0.5) when val holds one class only
        self.log("val/ece", expected_calibration_error(y, prob))

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.AdamW(self.model.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay)

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        attach_metadata(checkpoint, kind=KIND, config=self.hparams.config or {}, model_args=self.model.model_args(),
                        stats=self.model.stats().to_dict(), **self.rebuild)


def train(cfg: Config) -> str:
    """Fit a GQ-CNN as configured; returns the path of the best checkpoint (by ``trainer.monitor``).

    Resumes from ``<out>/checkpoints/last.ckpt`` when ``trainer.resume`` and it exists.

    Raises:
        models.gqcnn.data.ImageDataError, models.label_rules.LabelError, dataset_gen.job.storage.StorageError:
            unusable data.
    """
    out = prepare_run(cfg, cfg.out)
    set_threads(cfg.trainer.threads)
    keep_freed_memory()  # the steps reuse their large tensors instead of page-faulting them in anew
    seed_everything(cfg.seed)
    t0 = time.perf_counter()
    dm = ImageDataModule(cfg.data, batch_size=cfg.trainer.batch_size, seed=cfg.seed,
                         normalisation=cfg.model.normalisation, im_size=cfg.model.im_size)
    dm.setup("fit")
    summary = dm.summary()
    log.info("gqcnn data: train %s, val %s", summary["train"], summary["val"])
    model = GQCNN(cfg.model)
    model.set_stats(dm.stats)
    module = GQCNNLitModule(model, rebuild=dm.rebuild_metadata(), lr=cfg.trainer.lr,
                            weight_decay=cfg.trainer.weight_decay, pos_weight=dm.pos_weight, config=to_dict(cfg))
    trainer, ckpt = build_trainer(cfg.trainer, out, extra_callbacks=time_limit_callbacks(cfg.max_minutes))
    resume = resume_path(cfg.trainer, out)
    if not resume and warm_start(module, cfg.trainer, out, kind=KIND, model_args=model.model_args()):
        log.info("fine-tuning from the weights of %s", cfg.trainer.init_from)
    t_fit = time.perf_counter()
    trainer.fit(module, datamodule=dm, ckpt_path=resume, weights_only=True)  # resuming never runs code
    fit_s = time.perf_counter() - t_fit
    best = ckpt.best_model_path or str(out / "checkpoints" / "last.ckpt")
    metrics = {
        "best_checkpoint": best,
        "monitor": cfg.trainer.monitor,
        "best_score": json_safe(ckpt.best_model_score) if ckpt.best_model_score is not None else None,
        "epochs": int(trainer.current_epoch),
        "global_step": int(trainer.global_step),
        "final": {k: json_safe(v) for k, v in sorted(trainer.callback_metrics.items())},
        "data": summary,
        "timing": {"setup_s": t_fit - t0, "fit_s": fit_s,
                   "train_crops_per_s": trainer.global_step * cfg.trainer.batch_size / fit_s if fit_s else None},
    }
    (out / "metrics.json").write_text(json.dumps(json_safe(metrics), indent=2, sort_keys=True) + "\n")
    return best
