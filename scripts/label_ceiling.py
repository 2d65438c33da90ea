"""How well can any score that sees only geometry rank the GQ-CNN's label? Its ceiling when the density is hidden.

The GQ-CNN and the VAE learn ``analytic/gfo_margin >= 1`` (the grasp holds the protocol's loads). The margin is
exactly ``1 / m`` in the object's mass (every load scales with it; docs/metrics.md), and each object's density is
drawn log-uniformly from ``objects.density_range`` (the mass then raised to ``objects.min_mass``; docs/objects.md),
which no depth image shows. So a score that knew each grasp's margin ``M`` on the true geometry, but not the
density, can do no better than ``P(label | geometry) = P(m' <= M m)`` under the density prior (``m`` the object's
mass, ``m'`` a mass drawn from the prior). This script computes that probability for every valid grasp of a
dataset's object files and its ROC-AUC against the label: pooled over objects (the figure the GQ-CNN's held-out
AUC is compared with; below 1 only because of the density) and per object (1.0: one density per object).

    python -m scripts.label_ceiling data/heldout [--top-down] [--json ceiling.json]

``--top-down``: only the table-aligned grasps (``grasps/aligned_pose >= 0``), the ones the image crops show. The
density prior comes from the dataset's ``config.yaml`` (``--density-range`` / ``--min-mass`` override it).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml

from dataset_gen.job.storage import StorageError, read_shard
from models.metrics import per_object_auc, roc_auc

KEY = "analytic/gfo_margin"


class CeilingError(ValueError):
    """A dataset the ceiling cannot be computed on (one line: which file, what is missing)."""


@dataclass(frozen=True)
class Ceiling:
    """The ceiling's figures: grasps and objects counted, positive rate, pooled and per-object AUC."""

    grasps: int
    objects: int
    positive_rate: float
    auc: float
    auc_per_object: float
    objects_with_both: int
    density_range: tuple[float, float]
    min_mass: float


def hold_probability(margin: np.ndarray, mass: float, density: float, density_range: tuple[float, float],
                     min_mass: float) -> np.ndarray:
    """``P(M m / m' >= 1)`` (N,) for margins ``M`` (N,) of an object of ``mass`` kg and ``density`` kg/m^3 when its
    density is drawn anew, log-uniform in ``density_range``, the mass ``max(density' x volume, min_mass)``."""
    lo, hi = np.log(density_range[0]), np.log(density_range[1])
    volume = mass / density
    need = np.asarray(margin, dtype=float) * mass  # the grasp holds every mass up to this
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.clip((np.log(need / volume) - lo) / (hi - lo), 0.0, 1.0)
    return np.where(need >= min_mass, np.nan_to_num(p, nan=0.0), 0.0)


def _prior(root: Path, density_range: Sequence[float] | None, min_mass: float | None) -> tuple[tuple[float, float],
                                                                                                 float]:
    objects: dict = {}
    cfg = root / "config.yaml"
    if cfg.is_file():
        objects = (yaml.safe_load(cfg.read_text()) or {}).get("objects", {}) or {}
    rng = density_range if density_range is not None else objects.get("density_range")
    mm = min_mass if min_mass is not None else objects.get("min_mass", 0.0)
    if rng is None:
        raise CeilingError(f"{cfg}: no objects.density_range (a fixed density or mass hides nothing: the ceiling is "
                           f"1); pass --density-range LO HI")
    if len(rng) != 2 or not 0 < float(rng[0]) < float(rng[1]):
        raise CeilingError(f"density range: expected 0 < LO < HI kg/m^3, got {rng}")
    return (float(rng[0]), float(rng[1])), float(mm or 0.0)


def ceiling(root: str | Path, *, top_down: bool = False, density_range: Sequence[float] | None = None,
            min_mass: float | None = None) -> Ceiling:
    """The ceiling on the object files ``root/objects/*.npz`` (see the module docstring)."""
    root = Path(root)
    prior, mm = _prior(root, density_range, min_mass)
    files = sorted((root / "objects").glob("*.npz"))
    if not files:
        raise CeilingError(f"{root / 'objects'}: no object files (expected a dataset folder)")
    y, p, group = [], [], []
    for i, f in enumerate(files):
        try:
            d = read_shard(f)
        except StorageError as exc:
            raise CeilingError(str(exc)) from None
        missing = [k for k in (f"grasps/qualities/{KEY}", "grasps/valid", "object/mass", "object/density")
                   if k not in d]
        if missing:
            raise CeilingError(f"{f}: missing {', '.join(missing)}")
        margin = d[f"grasps/qualities/{KEY}"].astype(float)
        keep = np.isfinite(margin) & d["grasps/valid"].astype(bool)
        if top_down:
            keep &= d.get("grasps/aligned_pose", np.full(len(margin), -1)) >= 0
        prob = hold_probability(margin[keep], float(d["object/mass"]), float(d["object/density"]), prior, mm)
        y.append(margin[keep] >= 1.0)
        p.append(prob)
        group.append(np.full(int(keep.sum()), i))
    ys, ps, gs = np.concatenate(y), np.concatenate(p), np.concatenate(group)
    if len(ys) == 0:
        raise CeilingError(f"{root}: no valid grasp with a finite {KEY}")
    per, n = per_object_auc(ys, ps, gs)
    return Ceiling(grasps=len(ys), objects=len(np.unique(gs)), positive_rate=float(ys.mean()), auc=roc_auc(ys, ps),
                   auc_per_object=per, objects_with_both=n, density_range=prior, min_mass=mm)


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("dataset", help="a dataset folder (its objects/*.npz and config.yaml)")
    p.add_argument("--top-down", action="store_true", help="only the table-aligned grasps (the crops')")
    p.add_argument("--density-range", type=float, nargs=2, metavar=("LO", "HI"), default=None)
    p.add_argument("--min-mass", type=float, default=None)
    p.add_argument("--json", default=None, help="also write the figures here")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    try:
        c = ceiling(args.dataset, top_down=args.top_down, density_range=args.density_range, min_mass=args.min_mass)
    except CeilingError as exc:
        print(f"label_ceiling: {exc}", file=sys.stderr)
        return 2
    print(f"{c.grasps} {'top-down ' if args.top_down else ''}grasps of {c.objects} objects, `{KEY} >= 1` positive "
          f"{c.positive_rate:.3f}; density log-uniform in {c.density_range[0]:g}-{c.density_range[1]:g} kg/m^3 "
          f"(mass >= {c.min_mass:g} kg) hidden: ceiling ROC-AUC {c.auc:.3f} pooled, {c.auc_per_object:.3f} per object "
          f"({c.objects_with_both} objects with both outcomes)")
    if args.json:
        Path(args.json).write_text(json.dumps(asdict(c), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
