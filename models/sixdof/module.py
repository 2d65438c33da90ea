"""What the VAE and evaluator LightningModules share: per-epoch data seeding, AdamW, checkpoint metadata.

Training side of the 6-DoF sampler (train_vae, train_evaluator build on it); inference never imports it.
"""

from __future__ import annotations

import lightning as L
import torch

from dataset_gen.config import to_dict
from models.checkpoint import attach_metadata, dataset_metadata
from models.sixdof.data import CloudDataConfig, CloudDataModule


def cloud_stats(data: CloudDataConfig) -> dict:
    """Normalisation stored in checkpoints: clouds centred on their mean, resampled to ``num_points``."""
    return {"centring": "cloud_mean", "num_points": data.num_points, "min_points": data.min_points,
            "frame": "camera axes, origin at the cloud mean, metres"}


class CloudTaskModule(L.LightningModule):
    """Base of the point-cloud training modules; subclasses set ``KIND`` and build ``self.model``.

    Expects ``self.cfg`` (the task config, with ``trainer`` and ``data``) and ``self.model_cfg``.
    """

    KIND = ""

    def __init__(self, cfg, model_cfg) -> None:
        super().__init__()
        self.cfg, self.model_cfg = cfg, model_cfg
        self.datamodule: CloudDataModule | None = None
        self.dataset_info: dict | None = None  # models.checkpoint.dataset_metadata of the training set

    def use_data(self, datamodule: CloudDataModule) -> None:
        """Train on ``datamodule``: its epochs are seeded from here and its dataset is recorded in checkpoints."""
        m = datamodule.reader.manifest
        self.datamodule = datamodule
        self.dataset_info = dataset_metadata(datamodule.reader.root, m.config, m.config_hash)

    def on_train_epoch_start(self) -> None:
        if self.datamodule is not None:
            self.datamodule.set_epoch(self.current_epoch)

    def configure_optimizers(self):
        return torch.optim.AdamW(self.parameters(), lr=self.cfg.trainer.lr, weight_decay=self.cfg.trainer.weight_decay)

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        if self.dataset_info is None:
            raise RuntimeError(f"{type(self).__name__}.dataset_info must be set before saving (run_training sets it)")
        attach_metadata(checkpoint, kind=self.KIND, config=to_dict(self.cfg), model_args=to_dict(self.model_cfg),
                        stats=cloud_stats(self.cfg.data), gripper=to_dict(self.cfg.gripper),
                        label=to_dict(self.cfg.data.label), inputs={"num_points": self.cfg.data.num_points},
                        dataset=self.dataset_info)
