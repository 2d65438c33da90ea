"""PNG figures for evaluation reports (matplotlib, Agg canvas; no pyplot global state).

Each function takes already-computed curves or arrays (see :mod:`models.metrics`) and writes one PNG, returning
its path. Plotting never computes metrics.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from models.metrics import Reliability

__all__ = ["Curve", "CropPanel", "plot_roc", "plot_pr", "plot_reliability", "plot_confusion", "plot_crop_grid",
           "plot_success", "plot_ceiling"]


@dataclass(frozen=True)
class Curve:
    """One curve: x (T,), y (T,), legend label (with its summary number)."""

    x: np.ndarray
    y: np.ndarray
    label: str


@dataclass(frozen=True)
class CropPanel:
    """One row of a crop grid: a title and (K,H,W) crops with one caption each."""

    title: str
    crops: np.ndarray
    captions: Sequence[str]


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=100)
    return path


def _empty_note(ax, curves: object) -> None:
    if not curves:
        ax.text(0.5, 0.5, "no label available", ha="center", va="center", transform=ax.transAxes)


def plot_roc(curves: Sequence[Curve], path: str | Path, title: str = "ROC") -> Path:
    """ROC curves (x = false positive rate, y = true positive rate) with the chance diagonal."""
    fig = Figure(figsize=(5, 5))
    ax = fig.add_subplot()
    fig.subplots_adjust(left=0.13, right=0.97, bottom=0.1, top=0.93)
    ax.plot([0, 1], [0, 1], color="0.7", lw=1, ls="--", label="chance")
    for c in curves:
        ax.plot(c.x, c.y, lw=1.5, label=c.label)
    _empty_note(ax, curves)
    ax.set(xlabel="false positive rate", ylabel="true positive rate", xlim=(0, 1), ylim=(0, 1.01), title=title)
    ax.legend(loc="lower right", fontsize=8)
    return _save(fig, path)


def plot_pr(curves: Sequence[Curve], path: str | Path, title: str = "Precision-recall") -> Path:
    """Precision-recall curves (x = recall, y = precision)."""
    fig = Figure(figsize=(5, 5))
    ax = fig.add_subplot()
    fig.subplots_adjust(left=0.13, right=0.97, bottom=0.1, top=0.93)
    for c in curves:
        ax.step(c.x, c.y, where="post", lw=1.5, label=c.label)
    _empty_note(ax, curves)
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1), ylim=(0, 1.01), title=title)
    ax.legend(loc="lower left", fontsize=8)
    return _save(fig, path)


def plot_reliability(bins: Mapping[str, Reliability], path: str | Path, title: str = "Reliability") -> Path:
    """Observed positive fraction against mean predicted probability per bin, with bin counts below."""
    fig = Figure(figsize=(5, 6))
    ax, axn = fig.subplots(2, 1, height_ratios=(3, 1), sharex=True)
    fig.subplots_adjust(left=0.14, right=0.97, bottom=0.08, top=0.94, hspace=0.08)
    ax.plot([0, 1], [0, 1], color="0.7", lw=1, ls="--", label="perfect calibration")
    width = None
    for name, r in bins.items():
        ok = r.count > 0
        ax.plot(r.mean_pred[ok], r.frac_pos[ok], marker="o", lw=1.5, label=f"{name} (ECE {r.ece:.3f})")
        centres = (r.edges[:-1] + r.edges[1:]) / 2
        width = (r.edges[1] - r.edges[0]) / max(len(bins), 1)
        offset = (list(bins).index(name) - (len(bins) - 1) / 2) * width
        axn.bar(centres + offset, r.count, width=width, label=name)
    _empty_note(ax, bins)
    ax.set(ylabel="observed positive fraction", xlim=(0, 1), ylim=(0, 1.01), title=title)
    ax.legend(loc="upper left", fontsize=8)
    axn.set(xlabel="predicted probability", ylabel="crops")
    return _save(fig, path)


def plot_confusion(matrices: Mapping[str, np.ndarray], path: str | Path, title: str = "Confusion") -> Path:
    """One panel per (2,2) ``[[tn, fp], [fn, tp]]`` matrix (rows: true class, columns: predicted)."""
    n = max(len(matrices), 1)
    fig = Figure(figsize=(3.6 * n, 3.8))
    axes = np.atleast_1d(fig.subplots(1, n))
    fig.subplots_adjust(left=0.75 / (3.6 * n), right=1 - 0.1 / (3.6 * n), bottom=0.1, top=0.8, wspace=0.45)
    for ax, (name, m) in zip(axes, matrices.items()):
        m = np.asarray(m)
        ax.imshow(m, cmap="Blues")
        for (i, j), v in np.ndenumerate(m):
            ax.text(j, i, f"{int(v)}", ha="center", va="center",
                    color="white" if v > m.max() / 2 else "black")
        ax.set(xticks=[0, 1], yticks=[0, 1], xticklabels=["pred 0", "pred 1"], yticklabels=["true 0", "true 1"],
               )
        ax.set_title(name.replace(" (", "\n("), fontsize=9)
    if not matrices:
        _empty_note(axes[0], matrices)
        axes[0].set_axis_off()
    fig.suptitle(title)
    return _save(fig, path)


def plot_crop_grid(panels: Sequence[CropPanel], path: str | Path, title: str = "") -> Path:
    """Rows of depth crops (each scaled to its own range, near = dark) drawn as one mosaic, one caption each."""
    k = max([len(p.crops) for p in panels] + [1])
    rows = max(len(panels), 1)
    side = max([p.crops.shape[1] for p in panels if len(p.crops)] + [32])
    pad, head, foot = side // 8 + 1, side // 2, side // 3
    cell_w, cell_h = side + pad, head + side + foot
    mosaic = np.ones((rows * cell_h, k * cell_w))
    fig = Figure(figsize=(0.95 * k + 0.3, 1.45 * rows + 0.4))
    ax = fig.add_axes((0.01, 0.01, 0.98, 0.92 if title else 0.98))
    ax.set_axis_off()
    for r, panel in enumerate(panels):
        for j, crop in enumerate(panel.crops):
            valid = crop[np.isfinite(crop) & (crop > 0)]
            lo, hi = (float(valid.min()), float(valid.max())) if valid.size else (0.0, 1.0)
            tile = np.clip((np.nan_to_num(crop, nan=hi) - lo) / max(hi - lo, 1e-9), 0, 1)
            y0, x0 = r * cell_h + head, j * cell_w
            mosaic[y0:y0 + tile.shape[0], x0:x0 + tile.shape[1]] = tile
    ax.imshow(mosaic, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    for r, panel in enumerate(panels):
        ax.text(0, r * cell_h + head * 0.8, panel.title, fontsize=8, va="bottom")
        for j, cap in enumerate(panel.captions):
            ax.text(j * cell_w + side / 2, r * cell_h + head + side + 1, cap, fontsize=6, ha="center", va="top")
    if not any(len(p.crops) for p in panels):
        ax.text(0.5, 0.5, "no crops", ha="center", va="center", transform=ax.transAxes)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def plot_success(summary: Mapping[str, Mapping], path: str | Path, confidence: float = 0.95) -> Path:
    """Bar chart of the policies' success rates with their Wilson intervals (the policy benchmark's figure).

    Args:
        summary: Policy name -> {"success_rate", "ci": (lo, hi), "trials"} (``policy_eval.summarise``).
        path: PNG to write.
        confidence: Confidence level of the intervals (for the title).
    """
    names = list(summary)
    rate = np.array([summary[n]["success_rate"] for n in names], dtype=float)
    ci = np.array([summary[n]["ci"] for n in names], dtype=float).reshape(-1, 2)
    err = np.stack([rate - ci[:, 0], ci[:, 1] - rate])
    colours = {"gqcnn": "#1f77b4", "vae": "#ff7f0e", "random": "#7f7f7f", "oracle": "#2ca02c"}
    fig = Figure(figsize=(1.4 * len(names) + 2, 3.6), dpi=120)
    ax = fig.add_subplot(1, 1, 1)
    ax.bar(names, 100 * rate, yerr=100 * err, capsize=6, color=[colours.get(n, "#9467bd") for n in names])
    for i, r in enumerate(rate):
        ax.text(i, 100 * ci[i, 1] + 2, f"{100 * r:.0f}%", ha="center", va="bottom", fontsize=9)
    ax.set_ylim(0, 110)
    ax.set_ylabel("grasp success (%)")
    n = max((summary[k]["trials"] for k in names), default=0)
    ax.set_title(f"closed-loop success, {int(round(100 * confidence))}% Wilson CI ({n} trials per policy)",
                 fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def plot_ceiling(summary: Mapping[str, Mapping], ks: Sequence[int], path: str | Path,
                 target: float | None = None) -> Path:
    """Candidate ceiling (:mod:`models.benchmark.candidate_ceiling`): per curve, the measured success of the
    candidate re-ranked by its selection executions (solid, a lower bound on a perfect ranker) and the hindsight
    best (dashed, an upper bound) among the first k candidates, against k; the pick's re-execution as a cross at
    k = 1; ``target`` (a rate) as a dotted line."""
    fig = Figure(figsize=(8, 4))
    ax = fig.add_subplot()
    fig.subplots_adjust(left=0.09, right=0.6, bottom=0.13, top=0.95)
    ks = list(ks)
    for i, (name, s) in enumerate(summary.items()):
        colour = f"C{i}"
        label = "mesh pool" if name == "oracle" else name
        ax.plot(ks, [100 * s["reranked"][k] for k in ks], "-o", color=colour, label=f"{label}: re-ranked")
        ax.plot(ks, [100 * s["hindsight"][k] for k in ks], "--", color=colour, label=f"{label}: hindsight best")
        if s.get("pick_success") is not None:
            ax.plot([ks[0]], [100 * s["pick_success"]], "x", color=colour, ms=9, label=f"{label}: pick re-executed")
    if target is not None:
        ax.axhline(100 * target, color="0.4", ls=":", lw=1, label=f"target {100 * target:.0f}%")
    ax.set_xscale("log", base=2)
    ax.set_xticks(ks, [str(k) for k in ks])
    ax.set_ylim(0, 100)
    ax.set_xlabel("first k candidates")
    ax.set_ylabel("success of the executed grasp, %")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    return _save(fig, path)
