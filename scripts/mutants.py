"""Mutation check: apply each of a few source mutants in a temporary copy of the repo and expect its tests to fail.

Not part of the normal test run (issue 15: "keep a few mutants as a regular check"). Each mutant is one exact text
replacement in one file; the tests named for it must go red, else the suite cannot catch that bug. Usage:

    .venv/bin/python scripts/mutants.py            # every mutant, prints a table; exit 1 if any survives
    .venv/bin/python scripts/mutants.py --list     # the mutants and their tests
    .venv/bin/python scripts/mutants.py shake_noop row_label_wrong_grasp   # some of them
    .venv/bin/python scripts/mutants.py --fast     # skip the mutants whose tests take minutes

The copy is made from the files git tracks plus untracked, non-ignored ones (the working tree as it is), so
mutants also run against uncommitted work. Each run uses ``sys.executable`` (the project's venv) with the copy
first on ``sys.path``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutant:
    """One bug planted in the source and the tests that must catch it.

    Attributes:
        name: Short id.
        path: File to mutate, relative to the repo root.
        old: Exact text to replace (must occur exactly once).
        new: Its replacement.
        tests: pytest node ids / paths that must fail with the mutant.
        slow: Its tests take minutes (skipped by ``--fast``).
    """

    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]
    slow: bool = False


MUTANTS = (
    Mutant("success_rate_is_nominal", "dataset_gen/sim/labels.py",
           'out["physics/success_rate"][i] = sum(r.success for r in valid) / len(valid)',
           'out["physics/success_rate"][i] = float(nominal.success)',
           ("tests/dataset_gen/sim/test_protocol.py", "tests/dataset_gen/sim/test_physics.py")),
    Mutant("shake_noop", "dataset_gen/sim/trial.py",
           "            self.lift()\n            self.shake()\n",
           "            self.lift()\n",
           ("tests/dataset_gen/sim/test_protocol.py", "tests/dataset_gen/sim/test_physics.py")),
    Mutant("row_label_wrong_grasp", "dataset_gen/job/render_stage.py",
           'return {f"label/{k}": v[sel].astype(np.float32) for k, v in labels.items()}',
           'return {f"label/{k}": v[np.roll(sel, 1)].astype(np.float32) for k, v in labels.items()}',
           ("tests/dataset_gen/job/test_pipeline.py::test_rows_carry_their_grasps_labels",)),
    Mutant("shard_checksum_ignored", "dataset_gen/job/storage.py",
           "if sha256 is not None and hashlib.sha256(data).hexdigest() != sha256:",
           "if False and sha256 is not None and hashlib.sha256(data).hexdigest() != sha256:",
           ("tests/dataset_gen/job/test_pipeline.py::test_corrupt_shard_detected_with_path",
            "tests/reliability/test_bad_inputs.py::test_shard_reader")),
    Mutant("failed_write_keeps_temp_file", "dataset_gen/job/storage.py",
           "        with contextlib.suppress(OSError):\n            tmp.unlink()\n",
           "",
           ("tests/dataset_gen/job/test_faults.py::test_disk_full_storage_layer",)),
    Mutant("manifest_fields_unchecked", "dataset_gen/job/storage.py",
           "        _check_manifest(d, path)\n",
           "",
           ("tests/reliability/test_bad_inputs.py::test_manifest_and_reader",)),
    Mutant("dead_worker_not_reported", "dataset_gen/job/executors.py",
           "        except BrokenProcessPool:\n",
           "        except ZeroDivisionError:\n",
           ("tests/dataset_gen/job/test_faults.py::test_worker_killed_local_pool",), slow=True),
    Mutant("decomposition_checksum_ignored", "dataset_gen/sim/decompose.py",
           "                elif not _checksum_ok(path):\n",
           "                elif False:\n",
           ("tests/dataset_gen/job/test_faults.py::test_corrupt_decomposition_cache",), slow=True),
)


def copy_tree(dst: Path) -> None:
    """Copy the working tree's tracked and untracked, non-ignored files to ``dst``."""
    out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                         check=True, capture_output=True).stdout
    for rel in filter(None, out.decode().split("\0")):
        src = ROOT / rel
        if src.is_file():
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / rel)


def apply(m: Mutant, tree: Path) -> None:
    path = tree / m.path
    text = path.read_text()
    n = text.count(m.old)
    if n != 1:
        raise SystemExit(f"mutant {m.name}: expected the text once in {m.path}, found it {n} times "
                         "(the source changed: update the mutant)")
    path.write_text(text.replace(m.old, m.new))


def run_tests(tree: Path, tests: tuple[str, ...], timeout: float) -> tuple[str, float]:
    """'failed' (the suite caught it), 'passed' (survived), or 'timeout'; and the wall time in s."""
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1")
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *tests]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", time.perf_counter() - t0
    wall = time.perf_counter() - t0
    if proc.returncode == 0:
        return "passed", wall
    if proc.returncode == 1:
        return "failed", wall
    tail = (proc.stdout + proc.stderr).strip().splitlines()[-3:]
    return f"error (pytest exit {proc.returncode}: {' | '.join(tail)})", wall


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("names", nargs="*", help="mutants to run (default all)")
    p.add_argument("--list", action="store_true", help="list the mutants and exit")
    p.add_argument("--fast", action="store_true", help="skip the mutants whose tests take minutes")
    p.add_argument("--baseline", action="store_true", help="first check that the tests pass without a mutant")
    p.add_argument("--timeout", type=float, default=900.0, help="seconds per mutant's test run (default 900)")
    args = p.parse_args(argv)
    if args.list:
        for m in MUTANTS:
            print(f"{m.name:32s} {m.path:34s} {' '.join(m.tests)}{'  (slow)' if m.slow else ''}")
        return 0
    unknown = sorted(set(args.names) - {m.name for m in MUTANTS})
    if unknown:
        p.error(f"unknown mutant(s) {unknown}; --list shows them")
    chosen = [m for m in MUTANTS if (not args.names or m.name in args.names) and not (args.fast and m.slow)]
    rows = []
    if args.baseline:
        with tempfile.TemporaryDirectory(prefix="graspq_mutant_") as tmp:
            copy_tree(Path(tmp))
            tests = tuple(dict.fromkeys(t for m in chosen for t in m.tests))
            outcome, wall = run_tests(Path(tmp), tests, args.timeout)
            rows.append(("(no mutant)", outcome, "ok" if outcome == "passed" else "BROKEN BASELINE", wall))
    for m in chosen:
        with tempfile.TemporaryDirectory(prefix="graspq_mutant_") as tmp:
            tree = Path(tmp)
            copy_tree(tree)
            apply(m, tree)
            outcome, wall = run_tests(tree, m.tests, args.timeout)
        rows.append((m.name, outcome, "killed" if outcome == "failed" else "SURVIVED", wall))
        print(f"{m.name}: {rows[-1][2]} ({outcome}, {wall:.0f} s)", flush=True)
    print()
    print(f"{'mutant':32s} {'tests':10s} {'verdict':16s} {'wall s':>7s}")
    for name, outcome, verdict, wall in rows:
        print(f"{name:32s} {outcome.split(' ')[0]:10s} {verdict:16s} {wall:7.0f}")
    bad = [r for r in rows if r[2] not in ("killed", "ok")]
    print(f"\n{len(rows) - len(bad)}/{len(rows)} as expected")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
