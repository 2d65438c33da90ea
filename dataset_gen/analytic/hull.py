"""Convex hulls of 6-D wrench sets with qhull: rank test, fast-then-robust options, facet equations.

Pipeline stage 2 (analytic labels): used by :mod:`dataset_gen.analytic.quality` for epsilon and volume.

Degenerate input is detected *before* qhull: the singular values of the 6 x n generator
matrix are computed (batched) and a grasp with ``s_6 <= RANK_TOL * s_1`` is lower-dimensional, so its
epsilon and volume are 0.0 without calling qhull. Cheap exact necessary conditions skip qhull for grasps
that cannot be in closure (fewer than 7 generators, one contact, two hard fingers whose wrenches have no
moment about the contact line, and for two soft fingers Nguyen's condition that the contact line lies in
both friction cones, widened by the angle the small torsion can make up, see ``_soft_pair_may_close``).
Qhull first runs with ``"Qt Q0"`` (no facet merging: 2-3x faster on wrench sets, whose cone edges are
very structured); if qhull reports a precision or topology error, as it can on symmetric input, or an
input point lies outside a returned facet by more than 1e-11 (relative), it reruns with ``"Qt Qx"``
(exact pre-merges, the 6-D default). We do not joggle (``QJ``): it moves the input by ~1e-11 at random,
which costs reproducibility and the rotation invariance of small epsilons; unit-normal facet equations
from either run are accurate to ~1e-15. A remaining ``scipy.spatial.QhullError`` is treated as a
degenerate hull (0.0), and an epsilon below ``EPS_TOL`` times the largest generator norm is reported as
exactly 0.0 (origin on the boundary).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

try:  # scipy internals, used only to skip ConvexHull's area/volume pass; the public class is the fallback
    from scipy.spatial._qhull import _Qhull as _RAW_QHULL
except ImportError:  # pragma: no cover
    _RAW_QHULL = None

__all__ = ["RANK_TOL", "QHULL_OPTIONS", "full_rank", "hull_equations", "hull", "accepted_hull"]

RANK_TOL = 1e-9
"""A generator matrix with ``s_min <= RANK_TOL * s_max`` is treated as lower-dimensional (no closure)."""
QHULL_OPTIONS = ("Qt Q0", "Qt Qx")
"""Fast (no merging), then robust (exact merges); never joggled."""
_HULL_CHECK_TOL = 1e-11  # a point this far (relative) outside a facet means qhull got the hull wrong


def full_rank(flat: np.ndarray) -> np.ndarray:
    """(n, q, 6) generator sets -> (n,) whether they span R^6 (relative singular-value test)."""
    if flat.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    s = np.linalg.svd(flat, compute_uv=False)
    return s[:, -1] > RANK_TOL * s[:, 0]


def _qhull_equations(points: np.ndarray, options: str) -> np.ndarray:
    """(F, 7) unit-normal facet equations ``[n, offset]`` (``n . x + offset <= 0`` inside) from qhull.

    Uses scipy's internal ``_Qhull`` when available, which skips the facet areas and volume that
    ``ConvexHull`` always computes (~17 % of the time on 20 wrench points), else the public class.
    """
    if _RAW_QHULL is not None:
        try:
            qh = _RAW_QHULL(b"i", points, options.encode(), required_options=b"Qt")
        except QhullError:
            raise
        except Exception:  # noqa: BLE001 - private API changed: use the public class below
            pass
        else:
            try:
                eq = qh.get_simplex_facet_array()[2]
            finally:
                qh.close()
            if eq.ndim == 2 and eq.shape[1] == points.shape[1] + 1:
                return eq
    return ConvexHull(points, qhull_options=options).equations


def accepted_hull(points: np.ndarray, eq: np.ndarray, scale: float) -> bool:
    """Whether no point lies outside a facet of ``eq`` by more than the check tolerance (relative to scale)."""
    return float(np.max(points @ eq[:, :-1].T + eq[:, -1])) <= _HULL_CHECK_TOL * scale


def hull_equations(points: np.ndarray) -> np.ndarray | None:
    """Facet equations of the hull of (q, 6) points: fast qhull options first, then robust; None if none.

    ``"Qt Q0"`` (no merging) is several times faster on wrench sets, whose cone edges are highly
    structured, but qhull may report a precision/topology error on symmetric input: then ``"Qt Qx"``
    (exact pre-merges) is used. The fast result is accepted only if no input point lies outside a facet;
    the robust one is qhull's own answer.
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    scale = float(np.max(np.abs(points)))
    last = len(QHULL_OPTIONS) - 1
    for i, options in enumerate(QHULL_OPTIONS):
        try:
            eq = _qhull_equations(points, options)
        except (QhullError, ValueError):
            continue
        if i == last or accepted_hull(points, eq, scale):
            return eq
    return None


def hull(points: np.ndarray) -> ConvexHull | None:
    """``scipy.spatial.ConvexHull`` (for its volume / vertices) with the same option fallback."""
    scale = float(np.max(np.abs(points)))
    last = len(QHULL_OPTIONS) - 1
    for i, options in enumerate(QHULL_OPTIONS):
        try:
            result = ConvexHull(points, qhull_options=options)
        except (QhullError, ValueError):
            continue
        if i == last or accepted_hull(points, result.equations, scale):
            return result
    return None
