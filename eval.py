"""Evaluate graspq models: ``python eval.py --config configs/eval/<name>.yaml [key=value ...]``.

The config's ``kind`` picks the evaluation: ``gqcnn`` (learned scores vs analytic and physics labels),
``sampler`` (6-DoF VAE + evaluator grasp sampling), ``policy`` (closed-loop grasp selection).
Each writes ``report.json``, a Markdown summary and PNG plots into its ``out`` folder.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from dataset_gen.config import apply_overrides, from_dict, load_yaml
from models.registry import EVAL_TASKS, task_module


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="eval.py", description=__doc__.split("\n")[0])
    p.add_argument("--config", required=True, help="YAML config (configs/eval/*.yaml)")
    p.add_argument("overrides", nargs="*", help="dotted key=value overrides, e.g. checkpoint=runs/x/best.ckpt")
    p.add_argument("--debug", action="store_true", help="show full tracebacks")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        data = apply_overrides(load_yaml(args.config), args.overrides)
        module = task_module(EVAL_TASKS, data.get("kind"), args.config)
        cfg = from_dict(module.Config, data, where=args.config)
        result = module.evaluate(cfg)
    except (ValueError, FileNotFoundError) as exc:
        if args.debug:
            raise
        print(f"eval.py: error: {exc}", file=sys.stderr)
        return 2
    print(f"eval.py: done: {result}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
