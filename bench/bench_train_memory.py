"""Does training hold its memory flat? RSS of a real ``train.py`` run sampled over its whole length.

Benchmark (not a test): runs ``python train.py --config CONFIG [overrides]`` in a child process, reads the child's
resident set size from ``/proc/<pid>/status`` every ``--every`` seconds, and prints RSS at each tenth of the run,
the peak, and the drift from 50% to 95% of the run (after warm-up, where a leak would show) in MiB per minute.

    python bench/bench_train_memory.py --config configs/train/gqcnn.yaml data.root=data/default trainer.max_epochs=20
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", required=True, help="a train config (configs/train/*.yaml)")
    p.add_argument("overrides", nargs="*", help="key=value overrides passed to train.py")
    p.add_argument("--every", type=float, default=0.5, help="sampling period, s")
    return p


def rss_mib(pid: int) -> float | None:
    """Resident set size of a live process in MiB (None once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def drift_per_minute(samples: list[tuple[float, float]]) -> float:
    """Least-squares slope of RSS (MiB) against time (min) from 50% to 95% of the run (after the warm-up, before
    the teardown frees memory)."""
    half = samples[len(samples) // 2: max(int(len(samples) * 0.95), len(samples) // 2 + 2)]
    if len(half) < 2:
        return float("nan")
    ts = [t / 60.0 for t, _ in half]
    rs = [r for _, r in half]
    tm, rm = sum(ts) / len(ts), sum(rs) / len(rs)
    den = sum((t - tm) ** 2 for t in ts)
    return sum((t - tm) * (r - rm) for t, r in zip(ts, rs)) / den if den else float("nan")


def main(argv: Sequence[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    cmd = [sys.executable, str(ROOT / "train.py"), "--config", args.config, *args.overrides]
    t0 = time.perf_counter()
    child = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    samples: list[tuple[float, float]] = []
    while child.poll() is None:
        r = rss_mib(child.pid)
        if r is not None:
            samples.append((time.perf_counter() - t0, r))
        time.sleep(args.every)
    err = child.stderr.read() if child.stderr else ""
    if child.returncode != 0:
        print(f"train.py failed (exit {child.returncode}): {err.strip().splitlines()[-1] if err.strip() else ''}")
        return 1
    if not samples:
        print("no RSS sample was taken (the run was too short)")
        return 1
    wall = samples[-1][0]
    print(f"train.py {' '.join(cmd[3:])}: {wall:.0f} s, {len(samples)} RSS samples")
    for k in range(1, 11):
        t_k = wall * k / 10
        t, r = min(samples, key=lambda s: abs(s[0] - t_k))
        print(f"  {k * 10:3d}% ({t:6.1f} s): {r:7.1f} MiB")
    drift = drift_per_minute(samples)
    print(f"peak {max(r for _, r in samples):.1f} MiB; drift from 50% to 95% of the run {drift:+.2f} MiB/min")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
