"""Train the 6-DoF grasp VAE: ``python train.py --config configs/train/vae.yaml``.

Loss per grasp: flip-invariant control-point L1 between the reconstruction and the grasp (in units of
``model.length_scale``, control points at the predicted and true widths) plus an annealed KL weight times
KL(q(z | cloud, grasp) || N(0, I)). Validation reports the reconstruction through the posterior mean
(``val/recon``), the KL, ``val/loss = val/recon + kl.weight * val/kl`` (the monitored metric) and
``val/prior_min_cp``: for each held-out positive, the control-point L1 to the nearest of ``prior_samples`` grasps
decoded from the prior (how well sampling covers the positives).

Outputs under ``out``: ``config.yaml`` (resolved), ``checkpoints/best.ckpt`` and ``last.ckpt`` (with the config,
model args and normalisation, see :mod:`models.checkpoint`), ``logs/metrics.csv``.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import torch

from dataset_gen.config import to_dict
from dataset_gen.gripper import GripperSpec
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
from models.sixdof.data import CloudDataConfig, CloudDataModule
from models.sixdof.losses import KLSchedule, grasp_control_point_l1, kl_divergence, kl_weight
from models.sixdof.module import CloudTaskModule, cloud_stats
from models.sixdof.vae import GraspVAE, VAEModelConfig

log = logging.getLogger(__name__)

__all__ = ["Config", "train", "VAEModule", "run_training", "cloud_stats"]


@dataclass(frozen=True)
class Config:
    """Whole config of a VAE training run.

    Attributes:
        kind: Always "vae".
        out: Output folder.
        seed: Seed of weights, batches and augmentation.
        data: Cloud dataset options (``data.label`` picks the positives).
        model: Architecture (``max_width`` is taken from ``gripper``).
        gripper: Gripper geometry (control points, width range).
        kl: KL weight schedule.
        prior_samples: Prior samples per validation cloud for ``val/prior_min_cp``.
        trainer: Shared trainer settings (``batch_size`` counts clouds; grasps per batch are
            ``batch_size * data.grasps_per_cloud``).
        max_minutes: Wall-clock limit of the fit in minutes (0: none); the best checkpoint so far is kept.
    """

    kind: Literal["vae"] = "vae"
    out: str = "runs/vae"
    seed: int = 0
    data: CloudDataConfig = field(default_factory=CloudDataConfig)
    model: VAEModelConfig = field(default_factory=VAEModelConfig)
    gripper: GripperSpec = field(default_factory=GripperSpec)
    kl: KLSchedule = field(default_factory=KLSchedule)
    prior_samples: int = 32
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    max_minutes: float = 0.0

    def __post_init__(self) -> None:
        check_task_config(self, ("val/loss", "val/recon", "val/kl", "val/prior_min_cp"))
        if self.prior_samples < 1:
            raise ValueError(f"prior_samples: expected >= 1, got {self.prior_samples}")


class VAEModule(CloudTaskModule):
    """LightningModule around :class:`GraspVAE` (``model_cfg`` already carries the gripper's ``max_width``)."""

    KIND = "vae"

    def __init__(self, cfg: Config, model_cfg: VAEModelConfig) -> None:
        super().__init__(cfg, model_cfg)
        self.model = GraspVAE(model_cfg)

    def _losses(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        out = self.model(batch["points"], batch["R"], batch["t"], batch["width"])
        recon = grasp_control_point_l1(out["R"], out["t"], batch["R"], batch["t"], self.cfg.gripper, out["width"],
                                       batch["width"], scale=self.model_cfg.length_scale).mean()
        return {"recon": recon, "kl": kl_divergence(out["mu"], out["logvar"]).mean()}

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        parts = self._losses(batch)
        w = kl_weight(self.global_step, self.cfg.kl)
        loss = parts["recon"] + w * parts["kl"]
        n = batch["points"].shape[0]
        self.log_dict({"train/loss": loss, "train/recon": parts["recon"], "train/kl": parts["kl"],
                       "train/kl_weight": w}, batch_size=n)
        self.log("loss", loss, prog_bar=True, logger=False, batch_size=n)
        return loss

    def prior_min_cp(self, batch: dict[str, torch.Tensor], num: int, seed: int) -> torch.Tensor:
        """Per positive (B, S): control-point L1 to the nearest of ``num`` grasps decoded from the prior."""
        B, S = batch["t"].shape[:2]
        z = self.model.sample_prior(B, num, torch.Generator().manual_seed(seed))
        R, t, w = self.model.decode(self.model.prepare_decoder(batch["points"]), z)  # (B, K, ...)
        K = num
        d = grasp_control_point_l1(
            R.unsqueeze(1).expand(B, S, K, 3, 3), t.unsqueeze(1).expand(B, S, K, 3),
            batch["R"].unsqueeze(2).expand(B, S, K, 3, 3), batch["t"].unsqueeze(2).expand(B, S, K, 3),
            self.cfg.gripper, w.unsqueeze(1).expand(B, S, K), batch["width"].unsqueeze(2).expand(B, S, K),
            scale=self.model_cfg.length_scale)
        return d.min(dim=-1).values

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        parts = self._losses(batch)
        cover = self.prior_min_cp(batch, self.cfg.prior_samples, self.cfg.seed + batch_idx)
        self.log_dict({"val/loss": parts["recon"] + self.cfg.kl.weight * parts["kl"], "val/recon": parts["recon"],
                       "val/kl": parts["kl"], "val/prior_min_cp": cover.mean()},
                      batch_size=batch["points"].shape[0], prog_bar=True)


def run_training(module, datamodule: CloudDataModule, trainer_cfg: TrainerConfig, out: Path,
                 max_minutes: float = 0.0) -> str:
    """Fit ``module`` (resuming from ``out/checkpoints/last.ckpt`` when configured, stopping after ``max_minutes``
    when > 0) and return the best checkpoint."""
    module.use_data(datamodule)
    trainer, ckpt = build_trainer(trainer_cfg, out, extra_callbacks=time_limit_callbacks(max_minutes))
    resume = resume_path(trainer_cfg, out)
    if resume:
        log.info("resuming from %s", resume)
    elif warm_start(module, trainer_cfg, out, kind=module.KIND, model_args=to_dict(module.model_cfg)):
        log.info("fine-tuning from the weights of %s", trainer_cfg.init_from)
    trainer.fit(module, train_dataloaders=datamodule.train_dataloader(), val_dataloaders=datamodule.val_dataloader(),
                ckpt_path=resume, weights_only=True)  # resuming never runs code
    best = ckpt.best_model_path
    if not best:
        best = str(out / "checkpoints" / "last.ckpt")
        trainer.save_checkpoint(best)
    return str(best)


def train(cfg: Config) -> str:
    """Train the VAE and return the path of the best checkpoint."""
    set_threads(cfg.trainer.threads)
    keep_freed_memory()  # the steps reuse their large tensors instead of page-faulting them in anew
    seed_everything(cfg.seed)
    out = prepare_run(cfg, cfg.out)
    model_cfg = dataclasses.replace(cfg.model, max_width=cfg.gripper.max_opening)
    dm = CloudDataModule(cfg.data, "vae", cfg.gripper, cfg.seed, cfg.trainer.batch_size)
    log.info("vae: %d train / %d val views", len(dm.train_set.views), len(dm.val_set.views))
    return run_training(VAEModule(cfg, model_cfg), dm, cfg.trainer, out, cfg.max_minutes)
