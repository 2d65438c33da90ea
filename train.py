"""Train a graspq model: ``python train.py --config configs/train/<name>.yaml [key=value ...]``.

The config's ``kind`` (gqcnn, vae, evaluator) picks the task; overrides are dotted keys parsed as YAML,
e.g. ``trainer.max_epochs=3 out=runs/x``. The resolved config is saved next to the checkpoints.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from models.registry import TRAIN_TASKS, make_task_parser, run_task_cli


def make_parser():
    return make_task_parser("train.py", __doc__.split("\n")[0])


def main(argv: Sequence[str] | None = None) -> int:
    return run_task_cli(TRAIN_TASKS, "train", make_parser(), None if argv is None else list(argv))


if __name__ == "__main__":
    sys.exit(main())
