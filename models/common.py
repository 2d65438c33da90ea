"""Shared training plumbing: trainer config, the one Lightning trainer factory, seeding, threads, resuming.

Training side only (inference never imports it); the checkpoint format lives in :mod:`models.checkpoint`.
"""

from __future__ import annotations

import csv
import ctypes
import ctypes.util
import dataclasses
import json
import logging
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dataset_gen.config import ConfigError, from_dict, load_yaml, require_fields, save_config, to_dict
from dataset_gen.environment import record_environment
from models.checkpoint import CheckpointError, read_checkpoint, safe_load

__all__ = [
    "TrainerConfig",
    "with_defaults",
    "seed_everything",
    "build_trainer",
    "resume_path",
    "set_threads",
    "keep_freed_memory",
    "warm_start",
    "time_limit_callbacks",
    "prepare_run",
    "check_task_config",
]

log = logging.getLogger(__name__)

RESUMABLE_KEYS = ("out", "max_minutes", "trainer.max_epochs", "trainer.max_steps", "trainer.early_stopping_patience",
                  "trainer.progress_bar", "trainer.threads", "trainer.tensorboard", "trainer.log_every_n_steps",
                  "trainer.resume", "trainer.init_from", "data.num_workers")
"""Config keys a resumed run may change (how long and how it runs, not what it trains; ``init_from`` is ignored
when a run resumes)."""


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
        init_from: Fine-tune: start from this checkpoint's weights (same kind and model arguments); the
            optimizer, epochs and time limit start fresh. Ignored when the run resumes ("": off).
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
    init_from: str = ""

    def __post_init__(self) -> None:
        require_fields(self, (
            ("max_epochs", self.max_epochs >= 1, ">= 1"),
            ("max_steps", self.max_steps == -1 or self.max_steps >= 1, "-1 (none) or >= 1"),
            ("batch_size", self.batch_size >= 1, ">= 1"),
            ("lr", math.isfinite(self.lr) and self.lr >= 0, "a finite number >= 0"),
            ("weight_decay", math.isfinite(self.weight_decay) and self.weight_decay >= 0, "a finite number >= 0"),
            ("early_stopping_patience", self.early_stopping_patience >= 0, ">= 0 (0: off)"),
            ("monitor", self.monitor.startswith("val/"), "a validation metric ('val/...')"),
            ("monitor_mode", self.monitor_mode in ("min", "max"), "'min' or 'max'"),
            ("threads", self.threads >= 1, ">= 1"),
            ("limit_val_batches", self.limit_val_batches > 0, "> 0 (a fraction <= 1 or a batch count)"),
            ("log_every_n_steps", self.log_every_n_steps >= 1, ">= 1"),
        ))


def check_task_config(cfg: Any, metrics: tuple[str, ...]) -> None:
    """The checks every training task's ``Config.__post_init__`` shares: ``trainer.monitor`` is one of the
    validation ``metrics`` the model logs, and ``max_minutes`` >= 0.

    Raises:
        ValueError: Naming the field.
    """
    if cfg.trainer.monitor not in metrics:
        raise ValueError(f"trainer.monitor: {cfg.trainer.monitor!r} is not logged by this model; expected one of "
                         f"{list(metrics)}")
    if not cfg.max_minutes >= 0:
        raise ValueError(f"max_minutes: expected >= 0 (0: no limit), got {cfg.max_minutes}")


def set_threads(n: int) -> None:
    """Use ``n`` CPU threads for torch (and BLAS via the environment for child processes)."""
    torch.set_num_threads(max(1, int(n)))
    os.environ.setdefault("OMP_NUM_THREADS", str(n))


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
_KEEP_BYTES = 1 << 30


def keep_freed_memory(keep_bytes: int = _KEEP_BYTES) -> bool:
    """Let glibc keep up to ``keep_bytes`` of freed memory in the heap instead of returning it to the system.

    A training step allocates and frees the same large tensors (a grasp-frame evaluator's pooled layer is 33 MB
    per batch); by default glibc maps each one anew (above its 32 MB ``mmap`` threshold, or trims it off the
    heap) and the step pays the page faults again each time: on the 2-core VM a 33 MB zero-fill takes 38 ms
    freshly mapped and 5 ms reused. The cost is a resident size that stays at the step's peak. Returns whether
    glibc took both settings: False (with a warning) where it refuses one (older glibc caps the mmap threshold at
    32 MB), False and nothing changed where the C library is not glibc.
    """
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    value = int(min(keep_bytes, 2**31 - 1))
    ok = [bool(mallopt(param, value)) for param in (_M_MMAP_THRESHOLD, _M_TRIM_THRESHOLD)]  # both, whatever the first
    if not all(ok):
        log.warning("keep_freed_memory: glibc refused mallopt (mmap threshold %s, trim threshold %s) for %d bytes; "
                    "training runs as before, only slower", *("ok" if o else "refused" for o in ok), value)
    return all(ok)


def time_limit_callbacks(max_minutes: float) -> list:
    """Lightning callbacks that stop a fit after ``max_minutes`` of wall clock (at the end of a step; 0: none)."""
    if max_minutes <= 0:
        return []
    from lightning.pytorch.callbacks import Timer  # deferred: lightning (heavy)

    return [Timer(duration={"minutes": max_minutes}, interval="step")]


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
    import lightning as L  # deferred: lightning (heavy)
    from lightning.pytorch.callbacks import EarlyStopping, ModelCheckpoint  # deferred: lightning (heavy)
    from lightning.pytorch.loggers import CSVLogger  # deferred: lightning (heavy)

    out_dir = Path(out_dir)
    ckpt = ModelCheckpoint(dirpath=out_dir / "checkpoints", filename="best", monitor=cfg.monitor,
                           mode=cfg.monitor_mode, save_top_k=1, enable_version_counter=False)
    # last.ckpt after every validation, improved or not (Lightning 2.6's save_last=True writes it only when best.ckpt
    # is written, so a resume went back to the best epoch and trained the epochs after it again); after ``ckpt`` in
    # the list, so the file holds the best score of this epoch
    last = ModelCheckpoint(dirpath=out_dir / "checkpoints", filename="last", monitor=None, save_top_k=1,
                           enable_version_counter=False)
    callbacks: list[Any] = [ckpt, last]
    if cfg.early_stopping_patience > 0:
        callbacks.append(EarlyStopping(monitor=cfg.monitor, mode=cfg.monitor_mode,
                                       patience=cfg.early_stopping_patience))
    callbacks.extend(extra_callbacks or [])
    loggers: list[Any] = [_resumable_csv_logger(CSVLogger)(save_dir=str(out_dir), name="logs", version="")]
    if cfg.tensorboard:
        from lightning.pytorch.loggers import TensorBoardLogger  # deferred: lightning (heavy)

        loggers.append(TensorBoardLogger(save_dir=str(out_dir), name="tb", version=""))
    trainer = L.Trainer(
        accelerator="cpu", devices=1, max_epochs=cfg.max_epochs, max_steps=cfg.max_steps, logger=loggers,
        callbacks=callbacks, enable_progress_bar=cfg.progress_bar, deterministic=True,
        log_every_n_steps=cfg.log_every_n_steps, limit_val_batches=cfg.limit_val_batches,
        enable_model_summary=False, fast_dev_run=fast_dev_run, num_sanity_val_steps=0,
    )
    return trainer, ckpt


def _resumable_csv_logger(base: type) -> type:
    """A CSVLogger that appends to an existing ``metrics.csv`` on resume instead of deleting it.

    Lightning's writer removes the file when its folder is not empty; this one keeps the earlier rows and starts
    from their header, so a resumed run's ``logs/metrics.csv`` holds every epoch of every run.
    """
    from lightning.pytorch.loggers.csv_logs import ExperimentWriter  # deferred: lightning (heavy)

    class _AppendingWriter(ExperimentWriter):
        def _check_log_dir_exists(self) -> None:
            if self._fs.isfile(self.metrics_file_path):
                with self._fs.open(self.metrics_file_path, "r", newline="") as f:
                    self.metrics_keys = sorted(next(csv.reader(f), []))

    class ResumableCSVLogger(base):
        @property
        def experiment(self) -> ExperimentWriter:
            if self._experiment is None:
                self._fs.makedirs(self.root_dir, exist_ok=True)
                self._experiment = _AppendingWriter(log_dir=self.log_dir)
            return self._experiment

    return ResumableCSVLogger


def resume_path(cfg: TrainerConfig, out_dir: str | Path) -> str | None:
    """``<out>/checkpoints/last.ckpt`` if resuming is on and it exists, after a safe read of it.

    Raises:
        models.checkpoint.CheckpointError: The file is unreadable or holds Python objects (it is never unpickled).
    """
    last = Path(out_dir) / "checkpoints" / "last.ckpt"
    if not (cfg.resume and last.is_file()):
        return None
    safe_load(last)
    return str(last)


def _flat(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, dict):
        out: dict[str, Any] = {}
        for k, v in data.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: data}


def prepare_run(cfg: Any, out: str | Path) -> Path:
    """Create the run folder and write ``config.yaml``; a run that will resume must have the same config.

    Resuming continues ``<out>/checkpoints/last.ckpt`` (``trainer.resume``); with another config it would
    silently keep training (or, finished, return) the old run. Only :data:`RESUMABLE_KEYS` may differ. With
    ``trainer.resume: false`` an old run's ``checkpoints/`` moves to ``checkpoints.previous/`` (replacing an older
    one), so no later rerun resumes it.

    Raises:
        ValueError: The folder holds a resumable run of another config (names the differing keys).
    """
    out = Path(out)
    saved = out / "config.yaml"
    checkpoints = out / "checkpoints"
    has_run = (checkpoints / "last.ckpt").is_file()
    if has_run and cfg.trainer.resume and saved.is_file():
        raw = load_yaml(saved)
        try:  # the saved config with today's defaults filled in: a key added since does not count as a change
            raw = to_dict(from_dict(type(cfg), raw, where=str(saved)))
        except (TypeError, ValueError):
            pass  # a key removed since: compare what was saved
        norm = lambda d: _flat(json.loads(json.dumps(d)))  # noqa: E731 - tuples -> lists, as YAML stores them
        old, new = norm(raw), norm(to_dict(cfg))
        diff = sorted(k for k in set(old) | set(new) if k not in RESUMABLE_KEYS and old.get(k) != new.get(k))
        if diff:
            shown = ", ".join(f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in diff[:4])
            raise ValueError(f"out {out}: holds a run of another config ({shown}{', ...' if len(diff) > 4 else ''});"
                             f" a resumed run must keep it: pass a new out= or trainer.resume=false to start over")
    elif has_run and not cfg.trainer.resume:
        # Starting over: the old run's checkpoints move aside, so a later plain rerun cannot resume them.
        previous = out / "checkpoints.previous"
        shutil.rmtree(previous, ignore_errors=True)
        checkpoints.replace(previous)
        logging.getLogger(__name__).info("trainer.resume=false: the old checkpoints of %s moved to %s", out, previous)
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, saved)
    record_environment(out)  # at the start too, so a run killed part-way and resumed elsewhere names both machines
    return out


def with_defaults(args: Any, cls: Any) -> Any:
    """``args`` (a checkpoint's model arguments, plain dicts) read as inference reads them,
    ``to_dict(from_dict(cls, args))``: every field of the dataclass ``cls`` they lack, at any depth, at its default,
    so that a key newer than the checkpoint (e.g. ``GripperSpec.working_force``) compares equal to a config that
    leaves it at its default. ``args`` as they are when ``cls`` is not a dataclass, they are not a mapping, or they do
    not parse (the comparison then names the difference)."""
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls) and isinstance(args, dict)):
        return args
    try:
        return to_dict(from_dict(cls, args, where="checkpoint model_args"))
    except (ConfigError, TypeError, ValueError):
        return args


def _model_config_class(module: Any) -> type | None:
    """The dataclass of a module's model arguments: ``module.model_cfg`` (6-DoF) or ``module.model.cfg`` (GQ-CNN)."""
    for cfg in (getattr(module, "model_cfg", None), getattr(getattr(module, "model", None), "cfg", None)):
        if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
            return type(cfg)
    return None


def _differences(theirs: Any, ours: Any, prefix: str = "") -> list[str]:
    """Dotted paths where two plain model-argument mappings differ (``gripper.working_force``), sorted."""
    if not (isinstance(theirs, dict) and isinstance(ours, dict)):
        return [] if theirs == ours else [prefix.rstrip(".")]
    out: list[str] = []
    for k in sorted(set(theirs) | set(ours), key=str):
        if k not in theirs or k not in ours:
            out.append(f"{prefix}{k}")
        else:
            out += _differences(theirs[k], ours[k], f"{prefix}{k}.")
    return out


def warm_start(module: torch.nn.Module, cfg: TrainerConfig, out_dir: str | Path, *, kind: str,
               model_args: dict) -> str | None:
    """Load ``cfg.init_from``'s weights into ``module`` (a fresh fit; nothing when empty or when resuming).

    Args:
        module: The LightningModule to be fitted; its ``state_dict`` keys must match the checkpoint's.
        cfg: Trainer settings (``init_from``, ``resume``).
        out_dir: The run folder (a run that resumes from its own ``last.ckpt`` is not warm-started again).
        kind: The checkpoint kind expected (e.g. "evaluator").
        model_args: The module's model arguments, to be equal to the checkpoint's ``model_args``; except that a
            module may name, in ``WARM_START_ADDITIONS`` (model argument -> state-dict key prefix), boolean
            arguments that add zero-initialised weights: a checkpoint without them warm-starts a model with them.

    Returns:
        The checkpoint path loaded, or None.

    Raises:
        models.checkpoint.CheckpointError: Unreadable or unsafe file (never unpickled), another kind, other
            model arguments (the differing fields are named) or other weight names / shapes.
    """
    if not cfg.init_from or resume_path(cfg, out_dir):
        return None
    try:
        ckpt = read_checkpoint(cfg.init_from, (kind,))
    except CheckpointError as exc:
        raise CheckpointError(f"trainer.init_from: {exc}") from None
    # a key newer than the checkpoint reads as its default there, at any depth
    theirs = with_defaults(to_dict(ckpt["graspq"].get("model_args", {})), _model_config_class(module))
    ours = to_dict(model_args)
    diff = sorted(k for k in set(theirs) | set(ours) if theirs.get(k) != ours.get(k))
    grown = getattr(module, "WARM_START_ADDITIONS", {})  # model argument -> prefix of the weights it adds
    switched_on = [k for k in diff if k in grown and ours.get(k) is True and not theirs.get(k, False)]
    added = tuple(grown[k] for k in switched_on)
    diff = [k for k in diff if k not in switched_on]
    if diff:
        paths = [p for k in diff for p in (_differences(theirs.get(k), ours.get(k), f"{k}.") or [k])]
        raise CheckpointError(f"trainer.init_from {cfg.init_from}: its model arguments differ in {paths}; "
                              "fine-tuning needs the same architecture")
    try:
        result = module.load_state_dict(ckpt["state_dict"], strict=not added)
        if added and (result.unexpected_keys or any(not k.startswith(added) for k in result.missing_keys)):
            raise RuntimeError(f"unexpected {result.unexpected_keys[:3]}, missing "
                               f"{[k for k in result.missing_keys if not k.startswith(added)][:3]}")
    except (RuntimeError, KeyError) as exc:
        first = str(exc).strip().splitlines()[0][:300]
        raise CheckpointError(f"trainer.init_from {cfg.init_from}: weights do not fit the model ({first})") from None
    return str(cfg.init_from)
