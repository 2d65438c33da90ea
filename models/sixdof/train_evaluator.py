"""Train the grasp evaluator P(success | cloud, grasp): ``python train.py --config configs/train/evaluator.yaml``.

Binary cross-entropy on items of labelled positives, labelled negatives and hard negatives (perturbed positives,
see :mod:`models.sixdof.data`). Logged: ``train/loss``, ``train/acc``; ``val/loss`` (monitored), ``val/acc``,
``val/acc_hard`` (accuracy on hard negatives), ``val/auc`` (ROC-AUC over the whole validation set, NaN when one
class is absent). Outputs as in :mod:`models.sixdof.train_vae`.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F

from dataset_gen.gripper import GripperSpec
from models.common import TrainerConfig, check_task_config, keep_freed_memory, prepare_run, seed_everything, set_threads
from models.metrics import roc_auc
from models.sixdof.data import KIND_HARD_NEGATIVE, CloudDataConfig, CloudDataModule
from models.sixdof.evaluator import EvaluatorModelConfig, build_evaluator
from models.sixdof.module import CloudTaskModule
from models.sixdof.train_vae import run_training

log = logging.getLogger(__name__)

__all__ = ["Config", "train", "EvaluatorModule"]


@dataclass(frozen=True)
class Config:
    """Whole config of an evaluator training run.

    Attributes:
        kind: Always "evaluator".
        out: Output folder.
        seed: Seed of weights, batches, hard negatives and augmentation.
        data: Cloud dataset options (``data.label`` defines success; hard-negative settings).
        model: Architecture (its ``gripper`` is replaced by ``gripper``).
        gripper: Gripper geometry.
        trainer: Shared trainer settings (``batch_size`` counts clouds).
        max_minutes: Wall-clock limit of the fit in minutes (0: none); the best checkpoint so far is kept.
    """

    kind: Literal["evaluator"] = "evaluator"
    out: str = "runs/evaluator"
    seed: int = 0
    data: CloudDataConfig = field(default_factory=CloudDataConfig)
    model: EvaluatorModelConfig = field(default_factory=EvaluatorModelConfig)
    gripper: GripperSpec = field(default_factory=GripperSpec)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    max_minutes: float = 0.0

    def __post_init__(self) -> None:
        check_task_config(self, ("val/loss", "val/acc", "val/acc_hard", "val/auc"))


class EvaluatorModule(CloudTaskModule):
    """LightningModule around an evaluator of ``model.arch`` (:func:`build_evaluator`)."""

    KIND = "evaluator"
    WARM_START_ADDITIONS = {"head_skip": "model.skip."}  # models.common.warm_start: zero-initialised read-out

    def __init__(self, cfg: Config, model_cfg: EvaluatorModelConfig) -> None:
        super().__init__(cfg, model_cfg)
        self.model = build_evaluator(model_cfg)
        self._val: list[tuple[np.ndarray, np.ndarray]] = []

    def _step(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        logits = self.model(batch["points"], batch["R"], batch["t"])
        return F.binary_cross_entropy_with_logits(logits, batch["label"]), logits

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        loss, logits = self._step(batch)
        acc = ((logits > 0).float() == batch["label"]).float().mean()
        n = batch["points"].shape[0]
        self.log_dict({"train/loss": loss, "train/acc": acc}, batch_size=n)
        self.log("loss", loss, prog_bar=True, logger=False, batch_size=n)
        return loss

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        loss, logits = self._step(batch)
        correct = (logits > 0).float() == batch["label"]
        hard = batch["kind"] == KIND_HARD_NEGATIVE
        n = batch["points"].shape[0]
        self.log_dict({"val/loss": loss, "val/acc": correct.float().mean()}, batch_size=n, prog_bar=True)
        if hard.any():
            self.log("val/acc_hard", correct[hard].float().mean(), batch_size=int(hard.sum()))
        self._val.append((batch["label"].reshape(-1).numpy(), logits.reshape(-1).numpy()))

    def on_validation_epoch_end(self) -> None:
        if self._val:
            y = np.concatenate([v[0] for v in self._val]) > 0.5
            s = np.concatenate([v[1] for v in self._val])
            self.log("val/auc", roc_auc(y, s))
        self._val.clear()


def train(cfg: Config) -> str:
    """Train the evaluator and return the path of the best checkpoint."""
    set_threads(cfg.trainer.threads)
    keep_freed_memory()  # the steps reuse their large tensors instead of page-faulting them in anew
    seed_everything(cfg.seed)
    out = prepare_run(cfg, cfg.out)
    model_cfg = dataclasses.replace(cfg.model, gripper=cfg.gripper)
    dm = CloudDataModule(cfg.data, "evaluator", cfg.gripper, cfg.seed, cfg.trainer.batch_size)
    log.info("evaluator: %d train / %d val views", len(dm.train_set.views), len(dm.val_set.views))
    return run_training(EvaluatorModule(cfg, model_cfg), dm, cfg.trainer, out, cfg.max_minutes)
