"""Train a graspq model: ``python train.py --config configs/train/<name>.yaml [key=value ...]``.

The config's ``kind`` (gqcnn, vae, evaluator) picks the task; overrides are dotted keys parsed as YAML,
e.g. ``trainer.max_epochs=3 out=runs/x``. The resolved config is saved next to the checkpoints.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from dataset_gen.config import apply_overrides, from_dict, load_yaml
from models.registry import TRAIN_TASKS, task_module


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="train.py", description=__doc__.split("\n")[0])
    p.add_argument("--config", required=True, help="YAML config (configs/train/*.yaml)")
    p.add_argument("overrides", nargs="*", help="dotted key=value overrides, e.g. trainer.max_epochs=3")
    p.add_argument("--debug", action="store_true", help="show full tracebacks")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        data = apply_overrides(load_yaml(args.config), args.overrides)
        module = task_module(TRAIN_TASKS, data.get("kind"), args.config)
        cfg = from_dict(module.Config, data, where=args.config)
        result = module.train(cfg)
    except (ValueError, FileNotFoundError) as exc:
        if args.debug:
            raise
        print(f"train.py: error: {exc}", file=sys.stderr)
        return 2
    print(f"train.py: done: {result}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
