"""CPU time of one training step (forward, backward, Adam) of the pretrained 6-DoF evaluator and VAE.

    python bench/bench_train_step.py [--models evaluator,vae] [--steps 20] [--threads 1] [--json OUT.json]

The models of ``configs/train/evaluator_pretrained.yaml`` (grasp-frame evaluator) and ``vae_pretrained.yaml`` with
random weights, on batches of their training shapes (8 clouds of 1024 points, 32 / 16 grasps each; random clouds
and poses: the time does not depend on the values), one thread as ``make pretrained`` trains them. Prints ms per
step (median and p95 over ``--steps`` after 3 warm-up steps) and steps/s for:

- **amax** (the baseline): the networks' max pools as ``Tensor.amax``, the code before
  ``models.sixdof.pointnet.max_pool``;
- **max_pool**: the pools as they are (``Tensor.max``, the last layer's bias after the pool: a cheaper backward,
  the same values);
- **... + heap**: both again after :func:`models.common.keep_freed_memory` (freed memory stays in the heap, so a
  step's large tensors do not page-fault anew each time), as the training runs set it.

The ratios are against the amax baseline, run in the same process, the variants in alternating blocks of 5 steps
(this VM's speed drifts by 20% over a minute). The heap setting cannot be undone in a process, so its pair runs
second. Peak RSS is printed at the end.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import torch
import torch.nn.functional as F

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from dataset_gen.config import from_dict, load_yaml  # noqa: E402
from models.common import keep_freed_memory  # noqa: E402
from models.sixdof import pointnet  # noqa: E402
from models.sixdof import train_evaluator as te  # noqa: E402
from models.sixdof import train_vae as tv  # noqa: E402
from models.sixdof.evaluator import build_evaluator  # noqa: E402
from models.sixdof.losses import grasp_control_point_l1, kl_divergence  # noqa: E402
from models.sixdof.vae import GraspVAE  # noqa: E402


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bench_train_step.py", description=__doc__.split("\n")[0])
    p.add_argument("--models", default="evaluator,vae", help="comma-separated: evaluator, vae")
    p.add_argument("--steps", type=int, default=20, help="timed steps per variant (after 3 warm-up steps each)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", help="also write the figures to this JSON file")
    return p


def _random_poses(g: torch.Generator, B: int, S: int) -> tuple[torch.Tensor, torch.Tensor]:
    q = torch.randn(B, S, 4, generator=g)
    R = _quat_to_matrix(q / q.norm(dim=-1, keepdim=True))
    return R, 0.03 * torch.randn(B, S, 3, generator=g)


def _quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], dim=-1).reshape(*q.shape[:-1], 3, 3)


def evaluator_step(seed: int = 0) -> Callable[[], None]:
    """One step of the pretrained evaluator's training (binary cross-entropy, Adam)."""
    cfg = from_dict(te.Config, load_yaml(ROOT / "configs/train/evaluator_pretrained.yaml"), where="evaluator")
    torch.manual_seed(seed)
    model = build_evaluator(_with_gripper(cfg.model, cfg.gripper))
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    g = torch.Generator().manual_seed(seed)
    B, S, P = cfg.trainer.batch_size, cfg.data.grasps_per_cloud, cfg.data.num_points
    points = 0.04 * torch.randn(B, P, 3, generator=g)
    R, t = _random_poses(g, B, S)
    label = (torch.rand(B, S, generator=g) < 0.4).float()

    def step() -> None:
        loss = F.binary_cross_entropy_with_logits(model(points, R, t), label)
        opt.zero_grad()
        loss.backward()
        opt.step()

    return step


def vae_step(seed: int = 0) -> Callable[[], None]:
    """One step of the pretrained VAE's training (control-point L1 + KL, Adam)."""
    cfg = from_dict(tv.Config, load_yaml(ROOT / "configs/train/vae_pretrained.yaml"), where="vae")
    torch.manual_seed(seed)
    model = GraspVAE(dataclasses.replace(cfg.model, max_width=cfg.gripper.max_opening))
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    g = torch.Generator().manual_seed(seed)
    B, S, P = cfg.trainer.batch_size, cfg.data.grasps_per_cloud, cfg.data.num_points
    points = 0.04 * torch.randn(B, P, 3, generator=g)
    R, t = _random_poses(g, B, S)
    width = cfg.gripper.max_opening * torch.rand(B, S, generator=g)

    def step() -> None:
        out = model(points, R, t, width)
        recon = grasp_control_point_l1(out["R"], out["t"], R, t, cfg.gripper, out["width"], width,
                                       scale=model.cfg.length_scale).mean()
        loss = recon + 0.01 * kl_divergence(out["mu"], out["logvar"]).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    return step


def _with_gripper(model_cfg, gripper):
    return dataclasses.replace(model_cfg, gripper=gripper)


STEPS: dict[str, Callable[[int], Callable[[], None]]] = {"evaluator": evaluator_step, "vae": vae_step}


def amax_pool(x: torch.Tensor, dim: int) -> torch.Tensor:
    """The baseline pool: ``Tensor.amax`` (its backward shares the gradient among ties)."""
    return x.amax(dim=dim)


def interleaved(step: Callable[[], None], pools: dict[str, Callable], n: int, block: int = 5
                ) -> dict[str, list[float]]:
    """Seconds of ``n`` steps with each pool, in alternating blocks of ``block`` steps (the VM's speed drifts), after
    3 warm-up steps with each."""
    out: dict[str, list[float]] = {name: [] for name in pools}
    try:
        for pool in pools.values():
            pointnet.max_pool = pool  # every network pools through this module-level function
            for _ in range(3):
                step()
        while min(len(v) for v in out.values()) < n:
            for name, pool in pools.items():
                pointnet.max_pool = pool
                for _ in range(min(block, n - len(out[name]))):
                    t0 = time.perf_counter()
                    step()
                    out[name].append(time.perf_counter() - t0)
    finally:
        pointnet.max_pool = pools["max_pool"]
    return out


def summary(times: Sequence[float]) -> dict[str, float]:
    s = sorted(times)
    return {"median_ms": 1000 * statistics.median(s), "p95_ms": 1000 * s[min(len(s) - 1, int(0.95 * len(s)))],
            "steps_per_s": 1.0 / statistics.median(s)}


def main(argv: Sequence[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    names = [m.strip() for m in args.models.split(",") if m.strip()]
    unknown = sorted(set(names) - set(STEPS))
    if unknown:
        print(f"bench_train_step.py: error: unknown --models {unknown}; expected some of {sorted(STEPS)}",
              file=sys.stderr)
        return 2
    fast_pool = pointnet.max_pool
    pools = {"amax": amax_pool, "max_pool": fast_pool}
    results: dict[str, dict[str, dict[str, float]]] = {m: {} for m in names}
    for heap in (False, True):
        if heap:
            keep_freed_memory()
        for m in names:
            step = STEPS[m]()
            times = interleaved(step, pools, args.steps)
            for pool, ts in times.items():
                results[m][pool + (" + heap" if heap else "")] = summary(ts)
    print(f"one training step, {args.threads} thread(s), {args.steps} steps after 3 warm-up")
    for m in names:
        base = results[m]["amax"]["median_ms"]
        for variant, r in results[m].items():
            print(f"  {m:9s} {variant:16s} median {r['median_ms']:7.1f} ms  p95 {r['p95_ms']:7.1f} ms  "
                  f"{r['steps_per_s']:5.2f} steps/s  {base / r['median_ms']:.2f}x amax")
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS {peak_mb:.0f} MB")
    if args.json:
        Path(args.json).write_text(json.dumps({"threads": args.threads, "steps": args.steps, "results": results,
                                               "peak_rss_mb": peak_mb}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
