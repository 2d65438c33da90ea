"""Binary classification metrics, calibration and rank correlation (pure numpy, no plotting).

Conventions: ``y`` is a (N,) array of 0/1 (bool or number) ground truth, ``score`` a (N,) float array where
larger means "more likely positive". Undefined quantities are NaN, never 0: ROC-AUC and average precision with a
single class present, precision with no predicted positive, Spearman correlation of a constant array.
The curves follow scikit-learn's definitions (``roc_curve(drop_intermediate=False)``,
``precision_recall_curve``, ``average_precision_score``, ``calibration_curve(strategy="uniform")``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = [
    "MetricsError",
    "Confusion",
    "confusion",
    "roc_curve",
    "roc_auc",
    "per_object_auc",
    "precision_recall_curve",
    "average_precision",
    "Reliability",
    "reliability_bins",
    "expected_calibration_error",
    "rankdata",
    "spearman",
    "BinaryReport",
    "binary_report",
]


class MetricsError(ValueError):
    """Inputs of a metric have mismatched shapes or non-binary labels."""


def _check(y: np.ndarray, score: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    y = np.asarray(y)
    score = np.asarray(score, dtype=np.float64)
    if y.ndim != 1 or score.shape != y.shape:
        raise MetricsError(f"expected y and score of one shape (N,), got {y.shape} and {score.shape}")
    if y.dtype != bool:
        if not np.all((y == 0) | (y == 1)):
            raise MetricsError("y: expected binary labels (0/1 or bool)")
        y = y.astype(bool)
    if not np.all(np.isfinite(score)):
        raise MetricsError("score: expected finite values (drop NaN rows first)")
    return y, score


def _div(a: float, b: float) -> float:
    return float(a) / float(b) if b else float("nan")


@dataclass(frozen=True)
class Confusion:
    """Counts at one threshold (``score >= threshold`` predicts positive)."""

    tn: int
    fp: int
    fn: int
    tp: int

    @property
    def n(self) -> int:
        return self.tn + self.fp + self.fn + self.tp

    @property
    def accuracy(self) -> float:
        return _div(self.tp + self.tn, self.n)

    @property
    def precision(self) -> float:
        return _div(self.tp, self.tp + self.fp)

    @property
    def recall(self) -> float:
        return _div(self.tp, self.tp + self.fn)

    @property
    def f1(self) -> float:
        return _div(2 * self.tp, 2 * self.tp + self.fp + self.fn)

    def matrix(self) -> np.ndarray:
        """(2,2) int64 ``[[tn, fp], [fn, tp]]`` (rows: true class, columns: predicted class)."""
        return np.array([[self.tn, self.fp], [self.fn, self.tp]], dtype=np.int64)


def confusion(y: np.ndarray, score: np.ndarray, threshold: float = 0.5) -> Confusion:
    """Confusion counts of ``score >= threshold`` against ``y``."""
    y, score = _check(y, score)
    pred = score >= threshold
    return Confusion(tn=int((~y & ~pred).sum()), fp=int((~y & pred).sum()), fn=int((y & ~pred).sum()),
                     tp=int((y & pred).sum()))


def _cumulative_counts(y: np.ndarray, score: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """False/true positive counts when thresholding at each distinct score, from the highest down."""
    if score.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0)
    order = np.argsort(-score, kind="mergesort")
    s = score[order]
    yt = y[order].astype(np.int64)
    last = np.r_[np.flatnonzero(np.diff(s)), yt.size - 1]  # last index of each run of equal scores
    tps = np.cumsum(yt)[last]
    fps = (last + 1) - tps
    return fps, tps, s[last]


def roc_curve(y: np.ndarray, score: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ROC curve over all distinct thresholds.

    Returns:
        (fpr, tpr, thresholds), each (T+1,), starting at (0, 0) with threshold +inf; NaN rates for a missing class.
    """
    y, score = _check(y, score)
    fps, tps, thr = _cumulative_counts(y, score)
    fps = np.r_[0, fps]
    tps = np.r_[0, tps]
    n_pos, n_neg = tps[-1], fps[-1]  # the leading 0 makes these defined for N = 0 too
    fpr = fps / n_neg if n_neg else np.full(fps.shape, np.nan)
    tpr = tps / n_pos if n_pos else np.full(tps.shape, np.nan)
    return fpr, tpr, np.r_[np.inf, thr]


def roc_auc(y: np.ndarray, score: np.ndarray) -> float:
    """Area under the ROC curve (ties count one half); NaN when only one class is present."""
    fpr, tpr, _ = roc_curve(y, score)
    if fpr.size < 2 or np.isnan(fpr[-1]) or np.isnan(tpr[-1]):
        return float("nan")
    return float(np.trapezoid(tpr, fpr))


def per_object_auc(y: np.ndarray, score: np.ndarray, groups: np.ndarray) -> tuple[float, int]:
    """Mean ROC-AUC over the groups (objects) that have both outcomes, and how many such groups there are.

    Args:
        y: (N,) bool labels; score: (N,) scores; groups: (N,) group id of each row.

    Returns:
        (mean AUC, number of groups averaged); NaN and 0 when no group has both outcomes.
    """
    aucs = []
    for g in np.unique(groups):
        sel = groups == g
        if 0 < int(y[sel].sum()) < int(sel.sum()):
            aucs.append(roc_auc(y[sel], score[sel]))
    return (float(np.mean(aucs)) if aucs else float("nan")), len(aucs)


def precision_recall_curve(y: np.ndarray, score: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Precision-recall pairs, recall decreasing, ending at (precision 1, recall 0) as scikit-learn does.

    Returns:
        (precision, recall, thresholds): (T+1,), (T+1,), (T,) with thresholds increasing; NaN recall when
        there is no positive.
    """
    y, score = _check(y, score)
    fps, tps, thr = _cumulative_counts(y, score)
    precision = tps / (tps + fps)
    recall = tps / tps[-1] if tps.size and tps[-1] else np.full(tps.shape, np.nan)
    return np.r_[precision[::-1], 1.0], np.r_[recall[::-1], 0.0], thr[::-1]


def average_precision(y: np.ndarray, score: np.ndarray) -> float:
    """Average precision ``sum_n (R_n - R_{n-1}) P_n`` (no interpolation); NaN without positives."""
    y, score = _check(y, score)
    if not y.any():
        return float("nan")
    precision, recall, _ = precision_recall_curve(y, score)
    return float(-np.sum(np.diff(recall) * precision[:-1]))


@dataclass(frozen=True)
class Reliability:
    """Equal-width reliability bins of predicted probabilities in [0, 1].

    Attributes:
        edges: (B+1,) bin edges; bin i holds ``edges[i] < p <= edges[i+1]`` (the first bin includes 0), as
            ``sklearn.calibration.calibration_curve`` bins.
        count: (B,) rows per bin.
        mean_pred: (B,) mean predicted probability per bin (NaN for empty bins).
        frac_pos: (B,) observed positive fraction per bin (NaN for empty bins).
    """

    edges: np.ndarray
    count: np.ndarray
    mean_pred: np.ndarray
    frac_pos: np.ndarray

    @property
    def ece(self) -> float:
        """Expected calibration error ``sum_i n_i / N |frac_pos_i - mean_pred_i|`` (NaN when empty)."""
        n = self.count.sum()
        if not n:
            return float("nan")
        ok = self.count > 0
        return float(np.sum(self.count[ok] / n * np.abs(self.frac_pos[ok] - self.mean_pred[ok])))


def reliability_bins(y: np.ndarray, prob: np.ndarray, n_bins: int = 10) -> Reliability:
    """Bin predicted probabilities ``prob`` (N,) in [0, 1] into ``n_bins`` equal-width bins."""
    y, prob = _check(y, prob)
    if n_bins < 1:
        raise MetricsError(f"n_bins: expected >= 1, got {n_bins}")
    if prob.size and (prob.min() < 0 or prob.max() > 1):
        raise MetricsError("prob: expected probabilities in [0, 1]")
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    idx = np.clip(np.searchsorted(edges[1:-1], prob, side="left"), 0, n_bins - 1)
    count = np.bincount(idx, minlength=n_bins)
    sum_p = np.bincount(idx, weights=prob, minlength=n_bins)
    sum_y = np.bincount(idx, weights=y.astype(np.float64), minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_pred = np.where(count > 0, sum_p / count, np.nan)
        frac_pos = np.where(count > 0, sum_y / count, np.nan)
    return Reliability(edges=edges, count=count, mean_pred=mean_pred, frac_pos=frac_pos)


def expected_calibration_error(y: np.ndarray, prob: np.ndarray, n_bins: int = 10) -> float:
    """ECE over ``n_bins`` equal-width bins (see :class:`Reliability`)."""
    return reliability_bins(y, prob, n_bins).ece


def rankdata(x: np.ndarray) -> np.ndarray:
    """Ranks 1..N of a (N,) array, ties getting their average rank (as ``scipy.stats.rankdata``)."""
    x = np.asarray(x, dtype=np.float64)
    order = np.argsort(x, kind="mergesort")
    xs = x[order]
    starts = np.r_[0, np.flatnonzero(np.diff(xs)) + 1]
    ends = np.r_[starts[1:], xs.size]
    avg = (starts + ends + 1) / 2.0  # mean of ranks starts+1 .. ends
    ranks = np.empty(x.size, dtype=np.float64)
    ranks[order] = np.repeat(avg, ends - starts)
    return ranks


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman rank correlation of two (N,) arrays; NaN when N < 2 or either is constant."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise MetricsError(f"expected two arrays of one shape (N,), got {a.shape} and {b.shape}")
    if a.size < 2:
        return float("nan")
    ra, rb = rankdata(a) - (a.size + 1) / 2.0, rankdata(b) - (a.size + 1) / 2.0
    den = np.sqrt(np.sum(ra * ra) * np.sum(rb * rb))
    return float(np.sum(ra * rb) / den) if den > 0 else float("nan")


@dataclass(frozen=True)
class BinaryReport:
    """Every threshold and ranking metric of one score against one binary label (NaN where undefined)."""

    n: int
    n_pos: int
    pos_rate: float
    threshold: float
    accuracy: float
    precision: float
    recall: float
    f1: float
    roc_auc: float
    average_precision: float
    ece: float
    tn: int
    fp: int
    fn: int
    tp: int

    def to_dict(self) -> dict:
        return asdict(self)


def binary_report(y: np.ndarray, score: np.ndarray, *, threshold: float = 0.5, is_probability: bool = True,
                  n_bins: int = 10) -> BinaryReport:
    """Accuracy, precision, recall, F1 at ``threshold``, ROC-AUC, AP and (for probabilities) ECE.

    Args:
        y: (N,) binary labels.
        score: (N,) scores; probabilities in [0, 1] when ``is_probability`` (then ECE is computed, else NaN).
        threshold: ``score >= threshold`` predicts positive.
        n_bins: Reliability bins for the ECE.
    """
    y, score = _check(y, score)
    c = confusion(y, score, threshold)
    ece = expected_calibration_error(y, score, n_bins) if is_probability else float("nan")
    n = int(y.size)
    return BinaryReport(n=n, n_pos=int(y.sum()), pos_rate=_div(y.sum(), n), threshold=float(threshold),
                        accuracy=c.accuracy, precision=c.precision, recall=c.recall, f1=c.f1,
                        roc_auc=roc_auc(y, score) if n else float("nan"),
                        average_precision=average_precision(y, score) if n else float("nan"),
                        ece=ece, tn=c.tn, fp=c.fp, fn=c.fn, tp=c.tp)
