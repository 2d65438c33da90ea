"""Figures of the label report: ROC of each label, physics success against label quantiles, failure reasons.

Evaluation stage (pictures only): takes what :mod:`models.benchmark.label_report` computed and writes PNGs.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from models.benchmark.plots import Curve, _save, plot_roc

__all__ = ["success_by_quantile", "plot_label_report"]


def success_by_quantile(score: np.ndarray, y: np.ndarray, bins: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Physics success rate in each quantile bin of a score (pure; ties stay in one bin).

    Args:
        score: (N,) scores, larger = better.
        y: (N,) outcomes.
        bins: Number of quantile bins.

    Returns:
        (centres (B,) in [0, 1]: the bin's mid-quantile, rates (B,)); bins that ties left empty are dropped.
    """
    score, y = np.asarray(score, float), np.asarray(y, float)
    ranks = np.argsort(np.argsort(score, kind="mergesort"), kind="mergesort") / max(len(score) - 1, 1)
    # ties share the rank of their first member so they never straddle two bins
    _, first, inv = np.unique(score, return_index=True, return_inverse=True)
    ranks = ranks[first][inv]
    idx = np.minimum((ranks * bins).astype(int), bins - 1)
    centres, rates = [], []
    for b in range(bins):
        m = idx == b
        if m.any():
            centres.append((b + 0.5) / bins)
            rates.append(float(y[m].mean()))
    return np.asarray(centres), np.asarray(rates)


def plot_label_report(curves: Mapping[str, tuple], y: np.ndarray, reasons: Mapping[str, int], out: Path) -> None:
    """Write ``roc.png``, ``success_vs_label.png`` and ``failure_reasons.png`` to ``out``.

    Args:
        curves: label -> (fpr, tpr, auc, oriented scores of the scored grasps).
        y: (N,) outcomes of the scored grasps.
        reasons: failure reason name -> count.
        out: Output folder.
    """
    plot_roc([Curve(f, t, f"{k} ({a:.2f})") for k, (f, t, a, _) in curves.items()], out / "roc.png",
             "Analytic labels predicting physics success")
    fig = Figure(figsize=(6, 4))
    ax = fig.add_subplot()
    for key, (_, _, _, s) in curves.items():
        c, r = success_by_quantile(s, y)
        ax.plot(c, r, marker="o", ms=3, lw=1.2, label=key)
    ax.axhline(float(np.mean(y)) if len(y) else 0.0, color="0.6", ls="--", lw=1, label="base rate")
    ax.set(xlabel="label quantile (worst -> best)", ylabel="physics success rate", ylim=(0, 1.02),
           title="Physics success against each label")
    ax.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, out / "success_vs_label.png")
    fig = Figure(figsize=(6, 3.5))
    ax = fig.add_subplot()
    names = list(reasons)
    ax.barh(names[::-1], [reasons[n] for n in names][::-1], color="tab:blue")
    ax.set(xlabel="nominal trials", title="Physics outcomes")
    fig.tight_layout()
    _save(fig, out / "failure_reasons.png")
