"""Bar chart of the clutter benchmark: grasp success (graspq's and VGN's criterion) and declutter rate per policy,
with bootstrap intervals.

Closed-loop benchmark stage: :func:`models.benchmark.clutter.evaluate` calls :func:`plot_clutter` on its summary
(no plotting lives in the metric code).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_clutter"]


def plot_clutter(summary: dict[str, dict], path: str | Path, *, scene: str, confidence: float = 0.95,
                 rounds: int | None = None) -> tuple[str, ...]:
    """Grouped bars (GSR, GSR by VGN's criterion when the summary has it, DR) per policy with their intervals, as a PNG.

    Args:
        summary: ``policies`` of the report: name -> {"gsr", "gsr_ci", "gsr_vgn", "gsr_vgn_ci", "dr", "dr_ci", ...}
            (fractions; a summary without ``gsr_vgn`` draws two bars).
        path: Output PNG.
        scene: Scene kind for the title.
        confidence: Interval level for the title.
        rounds: Rounds per policy for the title.

    Returns:
        The summary keys drawn, in bar order.
    """
    import matplotlib  # deferred: matplotlib (heavy; only when drawing), Agg set before pyplot

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: as above

    names = list(summary)
    x = np.arange(len(names))
    bars = [("gsr", "#1f77b4", "grasp success"), ("gsr_vgn", "#9ecae1", "held after the lift (VGN)"),
            ("dr", "#2ca02c", "declutter")]
    bars = [b for b in bars if all(b[0] in summary[n] for n in names)]
    width = 0.76 / len(bars)
    fig, ax = plt.subplots(figsize=(0.8 * len(bars) * len(names) + 2.4, 3.6), dpi=120)
    for k, (key, colour, label) in enumerate(bars):
        val = np.array([np.nan if summary[n][key] is None else summary[n][key] for n in names], dtype=float)
        ci = np.array([[np.nan if c is None else c for c in summary[n][f"{key}_ci"]] for n in names], dtype=float)
        err = np.nan_to_num(np.stack([val - ci[:, 0], ci[:, 1] - val]), nan=0.0)
        pos = x + (k - (len(bars) - 1) / 2) * width
        ax.bar(pos, 100 * np.nan_to_num(val), 0.95 * width, yerr=100 * err, capsize=3, color=colour, label=label)
        for xi, v, hi in zip(pos, val, ci[:, 1]):
            if np.isfinite(v):
                ax.text(xi, 100 * (hi if np.isfinite(hi) else v) + 2, f"{100 * v:.0f}", ha="center", va="bottom",
                        fontsize=8)
    ax.set_xticks(x, names)
    ax.set_ylim(0, 130)
    ax.set_yticks(range(0, 101, 20))
    ax.set_ylabel("%")
    ax.legend(loc="upper center", fontsize=8, ncol=len(bars), frameon=False)
    ax.set_title(f"clutter removal ({scene}{f', {rounds} rounds' if rounds else ''}), "
                 f"{int(round(100 * confidence))}% bootstrap CI", fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return tuple(b[0] for b in bars)
