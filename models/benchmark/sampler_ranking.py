"""The learned evaluator's ranking of labelled grasps it did not propose (part of the sampler report).

Two views of one question, how well P(success) orders grasps: ``evaluator_ranking`` on the grasps of the evaluated
views (fresh physics there), ``split_ranking`` on every stored grasp of a split against the dataset's own label
and physics columns, beside a label column's own ranking of the same grasps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from dataset_gen.job.storage import DatasetReader
from models.benchmark.sampler_metrics import finite_or_none
from models.label_rules import LabelConfig, apply_label, column_key, describe_label
from models.metrics import per_object_auc, roc_auc

__all__ = ["SplitRankingConfig", "evaluator_ranking", "split_ranking"]


class Scorer(Protocol):
    def score(self, points: np.ndarray, T_cam_grasp: np.ndarray, rng: int) -> np.ndarray: ...


def _physics_label() -> LabelConfig:
    return LabelConfig(rules={"physics/success_rate": {">=": 0.5}})


@dataclass(frozen=True)
class SplitRankingConfig:
    """The evaluator on every stored grasp of every single-object view of the split, against the stored labels.

    No new physics runs: the dataset's own physics labels are the reference, so this covers thousands of grasps in
    seconds where ``evaluator_ranking`` (the evaluated views' grasps, fresh physics) covers a few hundred.

    Attributes:
        enabled: Compute it (``split_ranking`` in the report).
        physics_label: Physics success on the stored columns (default ``physics/success_rate >= 0.5``).
        reference: A stored label column scored against the same physics labels (the label's own ranking; the
            evaluator, trained on a thresholded label, should be read beside it). None: none.
        max_views: At most this many views (0: all).
    """

    enabled: bool = True
    physics_label: LabelConfig = field(default_factory=_physics_label)
    reference: str | None = "analytic/gfo_margin"
    max_views: int = 0


def evaluator_ranking(scores: list[np.ndarray], labels: list[np.ndarray], groups: list[np.ndarray]) -> dict:
    """Pooled and per-object ROC-AUC of the evaluator's scores on labelled grasps (NaN labels left out).

    Args:
        scores, labels, groups: Per view, (G,) scores, (G,) 1/0/NaN labels and (G,) object ids.
    """
    s, y, g = (np.concatenate(x) if x else np.zeros(0) for x in (scores, labels, groups))
    ok = np.isfinite(y) & np.isfinite(s)
    s, y, g = s[ok], y[ok].astype(bool), g[ok]
    if not (0 < y.sum() < len(y)):
        return {"n": int(len(y)), "positives": int(y.sum()), "auc": None, "auc_per_object": None, "n_objects": 0}
    per, n_obj = per_object_auc(y, s, g)
    return {"n": int(len(y)), "positives": int(y.sum()), "auc": float(roc_auc(y, s)),
            "auc_per_object": finite_or_none(per), "n_objects": n_obj}


def split_ranking(reader: DatasetReader, split: str, label: LabelConfig, rc: SplitRankingConfig, sampler: Scorer,
                  rng: np.random.Generator) -> dict:
    """ROC-AUC of the evaluator on every stored grasp of the split's object views (:class:`SplitRankingConfig`).

    Args:
        reader: The dataset.
        split: Its object-wise split.
        label: The training label (``vs_label``).
        rc: Physics label, reference column, view cap.
        sampler: Anything with ``score(points, T_cam_grasp, seed) -> (N,)`` (``GraspSampler6DoF``).
        rng: Seeds of the per-view resampling.

    Returns:
        ``vs_label`` and ``vs_physics`` (as :func:`evaluator_ranking`), ``reference_vs_physics`` (the
        ``reference`` column's own ranking of the same grasps, NaN rows left out) and ``views``. Columns the
        dataset lacks count as NaN (no AUC), so a dataset without physics labels gives ``vs_physics`` with n = 0.
    """
    out: dict[str, list[np.ndarray]] = {"score": [], "label": [], "physics": [], "group": [], "ref": []}
    views = 0
    for shard in reader.shards("cloud", split):
        data = reader.read(shard)
        where = str(reader.root / shard.path)
        lab = apply_label(data, label, where=where)
        n = len(data["grasp_view"])
        if all(c in data for c, _, _ in rc.physics_label.conditions()):
            phys = apply_label(data, rc.physics_label, where=where)
            y_phys = np.where(phys.defined, phys.y, np.nan)
        else:  # a dataset made without physics labels: nothing to rank against
            y_phys = np.full(n, np.nan)
        key = column_key(rc.reference) if rc.reference is not None else None
        ref = np.asarray(data[key], dtype=np.float64) if key in data else np.full(n, np.nan)
        for row in range(len(data["points"])):
            obj = int(data["view_object_index"][row])
            sel = np.flatnonzero(data["grasp_view"] == row)
            pts = data["points"][row].astype(np.float64)
            pts = pts[np.all(np.isfinite(pts), axis=1)]
            if obj < 0 or len(sel) == 0 or len(pts) < 32 or (rc.max_views and views >= rc.max_views):
                continue  # scene views (several objects) have no per-object grouping
            out["score"].append(sampler.score(pts, data["grasp_pose"][sel].astype(np.float64),
                                              int(rng.integers(2**31 - 1))))
            out["label"].append(np.where(lab.defined[sel], lab.y[sel], np.nan))
            out["physics"].append(y_phys[sel])
            out["group"].append(np.full(len(sel), obj))
            out["ref"].append(ref[sel])
            views += 1
    report = {"views": views, "vs_label": evaluator_ranking(out["score"], out["label"], out["group"]),
              "vs_physics": evaluator_ranking(out["score"], out["physics"], out["group"]),
              "reference": rc.reference, "physics_label": describe_label(rc.physics_label)}
    if rc.reference is not None:
        report["reference_vs_physics"] = evaluator_ranking(out["ref"], out["physics"], out["group"])
    return report
