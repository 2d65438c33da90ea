"""Where the pretrained recipe's runs live and which of them are finished (pure path logic, no side effects).

``scripts.pretrained`` (the recipe) and ``scripts.model_card`` (the card it writes) both read the run folders
through these names, so neither imports the other's internals.
"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["KINDS", "ONPOLICY_ROUNDS", "FINETUNE", "TRAIN_MARKER", "read_json", "run_dir", "best_checkpoint",
           "train_finished", "final_run", "kind_runs"]

KINDS = ("gqcnn", "vae", "evaluator")
ONPOLICY_ROUNDS = (  # the evaluator's fine-tuning rounds of the onpolicy step, in order: (mining config, run)
    # one round: the first-stage evaluator's planner mined in table mode (as the closed loop executes) on a third
    # of the train and val views, fine-tuned on the execution label (docs/pretrained.md)
    ("configs/dataset/onpolicy_table_pretrained.yaml", "evaluator_exec"),
)
# A runs folder of the shipped models' two-round recipe (evaluator_onpolicy, then evaluator_exec) is read as one round.
FINETUNE = {"evaluator": tuple(run for _, run in ONPOLICY_ROUNDS)}  # kind -> its fine-tuning runs, in order
TRAIN_MARKER = "pretrained_train.json"


def read_json(path: Path) -> dict | None:
    """The JSON object in ``path``, or None when it is missing, unreadable or not an object."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def run_dir(runs: Path, kind: str) -> Path:
    return runs / kind


def best_checkpoint(run: Path) -> Path:
    """``<run>/checkpoints/best.ckpt`` (train.py's best by the monitored metric), else its ``last.ckpt``."""
    best = run / "checkpoints" / "best.ckpt"
    return best if best.is_file() else run / "checkpoints" / "last.ckpt"


def train_finished(run: Path) -> bool:
    return best_checkpoint(run).is_file() and ((run / TRAIN_MARKER).is_file() or (run / "metrics.json").is_file())


def final_run(runs: Path, kind: str) -> Path:
    """The run whose best checkpoint is exported as ``kind``: its fine-tuning run once that was trained (the
    ``onpolicy`` step), else its first run (a recipe run without that step exports the first-stage model)."""
    return kind_runs(runs, kind)[-1]


def kind_runs(runs: Path, kind: str) -> list[Path]:
    """Every run that trained ``kind``, in order: the first run, then each fine-tuning run, up to the first one not
    finished."""
    out = [run_dir(runs, kind)]
    for name in FINETUNE.get(kind, ()):
        if not train_finished(run_dir(runs, name)):
            break
        out.append(run_dir(runs, name))
    return out
