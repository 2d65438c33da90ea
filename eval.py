"""Evaluate graspq models: ``python eval.py --config configs/eval/<name>.yaml [key=value ...]``.

The config's ``kind`` picks the evaluation: ``gqcnn`` (learned scores vs analytic and physics labels),
``sampler`` (6-DoF VAE + evaluator grasp sampling), ``policy`` (closed-loop grasp selection).
Each writes ``report.json``, a Markdown summary and PNG plots into its ``out`` folder, with ``environment.json``
(the machine) and ``provenance.json`` (the commit, whether the tree was dirty, the UTC date, the command line and the
config path: :func:`provenance`) beside them; ``scripts/results.py`` reads all three.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from dataset_gen.config import apply_overrides, from_dict, load_yaml
from models.registry import EVAL_TASKS, make_task_parser, run_task_cli, task_module

PROVENANCE_FILE = "provenance.json"
"""Name of the record of what made an output, beside its ``report.json``."""

ROOT = Path(__file__).resolve().parent


def make_parser():
    return make_task_parser("eval.py", __doc__.split("\n")[0])


def _git(args: Sequence[str], root: Path) -> str | None:
    """stdout of ``git -C root ARGS`` (stripped), or None without git, outside a repository, or on a failure."""
    try:
        done = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=30, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def provenance(command: Sequence[str], config: str, *, root: Path = ROOT,
               now: datetime | None = None) -> dict[str, Any]:
    """What made an output: ``{"commit", "dirty", "date", "command", "config"}``.

    Args:
        command: The command line as a list (``["eval.py", "--config", ...]``).
        config: The config path as given.
        root: The repository the code runs from.
        now: The time to record (default: now); recorded in UTC, ISO 8601 to the second (``...Z``).

    Returns:
        ``commit``: ``git rev-parse HEAD`` of ``root``, None when it is not a git checkout (or git is missing);
        ``dirty``: whether tracked files differ from that commit (None without a commit); ``date``; ``command``;
        ``config``.
    """
    when = (now or datetime.now(UTC)).astimezone(UTC)
    return {**git_state(root), "date": when.strftime("%Y-%m-%dT%H:%M:%SZ"), "command": list(command),
            "config": str(config)}


def git_state(root: Path = ROOT) -> dict[str, Any]:
    """``{"commit", "dirty"}`` of the checkout at ``root``: ``git rev-parse HEAD`` (None outside a git checkout or
    without git) and whether tracked files differ from it (None without a commit). :func:`provenance` and the
    pretrained recipe's step record (``scripts.pretrained``) both use it."""
    commit = _git(["rev-parse", "HEAD"], root)
    status = _git(["status", "--porcelain", "--untracked-files=no"], root) if commit else None
    return {"commit": commit or None, "dirty": None if status is None else bool(status)}


def write_provenance(folder: str | Path, record: dict[str, Any]) -> Path:
    """Write ``record`` to ``folder/provenance.json`` (replacing one from an earlier run into that folder)."""
    path = Path(folder) / PROVENANCE_FILE
    path.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    return path


def _out_folder(config: str, overrides: Sequence[str]) -> Path | None:
    """The ``out`` folder of an evaluation config that has already run (so it parses)."""
    data = apply_overrides(load_yaml(config), list(overrides))
    cfg = from_dict(task_module(EVAL_TASKS, data.get("kind"), config).Config, data, where=config)
    out = getattr(cfg, "out", None)
    return Path(out) if isinstance(out, (str, Path)) and out and Path(out).is_dir() else None


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = make_parser()
    args, _ = parser.parse_known_args(argv)  # a bad command line is reported by run_task_cli
    record = provenance(["eval.py", *argv], args.config)  # before the run: the tree may change while it runs
    rc = run_task_cli(EVAL_TASKS, "evaluate", parser, argv)
    if rc == 0:
        out = _out_folder(args.config, args.overrides)
        if out is not None:
            write_provenance(out, record)
    return rc


if __name__ == "__main__":
    sys.exit(main())
