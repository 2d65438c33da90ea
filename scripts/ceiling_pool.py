"""Pool the candidates of several candidate_ceiling reports scene by scene: is any candidate robust at all?

    python -m scripts.ceiling_pool \
        vae=runs/pretrained/eval/candidate_ceiling/report.json:noisy/vae \
        mesh64=runs/pretrained/eval/candidate_ceiling_mesh64/report.json:noisy/oracle

Each pool is ``NAME=REPORT:PROTOCOL/POLICY`` of an ``eval.py`` ``kind: candidate_ceiling`` report; the reports
must cover the same scenes (the same benchmark config, seed and trials). Per scene, each candidate's rate pools its
selection and measurement executions; the best candidate per pool and over all pools is reported
(:func:`models.benchmark.candidate_ceiling.pooled_best`: an optimistic bound, docs/sampler.md "A larger true-mesh
pool").
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from models.benchmark.candidate_ceiling import pooled_best


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m scripts.ceiling_pool", description=__doc__.split("\n")[0])
    p.add_argument("pools", nargs="+", metavar="NAME=REPORT:PROTOCOL/POLICY", help="one pool per argument")
    p.add_argument("--robust-rate", type=float, default=0.75, help="pooled rate of a robust candidate (0.75)")
    p.add_argument("--few", type=int, default=16, help="a pool with fewer candidates in a scene is 'few' (16)")
    p.add_argument("--json", default=None, help="also write the figures to this JSON file")
    return p


def read_pool(spec: str) -> tuple[str, list[dict], int]:
    """(name, per-scene rows, executions per candidate) of one ``NAME=REPORT:PROTOCOL/POLICY`` argument.

    Raises:
        ValueError: A malformed argument, a missing or unreadable report, or a protocol / policy it lacks.
    """
    name, sep, rest = spec.partition("=")
    path, sep2, which = rest.rpartition(":")
    protocol, sep3, policy = which.partition("/")
    if not (sep and sep2 and sep3 and name and path and protocol and policy):
        raise ValueError(f"{spec!r}: expected NAME=REPORT:PROTOCOL/POLICY, e.g. vae=report.json:noisy/vae")
    try:
        report = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable report ({exc})") from None
    if not isinstance(report, dict) or report.get("kind") != "candidate_ceiling":
        raise ValueError(f"{path}: not a candidate_ceiling report")
    try:
        rows = report["scenes"][protocol][policy]
        ex = report["summary"][protocol][policy]["executions"]
    except (KeyError, TypeError):
        raise ValueError(f"{path}: no rows for protocol {protocol!r} and policy {policy!r}") from None
    return name, rows, int(ex["selection"]) + int(ex["measure"])


def main(argv: Sequence[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    try:
        pools = [read_pool(spec) for spec in args.pools]
        if len({name for name, _, _ in pools}) != len(pools):
            raise ValueError("pool names must differ")
        res = pooled_best({n: r for n, r, _ in pools}, {n: e for n, _, e in pools}, args.robust_rate, args.few)
    except ValueError as exc:
        print(f"ceiling_pool: error: {exc}", file=sys.stderr)
        return 2
    n, a = res["scenes"], res["any_pool"]
    print(f"{n} scenes; robust: a pooled rate >= {args.robust_rate:g}; 'few': fewer than {args.few} candidates")
    print("| pool | best candidate per scene, mean | scenes with a robust one | 'few' scenes (robust) |")
    print("|---|---|---|---|")
    for name, p in res["pools"].items():
        few_cell = f"{p['few_scenes']} ({p['few_robust_scenes']})"
        print(f"| {name} | {p['mean_best']:.1%} | {p['robust_scenes']} | {few_cell} |")
    few = ", ".join(f"{k} {v}" for k, v in a["no_robust_and_few"].items())
    print(f"| any pool | {a['mean_best']:.1%} | {a['robust_scenes']} | no robust one in {a['no_robust_scenes']} "
          f"scenes, 'few' among them: {few} |")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
