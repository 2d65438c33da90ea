"""Learned vs analytic grasp quality on held-out objects: ``python eval.py --config configs/eval/gqcnn.yaml``.

Scores every crop of a split (``test`` by default: objects never seen in training) with a trained GQ-CNN and
compares it, side by side with the analytic metric itself (robust epsilon used as a score), against the binary
labels of the config (an analytic and a physics label by default):

* threshold metrics (accuracy, precision, recall, F1 at ``threshold``), ranking metrics (ROC-AUC, average
  precision), calibration (ECE, reliability bins; probabilities only) per (predictor, label) pair;
* Spearman rank correlation of each score with the continuous labels (robust epsilon, physics success rate).

A label whose columns are absent, or whose rows are all NaN, is reported as unavailable with a reason, never as
zero. Writes ``report.json``, ``report.md`` and ``roc.png``, ``pr.png``, ``reliability.png``, ``confusion.png``,
``crops_confident.png`` into ``out``.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from dataset_gen.config import require_fields, to_dict
from dataset_gen.job.storage import DatasetReader, ShardRecord, atomic_write_bytes, atomic_write_json, open_dataset
from models.benchmark import plots
from models.checkpoint import read_checkpoint, require_dataset_root
from models.common import set_threads
from models.config import DataRef
from models.gqcnn.net import GQCNN, KIND, GQCNNInputError
from models.label_rules import DEFAULT_RULES, LabelConfig, apply_label, column_key, describe_label
from models.metrics import (
    binary_report,
    per_object_auc,
    precision_recall_curve,
    reliability_bins,
    roc_curve,
    spearman,
)
from models.report import json_safe

__all__ = ["Config", "evaluate", "DEXNET2_ACCURACY", "TARGET_ROC_AUC"]

log = logging.getLogger(__name__)

DEXNET2_ACCURACY = 0.859  # Dex-Net 2.0 GQ-CNN classification accuracy on held-out objects (Mahler et al., 2017)
TARGET_ROC_AUC = 0.90
GQCNN_NAME = "gqcnn"


def _default_labels() -> dict[str, LabelConfig]:
    return {"analytic": LabelConfig(rules=dict(DEFAULT_RULES)),
            "physics": LabelConfig(rules={"physics/success_rate": {">=": 0.5}})}


@dataclass(frozen=True)
class Config:
    """GQ-CNN evaluation config (``configs/eval/gqcnn*.yaml``).

    Attributes:
        kind: Always ``gqcnn``.
        checkpoint: A ``gqcnn`` checkpoint (``<run>/checkpoints/best.ckpt``).
        data: Dataset (``data.root``); null: the folder the checkpoint records (``dataset.root``).
        split: Manifest split to evaluate (``test``: held-out objects).
        out: Report folder.
        labels: Name -> binary label definition; each is a column of the report.
        primary_label: Label used for the crop grid (falls back to the first available one).
        threshold: GQ-CNN probability at or above which a grasp is predicted good.
        analytic_score: Stored label column used as the analytic predictor (the best label of docs/labels.md).
        analytic_threshold: Analytic score at or above which a grasp is predicted good.
        spearman_keys: Continuous label columns each score is rank-correlated with.
        reliability_bins: Equal-width bins of the reliability diagram and ECE.
        batch_size: Inference batch size.
        threads: torch CPU threads.
        grid_crops: Crops per row of ``crops_confident.png``.
    """

    kind: Literal["gqcnn"] = "gqcnn"
    checkpoint: str = "runs/gqcnn/checkpoints/best.ckpt"
    data: DataRef = field(default_factory=DataRef)
    split: str = "test"
    out: str = "runs/gqcnn_eval"
    labels: dict[str, LabelConfig] = field(default_factory=_default_labels)
    primary_label: str = "analytic"
    threshold: float = 0.5
    analytic_score: str = "analytic/gfo_margin"
    analytic_threshold: float = 1.0
    spearman_keys: tuple[str, ...] = ("analytic/robust_epsilon", "physics/success_rate")
    reliability_bins: int = 10
    batch_size: int = 2048
    threads: int = 2
    grid_crops: int = 8

    def __post_init__(self) -> None:
        require_fields(self, (
            ("threshold", 0.0 <= self.threshold <= 1.0, "a probability in [0, 1]"),
            ("analytic_threshold", math.isfinite(self.analytic_threshold), "a finite number"),
            ("reliability_bins", self.reliability_bins >= 1, ">= 1"),
            ("batch_size", self.batch_size >= 1, ">= 1"),
            ("threads", self.threads >= 1, ">= 1"),
            ("grid_crops", self.grid_crops >= 1, ">= 1"),
        ))


@dataclass
class _Scored:
    """Every crop of the split: learned score, label columns (NaN where a shard lacks one), provenance."""

    score: np.ndarray
    columns: dict[str, np.ndarray]
    present: set[str]
    shard: np.ndarray
    row: np.ndarray
    shards: list[ShardRecord]
    predict_s: float


def _score_split(model: GQCNN, reader: DatasetReader, split: str, columns: list[str], batch_size: int) -> _Scored:
    shards = reader.shards("image", split)
    scores, cols, sid, rid = [], {c: [] for c in columns}, [], []
    present: set[str] = set()
    predict_s = 0.0
    for i, rec in enumerate(shards):
        arrays = reader.read(rec)
        if "crop" not in arrays or "grasp_depth" not in arrays:
            raise GQCNNInputError(f"{reader.root}/{rec.path}: image shard lacks crop/grasp_depth")
        t = time.perf_counter()
        try:
            scores.append(model.predict(arrays["crop"], arrays["grasp_depth"], batch_size=batch_size))
        except GQCNNInputError as exc:
            raise GQCNNInputError(f"{reader.root}/{rec.path}: {exc}") from None
        predict_s += time.perf_counter() - t
        m = arrays["crop"].shape[0]
        for c in columns:
            if c in arrays:
                present.add(c)
                cols[c].append(np.asarray(arrays[c], np.float64))
            else:
                cols[c].append(np.full(m, np.nan))
        sid.append(np.full(m, i, np.int64))
        rid.append(np.arange(m))

    def cat(parts: list, dtype) -> np.ndarray:
        return np.concatenate(parts) if parts else np.zeros(0, dtype)

    return _Scored(score=cat(scores, np.float32).astype(np.float64),
                   columns={c: cat(v, np.float64) for c, v in cols.items()}, present=present,
                   shard=cat(sid, np.int64), row=cat(rid, np.int64), shards=shards, predict_s=predict_s)


def _label_outcome(scored: _Scored, name: str, label: LabelConfig) -> dict:
    """Label summary plus the ``y``/``defined`` arrays, or ``available: False`` with a reason."""
    info = {"name": name, "definition": describe_label(label), "available": False}
    absent = [c for c in label.columns if c not in scored.present]
    if absent:
        return {**info, "reason": f"column(s) {absent} not in the dataset"}
    res = apply_label(scored.columns, label)
    n = int(scored.score.size)
    if not res.defined.any():
        return {**info, "reason": f"all {n} rows are NaN (label not computed)", "rows": n, "dropped_nan": n}
    return {**info, "available": True, "rows": n, "defined": int(res.defined.sum()), "dropped_nan": res.n_dropped,
            "positives": res.n_pos, "y": res.y, "mask": res.defined}


def _predictors(cfg: Config, scored: _Scored) -> dict[str, dict]:
    preds = {GQCNN_NAME: {"score": scored.score, "threshold": cfg.threshold, "probability": True, "column": None}}
    col = column_key(cfg.analytic_score)
    if col in scored.present:
        preds[cfg.analytic_score.split("/")[-1]] = {
            "score": scored.columns[col], "threshold": cfg.analytic_threshold, "probability": False, "column": col}
    return preds


def _pair_report(pred: dict, lab: dict, label_cfg: LabelConfig, n_bins: int,
                 groups: np.ndarray | None = None) -> tuple[dict, dict | None]:
    """Metrics of one predictor against one label, and the arrays needed for plots (None when unavailable).

    With ``groups`` (each row's object index) the report also has ``roc_auc_per_object`` (:func:`per_object_auc`).
    """
    if not lab["available"]:
        return {"available": False, "reason": f"label unavailable: {lab['reason']}"}, None
    if pred["column"] is not None and pred["column"] in label_cfg.columns:
        return {"available": False, "reason": "label is defined by this score (circular)"}, None
    mask = lab["mask"] & np.isfinite(pred["score"])
    y, s = lab["y"][mask], pred["score"][mask]
    if not y.size:
        return {"available": False, "reason": "no row has both a defined label and a finite score"}, None
    rep = binary_report(y, s, threshold=pred["threshold"], is_probability=pred["probability"], n_bins=n_bins)
    dropped = int((lab["mask"] & ~np.isfinite(pred["score"])).sum())
    out = {"available": True, **rep.to_dict(), "score_nan_dropped": dropped}
    if groups is not None:
        out["roc_auc_per_object"], out["n_objects_auc"] = per_object_auc(y.astype(bool), s, groups[mask])
    arrays = {"y": y, "score": s, "mask": mask}
    return out, arrays


def _spearman_table(preds: dict[str, dict], scored: _Scored, keys: tuple[str, ...]) -> list[dict]:
    table = []
    for pname, pred in preds.items():
        for key in keys:
            col = column_key(key)
            if pred["column"] == col:
                continue
            entry = {"score": pname, "against": key.removeprefix("label/")}
            if col not in scored.present:
                table.append({**entry, "available": False, "reason": f"column {col!r} not in the dataset"})
                continue
            ok = np.isfinite(scored.columns[col]) & np.isfinite(pred["score"])
            if ok.sum() < 2:
                table.append({**entry, "available": False, "reason": "fewer than 2 rows with finite values"})
                continue
            table.append({**entry, "available": True, "n": int(ok.sum()),
                          "rho": spearman(pred["score"][ok], scored.columns[col][ok])})
    return table


def _crop_panels(reader: DatasetReader, scored: _Scored, pair: dict, threshold: float, k: int) -> list:
    """Most confident right and wrong GQ-CNN predictions (true/false positives/negatives), ``k`` crops each."""
    idx = np.flatnonzero(pair["mask"])
    y, s = pair["y"], pair["score"]
    pred = s >= threshold
    conf = np.abs(s - threshold)
    groups = [("confident right: true positives", y & pred), ("confident right: true negatives", ~y & ~pred),
              ("confident wrong: false positives", ~y & pred), ("confident wrong: false negatives", y & ~pred)]
    chosen = []
    for title, m in groups:
        cand = np.flatnonzero(m)
        top = cand[np.argsort(-conf[cand], kind="stable")[:k]]
        chosen.append((title, idx[top], s[top], y[top]))
    need = np.unique(np.concatenate([c[1] for c in chosen]))
    cache: dict[int, np.ndarray] = {}
    for sh in np.unique(scored.shard[need]):
        cache[int(sh)] = reader.read(scored.shards[int(sh)], ["crop"])["crop"]
    panels = []
    for title, rows, sc, yy in chosen:
        crops = (np.stack([cache[int(scored.shard[r])][scored.row[r]] for r in rows]) if rows.size
                 else np.zeros((0, 1, 1), np.float32))
        panels.append(plots.CropPanel(title=f"{title} ({rows.size})", crops=crops,
                                      captions=[f"p={v:.2f} y={int(t)}" for v, t in zip(sc, yy)]))
    return panels


def _fmt(v: object) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def _markdown(report: dict) -> str:
    lines = [f"# GQ-CNN evaluation ({report['split']} split)", "",
             f"- checkpoint: `{report['checkpoint']}`",
             f"- dataset: `{report['dataset']}`: {report['n_crops']} crops of {report['n_objects']} held-out objects",
             f"- trained on label: {report['trained_label']}", "", "## Labels", "",
             "| label | definition | available | defined rows | dropped (NaN) | positives |",
             "|---|---|---|---|---|---|"]
    for name, lab in report["labels"].items():
        avail = "yes" if lab["available"] else f"no: {lab['reason']}"
        lines.append(f"| {name} | {lab['definition']} | {avail} | {_fmt(lab.get('defined'))} | "
                     f"{_fmt(lab.get('dropped_nan'))} | {_fmt(lab.get('positives'))} |")
    cols = ["n", "pos_rate", "threshold", "accuracy", "precision", "recall", "f1", "roc_auc", "roc_auc_per_object",
            "average_precision", "ece"]
    lines += ["", "## Scores against labels", "",
              "| predictor | label | " + " | ".join(c.replace("_", " ") for c in cols) + " |",
              "|---|---|" + "---|" * len(cols)]
    for pname, per_label in report["predictors"].items():
        for lname, rep in per_label.items():
            if rep["available"]:
                lines.append(f"| {pname} | {lname} | " + " | ".join(_fmt(rep.get(c)) for c in cols) + " |")
            else:
                lines.append(f"| {pname} | {lname} | unavailable: {rep['reason']} |" + " |" * (len(cols) - 1))
    lines += ["", "## Rank correlation (Spearman)", "", "| score | against | n | rho |", "|---|---|---|---|"]
    for e in report["spearman"]:
        if e["available"]:
            lines.append(f"| {e['score']} | {e['against']} | {e['n']} | {_fmt(e['rho'])} |")
        else:
            lines.append(f"| {e['score']} | {e['against']} | unavailable: {e['reason']} | |")
    lines += ["", "## Targets", ""] + [f"- {t}" for t in report["target_lines"]]
    lines += ["", "Plots: roc.png, pr.png, reliability.png, confusion.png, crops_confident.png", ""]
    return "\n".join(lines)


def _target_lines(report: dict) -> list[str]:
    rep = report["predictors"][GQCNN_NAME].get("analytic", {"available": False})
    if not rep.get("available"):
        return ["GQ-CNN vs analytic label: unavailable"]
    auc, acc = rep["roc_auc"], rep["accuracy"]
    met = "met" if auc is not None and auc >= TARGET_ROC_AUC else "NOT met"
    per = rep.get("roc_auc_per_object")
    return [f"held-out ROC-AUC vs analytic label: {_fmt(auc)} (target >= {TARGET_ROC_AUC:.2f}: {met}); per object "
            f"{_fmt(per)} over {rep.get('n_objects_auc', 0)} objects with both outcomes",
            f"held-out accuracy vs analytic label: {_fmt(acc)} (Dex-Net 2.0 GQ-CNN: {DEXNET2_ACCURACY:.3f})"]


def _write_figures(out: Path, cfg: Config, reader: DatasetReader, scored, arrays: dict, table: dict,
                   reliability: dict) -> None:
    """ROC, precision-recall, reliability, confusion and confident-crop figures of an evaluation (PNGs in ``out``)."""
    roc, pr, conf = [], [], {}
    for (pn, ln), a in arrays.items():
        rep = table[pn][ln]
        fpr, tpr, _ = roc_curve(a["y"], a["score"])
        prec, rec, _ = precision_recall_curve(a["y"], a["score"])
        roc.append(plots.Curve(fpr, tpr, f"{pn} vs {ln} (AUC {_fmt(rep['roc_auc'])})"))
        pr.append(plots.Curve(rec, prec, f"{pn} vs {ln} (AP {_fmt(rep['average_precision'])})"))
        conf[f"{pn} vs {ln} (t={rep['threshold']:g})"] = np.array([[rep["tn"], rep["fp"]], [rep["fn"], rep["tp"]]])
    plots.plot_roc(roc, out / "roc.png", title=f"ROC, {cfg.split} objects")
    plots.plot_pr(pr, out / "pr.png", title=f"Precision-recall, {cfg.split} objects")
    plots.plot_reliability(reliability, out / "reliability.png", title="GQ-CNN calibration")
    plots.plot_confusion(conf, out / "confusion.png", title="Confusion (rows: true, columns: predicted)")
    grid_label = cfg.primary_label if (GQCNN_NAME, cfg.primary_label) in arrays else next(
        (ln for (pn, ln) in arrays if pn == GQCNN_NAME), None)
    panels = (_crop_panels(reader, scored, arrays[(GQCNN_NAME, grid_label)], cfg.threshold, cfg.grid_crops)
              if grid_label else [])
    plots.plot_crop_grid(panels, out / "crops_confident.png",
                         title=f"GQ-CNN vs {grid_label} label" if grid_label else "no label available")


def evaluate(cfg: Config) -> str:
    """Run the evaluation; returns the path of ``report.json``.

    Raises:
        models.checkpoint.CheckpointError: Missing checkpoint or one of another kind.
        models.gqcnn.net.GQCNNInputError: The dataset's crops do not fit the model.
        dataset_gen.job.storage.StorageError: Missing or corrupt dataset files.
    """
    set_threads(cfg.threads)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = read_checkpoint(cfg.checkpoint, (KIND,))
    model = GQCNN.from_loaded(ckpt, where=cfg.checkpoint)
    train_cfg = ckpt["graspq"].get("config") or {}
    root = cfg.data.root or require_dataset_root(ckpt["graspq"], cfg.checkpoint)
    reader = open_dataset(root)
    columns = sorted({c for lab in cfg.labels.values() for c in lab.columns} | {"object_index"}
                     | {column_key(cfg.analytic_score)} | {column_key(k) for k in cfg.spearman_keys})
    scored = _score_split(model, reader, cfg.split, columns, cfg.batch_size)
    if scored.score.size == 0:
        raise ValueError(f"{root}: split {cfg.split!r} has no image crops to evaluate")

    labels = {name: _label_outcome(scored, name, lab) for name, lab in cfg.labels.items()}
    preds = _predictors(cfg, scored)
    table: dict[str, dict] = {}
    arrays: dict[tuple[str, str], dict] = {}
    for pname, pred in preds.items():
        table[pname] = {}
        for lname, lab in labels.items():
            table[pname][lname], arr = _pair_report(pred, lab, cfg.labels[lname], cfg.reliability_bins,
                                                    scored.columns.get("object_index"))
            if arr is not None:
                arrays[(pname, lname)] = arr

    trained_label = train_cfg.get("data", {}).get("label")
    try:
        trained = describe_label(LabelConfig(**trained_label)) if trained_label else "unknown"
    except (TypeError, ValueError):
        trained = str(trained_label)
    reliability = {f"{GQCNN_NAME} vs {ln}": reliability_bins(a["y"], a["score"], cfg.reliability_bins)
                   for (pn, ln), a in arrays.items() if preds[pn]["probability"]}
    report = {
        "kind": KIND, "checkpoint": str(cfg.checkpoint), "dataset": str(root), "split": cfg.split,
        "n_crops": int(scored.score.size), "n_objects": len({s.object_index for s in scored.shards}),
        "trained_label": trained, "config": to_dict(cfg),
        "labels": {n: {k: v for k, v in lab.items() if k not in ("y", "mask")} for n, lab in labels.items()},
        "predictors": table,
        "spearman": _spearman_table(preds, scored, cfg.spearman_keys),
        "reliability": {n: {"edges": r.edges, "count": r.count, "mean_pred": r.mean_pred, "frac_pos": r.frac_pos,
                            "ece": r.ece} for n, r in reliability.items()},
        "timing": {"predict_s": scored.predict_s,
                   "crops_per_s": scored.score.size / scored.predict_s if scored.predict_s > 0 else None},
    }
    report["target_lines"] = _target_lines(report)

    _write_figures(out, cfg, reader, scored, arrays, table, reliability)

    clean = json_safe(report)
    atomic_write_json(out / "report.json", clean)
    atomic_write_bytes(out / "report.md", _markdown(clean).encode())
    for line in report["target_lines"]:
        print(f"gqcnn eval: {line}")
    return str(out / "report.json")
