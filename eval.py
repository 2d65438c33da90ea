"""Evaluate graspq models: ``python eval.py --config configs/eval/<name>.yaml [key=value ...]``.

The config's ``kind`` picks the evaluation: ``gqcnn`` (learned scores vs analytic and physics labels),
``sampler`` (6-DoF VAE + evaluator grasp sampling), ``policy`` (closed-loop grasp selection).
Each writes ``report.json``, a Markdown summary and PNG plots into its ``out`` folder.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from models.registry import EVAL_TASKS, make_task_parser, run_task_cli


def make_parser():
    return make_task_parser("eval.py", __doc__.split("\n")[0])


def main(argv: Sequence[str] | None = None) -> int:
    return run_task_cli(EVAL_TASKS, "evaluate", make_parser(), None if argv is None else list(argv))


if __name__ == "__main__":
    sys.exit(main())
