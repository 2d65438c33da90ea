"""Shared training plumbing: trainer config, Lightning trainer factory, seeding, checkpoint metadata.

Every graspq checkpoint is a Lightning ``.ckpt`` with an extra ``"graspq"`` entry::

    {"kind": "gqcnn" | "vae" | "evaluator", "config": <full train config as a dict>,
     "model_args": <what the nn.Module constructor needs>, "stats": <normalisation statistics>,
     "version": <package version>}

so :func:`read_checkpoint` + the model's own ``from_checkpoint`` rebuild the model from the file alone.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = [
    "TrainerConfig",
    "CheckpointError",
    "seed_everything",
    "build_trainer",
    "read_checkpoint",
    "attach_metadata",
    "set_threads",
]


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable, or of another model kind (the message names the path)."""


@dataclass(frozen=True)
class TrainerConfig:
    """Lightning trainer settings shared by every model.

    Attributes:
        max_epochs: Epoch limit.
        max_steps: Step limit (-1: none).
        batch_size: Mini-batch size.
        lr: Adam learning rate.
        weight_decay: AdamW weight decay.
        early_stopping_patience: Epochs without improvement of ``monitor`` before stopping (0: off).
        monitor: Validation metric that picks the best checkpoint.
        monitor_mode: "min" or "max" for ``monitor``.
        progress_bar: Show a progress bar.
        tensorboard: Also log to TensorBoard (needs the tensorboard package).
        threads: torch intra-op threads.
        limit_val_batches: Fraction or count of validation batches per epoch.
        log_every_n_steps: CSV logging interval.
        resume: Resume from ``<out>/checkpoints/last.ckpt`` when it exists.
    """

    max_epochs: int = 10
    max_steps: int = -1
    batch_size: int = 128
    lr: float = 1e-3
    weight_decay: float = 0.0
    early_stopping_patience: int = 5
    monitor: str = "val/loss"
    monitor_mode: str = "min"
    progress_bar: bool = True
    tensorboard: bool = False
    threads: int = 2
    limit_val_batches: float = 1.0
    log_every_n_steps: int = 10
    resume: bool = True


def set_threads(n: int) -> None:
    """Use ``n`` CPU threads for torch (and BLAS via the environment for child processes)."""
    torch.set_num_threads(max(1, int(n)))
    os.environ.setdefault("OMP_NUM_THREADS", str(n))


def seed_everything(seed: int) -> np.random.Generator:
    """Seed torch (CPU) and return a numpy Generator derived from ``seed``; no global numpy state is used."""
    torch.manual_seed(seed)
    try:
        torch.use_deterministic_algorithms(True, warn_only=True)
    except Exception:  # pragma: no cover - older torch
        pass
    return np.random.default_rng(seed)


def build_trainer(cfg: TrainerConfig, out_dir: str | Path, *, extra_callbacks: list | None = None,
                  fast_dev_run: bool = False):
    """A CPU Lightning Trainer writing CSV logs and best/last checkpoints under ``out_dir``.

    Returns:
        (trainer, checkpoint_callback)
    """
    import lightning as L
    from lightning.pytorch.callbacks import EarlyStopping, ModelCheckpoint
    from lightning.pytorch.loggers import CSVLogger

    out_dir = Path(out_dir)
    ckpt = ModelCheckpoint(dirpath=out_dir / "checkpoints", filename="best", monitor=cfg.monitor,
                           mode=cfg.monitor_mode, save_last=True, save_top_k=1, enable_version_counter=False)
    callbacks: list[Any] = [ckpt]
    if cfg.early_stopping_patience > 0:
        callbacks.append(EarlyStopping(monitor=cfg.monitor, mode=cfg.monitor_mode,
                                       patience=cfg.early_stopping_patience))
    callbacks.extend(extra_callbacks or [])
    loggers: list[Any] = [CSVLogger(save_dir=str(out_dir), name="logs", version="")]
    if cfg.tensorboard:
        from lightning.pytorch.loggers import TensorBoardLogger

        loggers.append(TensorBoardLogger(save_dir=str(out_dir), name="tb", version=""))
    trainer = L.Trainer(
        accelerator="cpu", devices=1, max_epochs=cfg.max_epochs, max_steps=cfg.max_steps, logger=loggers,
        callbacks=callbacks, enable_progress_bar=cfg.progress_bar, deterministic=True,
        log_every_n_steps=cfg.log_every_n_steps, limit_val_batches=cfg.limit_val_batches,
        enable_model_summary=False, fast_dev_run=fast_dev_run, num_sanity_val_steps=0,
    )
    return trainer, ckpt


def resume_path(cfg: TrainerConfig, out_dir: str | Path) -> str | None:
    """``<out>/checkpoints/last.ckpt`` if resuming is on and it exists."""
    last = Path(out_dir) / "checkpoints" / "last.ckpt"
    return str(last) if cfg.resume and last.is_file() else None


def attach_metadata(checkpoint: dict, *, kind: str, config: dict, model_args: dict, stats: dict | None = None) -> None:
    """Add the ``graspq`` entry to a checkpoint dict (call from ``LightningModule.on_save_checkpoint``)."""
    from dataset_gen import __version__

    checkpoint["graspq"] = {"kind": kind, "config": config, "model_args": model_args, "stats": stats or {},
                            "version": __version__}


def read_checkpoint(path: str | Path, expected_kinds: tuple[str, ...] | None = None) -> dict:
    """Load a checkpoint file on the CPU and check its kind.

    Returns:
        The full checkpoint dict (``state_dict``, ``graspq`` metadata, ...).

    Raises:
        CheckpointError: Missing or unreadable file, no graspq metadata, or a kind not in ``expected_kinds``.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises several types for corrupt files
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    meta = ckpt.get("graspq") if isinstance(ckpt, dict) else None
    if not isinstance(meta, dict) or "kind" not in meta:
        raise CheckpointError(f"{path}: not a graspq checkpoint (no 'graspq' metadata)")
    if expected_kinds is not None and meta["kind"] not in expected_kinds:
        raise CheckpointError(f"{path}: checkpoint is a {meta['kind']!r} model, expected one of {list(expected_kinds)}")
    return ckpt


def module_state(checkpoint: dict, prefix: str = "model.") -> dict[str, torch.Tensor]:
    """The ``nn.Module`` weights inside a Lightning checkpoint (keys under ``prefix``, prefix removed)."""
    state = checkpoint.get("state_dict", {})
    return {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}


def load_module(path: str | Path, kind: str, model_cls: type, config_cls: type) -> tuple[torch.nn.Module, dict]:
    """Rebuild ``model_cls(config_cls(**model_args))`` in eval mode from a checkpoint of ``kind`` alone.

    Returns:
        (model, graspq metadata dict with ``config``, ``model_args`` and ``stats``).

    Raises:
        CheckpointError: Missing/unreadable file, another model kind, or weights that do not fit the model args.
    """
    from dataset_gen.config import from_dict

    ckpt = read_checkpoint(path, (kind,))
    meta = ckpt["graspq"]
    model = model_cls(from_dict(config_cls, meta["model_args"], where=f"{path}: model_args"))
    try:
        model.load_state_dict(module_state(ckpt))
    except RuntimeError as exc:
        raise CheckpointError(f"{path}: weights do not match the stored model_args ({exc})") from None
    return model.eval(), meta
