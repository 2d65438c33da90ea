"""How well does the analytic robust epsilon predict the physics check? (A report, not a tuning loop.)

Run: ``python -m bench.report_physics`` (or ``python bench/report_physics.py``); ``--objects 4 --grasps 10`` for a
short run. For ``--objects`` pybullet_data random_urdfs objects x ``--grasps`` antipodal grasps
(:func:`dataset_gen.sample.antipodal.sample_antipodal_grasps`), computes the analytic labels
(:func:`dataset_gen.analytic.labels.analytic_labels`: epsilon, robust epsilon, probability of force closure) and the
physics labels (:func:`dataset_gen.sim.physics.physics_labels`), then prints the physics success rates, the robust
epsilon distribution, and the ROC-AUC of each analytic label as a predictor of physics success, with a bootstrap
95% interval over objects. Friction matches: analytic mu = ``PhysicsConfig.mu`` x pad friction (1.0).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.stats import rankdata  # noqa: E402

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dataset_gen.analytic.labels import AnalyticLabelConfig, analytic_labels  # noqa: E402
from dataset_gen.gripper import GripperSpec  # noqa: E402
from dataset_gen.objects import ObjectSetConfig, ObjectSourceConfig, enumerate_objects, load_object  # noqa: E402
from dataset_gen.sample.antipodal import SamplerConfig, sample_antipodal_grasps  # noqa: E402
from dataset_gen.sim.physics import FailureReason, PhysicsConfig, PhysicsWorld, physics_labels  # noqa: E402

PREDICTORS = ("analytic/robust_epsilon", "analytic/epsilon", "analytic/p_force_closure")


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--objects", type=int, default=20, help="random_urdfs objects 000..")
    p.add_argument("--grasps", type=int, default=50, help="sampled grasps per object")
    p.add_argument("--trials", type=int, default=5, help="perturbed physics trials per grasp (success_rate)")
    p.add_argument("--mode", choices=("floating", "table"), default="floating")
    p.add_argument("--mu", type=float, default=0.5, help="object friction (analytic friction is mu x pads)")
    p.add_argument("--bootstrap", type=int, default=1000, help="bootstrap resamples (over objects) of the AUC")
    p.add_argument("--seed", type=int, default=0)
    return p


def roc_auc(score: np.ndarray, label: np.ndarray) -> float:
    """Area under the ROC curve of ``score`` predicting boolean ``label`` (Mann-Whitney U with average ranks for
    ties); NaN if only one class is present."""
    label = np.asarray(label, dtype=bool)
    n_pos, n_neg = int(label.sum()), int((~label).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = rankdata(score)
    return float((ranks[label].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def main(argv: Sequence[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    gripper = GripperSpec()
    pcfg = PhysicsConfig(mode=args.mode, mu=args.mu, num_trials=args.trials)
    acfg = AnalyticLabelConfig(friction=args.mu * gripper.friction)
    ocfg = ObjectSetConfig(sources=(ObjectSourceConfig(kind="random_urdfs", range=(0, args.objects)),))
    rows = {k: [] for k in (*PREDICTORS, "physics/success", "physics/success_rate", "physics/failure_reason")}
    obj_index: list[np.ndarray] = []
    t0 = time.perf_counter()
    t_analytic = t_physics = 0.0
    n_trials = 0
    with PhysicsWorld(pcfg, gripper) as world:
        for i, spec in enumerate(enumerate_objects(ocfg)):
            obj = load_object(spec, ocfg, gripper)
            rng = np.random.default_rng([args.seed, i])
            pose = obj.stable_poses[0] if args.mode == "table" else None
            scfg = SamplerConfig(num_grasps=args.grasps, friction=acfg.friction)
            batch = sample_antipodal_grasps(obj, gripper, scfg, rng, T_table_obj=pose)
            t = time.process_time()
            ana = analytic_labels(obj, batch, gripper, acfg, rng)
            t_analytic += time.process_time() - t
            t = time.process_time()
            phys = physics_labels(obj, batch.T_obj_grasp, batch.width, gripper, pcfg, rng, world=world,
                                  T_table_obj=pose)
            t_physics += time.process_time() - t
            n_trials += len(batch) * (1 + args.trials)
            for k in PREDICTORS:
                rows[k].append(ana[k])
            for k in ("physics/success", "physics/success_rate", "physics/failure_reason"):
                rows[k].append(phys[k])
            obj_index.append(np.full(len(batch), i))
            ok = np.isfinite(phys["physics/success"])
            print(f"  {obj.id}: {len(batch)} grasps, physics success {np.nanmean(phys['physics/success']):.2f}, "
                  f"mean success_rate {np.nanmean(phys['physics/success_rate']):.2f}, robust epsilon median "
                  f"{np.nanmedian(ana['analytic/robust_epsilon']):.4f} ({ok.sum()} simulated)", flush=True)
    data = {k: np.concatenate(v) for k, v in rows.items()}
    objs = np.concatenate(obj_index)
    n = len(objs)
    succ, rate, reason = data["physics/success"], data["physics/success_rate"], data["physics/failure_reason"]
    print(f"\nphysics report: {args.objects} random_urdfs objects x {args.grasps} grasps = {n} grasps, "
          f"{args.mode} mode, mu {args.mu}, {args.trials} perturbed trials per grasp "
          f"({time.perf_counter() - t0:.0f} s wall; analytic {t_analytic:.0f} s, physics {t_physics:.0f} s CPU, "
          f"{n_trials / max(t_physics, 1e-9):.1f} trials/s)")
    counts = np.bincount(reason[np.isfinite(reason)].astype(int), minlength=len(FailureReason))
    print("  nominal outcomes: " + ", ".join(f"{r.name} {counts[r]}" for r in FailureReason))
    print(f"  physics success (nominal trial): {np.nanmean(succ):.3f}   mean success_rate: {np.nanmean(rate):.3f}   "
          f"success_rate > 0.5: {np.nanmean(rate > 0.5):.3f}")
    eps = data["analytic/robust_epsilon"]
    q = np.nanpercentile(eps, [10, 25, 50, 75, 90])
    print(f"  robust epsilon: mean {np.nanmean(eps):.4f}, percentiles 10/25/50/75/90 "
          + " / ".join(f"{v:.4f}" for v in q) + f", zero for {np.nanmean(eps == 0):.2f}, NaN for "
          f"{np.mean(np.isnan(eps)):.2f}")
    boot = np.random.default_rng(args.seed)
    uniq = np.unique(objs)
    targets = {"nominal success": succ, "success_rate > 0.5": rate}
    for tname, target in targets.items():
        for k in PREDICTORS:
            x = data[k]
            ok = np.isfinite(x) & np.isfinite(target)
            y = target > 0.5
            auc = roc_auc(x[ok], y[ok])
            samples = []
            for _ in range(args.bootstrap):
                pick = boot.choice(uniq, size=len(uniq), replace=True)
                sel = np.concatenate([np.flatnonzero((objs == o) & ok) for o in pick])
                samples.append(roc_auc(x[sel], y[sel]))
            lo, hi = np.nanpercentile(samples, [2.5, 97.5]) if samples else (np.nan, np.nan)
            print(f"  ROC-AUC {k:26s} -> {tname:18s}: {auc:.3f}  (95% CI over objects {lo:.3f}..{hi:.3f}; "
                  f"{ok.sum()} grasps, {y[ok].mean():.2f} positive)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
