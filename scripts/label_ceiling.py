"""How well can any score that sees only geometry rank the GQ-CNN's label? Its ceiling when the density is hidden.

The GQ-CNN and the VAE learn ``analytic/gfo_margin >= 1``: the mean over robust samples of each sample's load
capacity ``s_i``, capped at ``cap`` (docs/metrics.md). Each ``s_i`` is exactly ``1 / m`` in the object's mass (every
load scales with it), and each object's density is drawn log-uniformly from ``objects.density_range`` (the mass
then raised to ``objects.min_mass``; docs/objects.md), which no depth image shows. A score that knew the true geometry
but not the density, nor the label's own random samples, can do no better than ``P(label | geometry)``: the
probability, over the density prior and the robust samples, that ``mean_i min(s_i m / m', cap) >= 1``.

This script estimates that probability for every valid grasp of a dataset's object files: it solves the grasp-force
problem again on a fresh, independent draw of the robust samples (the dataset's own label config and protocol, the
cap raised so that no prior mass clips a sample), rescales each sample to every mass of a grid of the density prior,
and scores the stored label with the resulting hold probability. The ROC-AUC of that score against the stored label
is the ceiling: pooled over objects (what the GQ-CNN's held-out AUC is compared with), per object (below 1 only by the
label's sampling noise: within one object the density is one number), and weighted by image crops (each grasp as
often as the dataset's image shards show it, the GQ-CNN evaluation's weighting).

    python -m scripts.label_ceiling data/heldout [--objects N] [--draws K] [--json ceiling.json]

The estimate needs as many grasp-force solves as the dataset's label did (about a second per object).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from dataset_gen.analytic.gfo import gfo_labels
from dataset_gen.config import ConfigError, load_config
from dataset_gen.job.config import DatasetConfig
from dataset_gen.job.pipeline import trial_gravity
from dataset_gen.job.storage import StorageError, read_shard
from dataset_gen.objects import ObjectLoadError, object_from_arrays
from dataset_gen.sim.protocol import Protocol
from models.metrics import per_object_auc, roc_auc

KEY = "analytic/gfo_margin"
POINTS = 64
"""Masses of the density prior each grasp's samples are rescaled to (its quantiles' midpoints)."""


class CeilingError(ValueError):
    """A dataset the ceiling cannot be computed on (one line: which file, what is missing)."""


@dataclass(frozen=True)
class Ceiling:
    """The ceiling's ROC-AUCs: all valid grasps, the top-down ones (the crops'), and weighted by crops."""

    grasps: int
    objects: int
    positive_rate: float
    auc: float
    auc_per_object: float
    objects_with_both: int
    auc_top_down: float
    grasps_top_down: int
    auc_crops: float
    crops: int
    density_range: tuple[float, float]
    min_mass: float


def prior_masses(mass: float, density: float, density_range: tuple[float, float], min_mass: float,
                 points: int = POINTS) -> np.ndarray:
    """(points,) masses, kg, of the object at the quantile midpoints of a log-uniform density prior (kg/m^3), each
    raised to ``min_mass``; ``density`` is the stored one (mass / volume after the floor), so the volume is exact."""
    lo, hi = np.log(density_range[0]), np.log(density_range[1])
    rho = np.exp(lo + (np.arange(points) + 0.5) / points * (hi - lo))
    return np.maximum(rho * (mass / density), min_mass)


def hold_probability(samples: np.ndarray, mass: float, masses: np.ndarray, cap: float) -> np.ndarray:
    """(N,) share of ``masses`` (P,) at which ``mean_i min(s_i mass / m', cap) >= 1``, for per-sample capacities
    ``samples`` (N, S) at ``mass``; NaN rows stay NaN. A sample must be uncapped up to ``cap * max(masses) / mass``
    for the answer to be exact."""
    s = np.asarray(samples, dtype=float)
    k = np.asarray(masses, dtype=float) / mass  # (P,) how much heavier each prior mass is
    margin = np.minimum(s[:, None, :] / k[None, :, None], cap).mean(axis=2)  # (N, P)
    p = (margin >= 1.0).mean(axis=1)
    return np.where(np.isnan(s).any(axis=1), np.nan, p)


def _config(root: Path) -> DatasetConfig:
    path = root / "config.yaml"
    if not path.is_file():
        raise CeilingError(f"{path}: not found (expected a dataset folder with its resolved config)")
    try:
        cfg = load_config(DatasetConfig, path)
    except ConfigError as exc:
        raise CeilingError(f"{path}: {exc}") from None
    o = cfg.objects
    if o.density is not None or o.mass is not None:
        raise CeilingError(f"{path}: objects.density / objects.mass are fixed: the density hides nothing")
    if cfg.analytic.gfo is None:
        raise CeilingError(f"{path}: analytic.gfo is off: the dataset has no {KEY}")
    return cfg


def _crop_counts(root: Path) -> dict[tuple[int, int], int]:
    counts: dict[tuple[int, int], int] = {}
    for f in sorted((root / "image").glob("*.npz")):
        try:
            d = read_shard(f, keys=["object_index", "grasp_index"])
        except StorageError as exc:
            raise CeilingError(str(exc)) from None
        pairs, n = np.unique(np.stack([d["object_index"], d["grasp_index"]], axis=1), axis=0, return_counts=True)
        for (o, g), c in zip(pairs.tolist(), n.tolist()):
            counts[(o, g)] = counts.get((o, g), 0) + c
    return counts


def ceiling(root: str | Path, *, objects: int | None = None, seed: int = 1, draws: int = 1,
            points: int = POINTS) -> Ceiling:
    """The ceiling on the object files ``root/objects/obj_*.npz`` (see the module docstring); ``objects``: the
    first so many files only; ``seed``: the fresh draws' (any other than the dataset's streams); ``draws``:
    independent draws of the label's samples the hold probability averages (more: a less noisy score, a ceiling
    nearer the exact one, which no finite number of draws exceeds in expectation)."""
    if draws < 1:
        raise CeilingError(f"draws: expected an integer >= 1, got {draws}")
    root = Path(root)
    cfg = _config(root)
    files = sorted((root / "objects").glob("obj_*.npz"))[:objects]
    if not files:
        raise CeilingError(f"{root / 'objects'}: no object files (expected a dataset folder)")
    protocol = Protocol.of(cfg.physics, cfg.gripper)
    base = dataclasses.replace(cfg.analytic.gfo, loads=protocol.loads)
    prior = (float(cfg.objects.density_range[0]), float(cfg.objects.density_range[1]))
    crops = _crop_counts(root)
    y, p, group, top, weight = [], [], [], [], []
    for f in files:
        try:
            index = int(f.stem.removeprefix("obj_"))
        except ValueError:
            raise CeilingError(f"{f}: not an object file name (expected obj_<index>.npz)") from None
        try:
            d = read_shard(f)
            obj = object_from_arrays(d, f.stem)
        except (StorageError, ObjectLoadError) as exc:
            raise CeilingError(f"{f}: {exc}") from None
        if f"grasps/qualities/{KEY}" not in d or "grasps/aligned_pose" not in d:
            raise CeilingError(f"{f}: missing grasps/qualities/{KEY} or grasps/aligned_pose")
        stored = d[f"grasps/qualities/{KEY}"].astype(float)
        keep = np.flatnonzero(np.isfinite(stored) & d["grasps/valid"].astype(bool))
        if not len(keep):
            continue
        aligned = d["grasps/aligned_pose"][keep]
        masses = prior_masses(obj.mass, obj.density, prior, cfg.objects.min_mass, points)
        cap = base.cap * max(float(masses.max()) / obj.mass, 1.0)  # no prior mass clips a sample
        gravity = trial_gravity(cfg, obj, aligned)  # the label's own loads
        probs = []
        for k in range(draws):
            g = gfo_labels(obj, d["grasps/transforms"][keep], cfg.gripper, dataclasses.replace(base, cap=cap),
                           np.random.default_rng([seed, index, k]), friction=protocol.effective_mu(obj),
                           torsion_radius=cfg.analytic.torsion_radius, gravity_dir=gravity)
            # a grasp whose nominal pads miss has all-zero samples: it holds at no mass, the lowest score
            probs.append(hold_probability(g.samples, obj.mass, masses, base.cap))
        y.append(stored[keep] >= 1.0)
        p.append(np.nan_to_num(np.mean(probs, axis=0), nan=0.0))  # a failed solve (NaN sample): the lowest too
        group.append(np.full(len(keep), index))
        top.append(aligned >= 0)
        weight.append(np.array([crops.get((index, int(i)), 0) for i in keep]))
    if not y:
        raise CeilingError(f"{root}: no valid grasp with a finite {KEY}")
    ys, ps, gs, td, w = (np.concatenate(a) for a in (y, p, group, top, weight))
    per, n = per_object_auc(ys, ps, gs)
    return Ceiling(grasps=len(ys), objects=len(np.unique(gs)), positive_rate=float(ys.mean()), auc=roc_auc(ys, ps),
                   auc_per_object=per, objects_with_both=n, auc_top_down=roc_auc(ys[td], ps[td]),
                   grasps_top_down=int(td.sum()),
                   auc_crops=roc_auc(np.repeat(ys, w), np.repeat(ps, w)) if w.sum() else float("nan"),
                   crops=int(w.sum()), density_range=prior, min_mass=float(cfg.objects.min_mass))


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("dataset", help="a dataset folder (its objects/obj_*.npz, image/*.npz and config.yaml)")
    p.add_argument("--objects", type=int, default=None, help="the first N object files only")
    p.add_argument("--seed", type=int, default=1, help="seed of the fresh draws of the robust samples")
    p.add_argument("--draws", type=int, default=1, help="independent draws of the label's samples averaged")
    p.add_argument("--json", default=None, help="also write the figures here")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    try:
        c = ceiling(args.dataset, objects=args.objects, seed=args.seed, draws=args.draws)
    except CeilingError as exc:
        print(f"label_ceiling: {exc}", file=sys.stderr)
        return 2
    print(f"{c.grasps} grasps of {c.objects} objects, `{KEY} >= 1` positive {c.positive_rate:.3f}; density "
          f"log-uniform in {c.density_range[0]:g}-{c.density_range[1]:g} kg/m^3 (mass >= {c.min_mass:g} kg) and the "
          f"label's samples hidden: ceiling ROC-AUC {c.auc:.3f} pooled, {c.auc_per_object:.3f} per object "
          f"({c.objects_with_both} objects with both outcomes); top-down grasps {c.auc_top_down:.3f} "
          f"({c.grasps_top_down}); weighted by {c.crops} crops {c.auc_crops:.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps(asdict(c), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
