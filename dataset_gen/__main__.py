"""Dataset job CLI.

    python -m dataset_gen --config configs/dataset/tiny.yaml --out DIR [--workers N] [--resume] [--backend ray]
    python -m dataset_gen inspect DIR [--out PNG_DIR]
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from collections.abc import Sequence

from dataset_gen.config import ConfigError, apply_overrides, from_dict, load_yaml


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m dataset_gen", description="Generate a graspq dataset.")
    p.add_argument("--config", required=True, help="dataset config YAML (configs/dataset/*.yaml)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes (default 1)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted job in --out")
    p.add_argument("--backend", choices=["local", "ray"], default="local", help="executor (default local)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--debug", action="store_true", help="show full tracebacks")
    p.add_argument("overrides", nargs="*", help="dotted key=value config overrides, e.g. seed=3")
    return p


def make_inspect_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m dataset_gen inspect",
                                description="Print a dataset's statistics and save preview PNGs.")
    p.add_argument("root", help="dataset folder")
    p.add_argument("--out", default=None, help="where to save PNGs (default ROOT/inspect)")
    p.add_argument("--num-crops", type=int, default=64, help="crops in the grid")
    p.add_argument("--label", default=None, help="label shown on the crops (default analytic/robust_epsilon when the "
                                                 "dataset has it)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if argv[:1] == ["inspect"]:
        args = make_inspect_parser().parse_args(argv[1:])
        from dataset_gen.job.inspection import inspect_dataset

        try:
            for line in inspect_dataset(args.root, args.out, num_crops=args.num_crops, label=args.label):
                print(line)
        except ValueError as exc:
            print(f"dataset_gen inspect: error: {exc}", file=sys.stderr)
            return 2
        return 0

    args = make_parser().parse_args(argv)
    from dataset_gen.job.pipeline import DatasetConfig, run_job, summary_lines

    def _terminate(signum, frame):  # `kill PID` stops as cleanly as Ctrl-C
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _terminate)

    try:
        raw = load_yaml(args.config)
        if not raw:
            raise ConfigError(f"{args.config}: the config is empty; start from configs/dataset/default.yaml (a "
                              f"dataset job is too long to run on defaults by accident)")
        data = apply_overrides(raw, args.overrides)
        if data.get("kind") == "onpolicy":
            raise ConfigError(f"{args.config}: an on-policy mining config (kind: onpolicy); run it with "
                              f"python -m models.sixdof.onpolicy --config {args.config}")
        cfg = from_dict(DatasetConfig, data, where=args.config)
        manifest = run_job(cfg, args.out, workers=args.workers, resume=args.resume, backend=args.backend,
                           progress=not args.no_progress)
    except KeyboardInterrupt:
        print("dataset_gen: interrupted; finished objects are kept, rerun with --resume", file=sys.stderr)
        return 130
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        if args.debug:
            raise
        print(f"dataset_gen: error: {exc}", file=sys.stderr)
        return 2
    print(f"dataset written to {args.out}")
    for line in summary_lines(manifest):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
