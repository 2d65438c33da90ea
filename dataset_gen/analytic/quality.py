"""Analytic grasp quality: force closure, epsilon, volume, grasp forces, minimum friction (pure numpy/scipy).

Conventions (DESIGN.md, binding): ``points`` (k, 3) contact positions in metres in the object frame;
``normals`` (k, 3) OUTWARD unit surface normals; contact forces push along ``-n`` into the object;
``friction`` is the Coulomb mu (0 = frictionless, normal force only); torques are
``(p - center) x f`` times ``torque_scale`` (pass ``1 / rho`` with rho the largest centre-of-mass to surface
distance to make epsilon comparable across object sizes). Wrench generators are built by
:mod:`dataset_gen.analytic.wrench` (m-edge inscribed cones, unit normal force per generator; the soft-finger set is
"cone edges + normal force with +/- gamma n torsion", m + 2 points a contact, ``gamma = pi r**2 mu``).

Metrics:

* ``epsilon`` - radius of the largest origin-centred ball inside the wrench hull. ``norm="L1"``: the grasp
  wrench hull (GWH), convex hull of the union of all contacts' generators (unit total normal force);
  ``norm="Linf"``: the grasp wrench space (GWS), Minkowski sum over contacts of conv(generators u {0})
  (each contact at most unit normal force). GWH is a subset of GWS, so L-inf >= L1. It is exactly 0.0 when
  the origin is not strictly inside (not in force closure) or the hull is lower-dimensional.
  The GWS epsilon is found without building the whole Minkowski sum (whose hull has ~1e5 facets for
  three contacts): an inner polytope, starting from the GWH, grows by GWS support points until its
  nearest facet supports the GWS too, which certifies that facet's distance (``_epsilon_linf_expanding``).
* ``volume`` - 6-D volume of the same hull (0.0 when degenerate). The L-inf volume needs the whole
  Minkowski sum, (w + 1)^k points: fine for 2 contacts, slow beyond 3.
* ``force_closure`` - a linear program that never builds a hull: with G the 6 x n matrix of generators
  (columns scaled to unit length, which leaves their cone unchanged), the grasp is in force closure iff
  ``rank(G) = 6`` and G has a strictly positive null vector (then ``-w = G x`` is solvable with ``x >= 0``
  for every w: take any solution and add a large multiple of the null vector). We solve
  ``max s  s.t.  G lam = 0, sum(lam) = 1, lam_j >= s >= 0`` with HiGHS (tolerances 1e-10) and report
  ``s > LP_MARGIN_TOL``; the rank is checked by the same singular-value test as for the hull.
* ``min_max_contact_force`` - Boyd & Wegbreit grasp-force optimisation: the smallest achievable largest
  normal (squeezing) force that balances an external wrench; exact Coulomb cones by a small log-barrier
  second-order-cone solver (``_socp_solve``), polyhedral cones by an LP.
* ``min_friction_for_closure`` - the GraspNet-1Billion label: smallest mu on a grid that gives closure.

Qhull precision. Degenerate input is detected *before* qhull: the singular values of the 6 x n generator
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
The Wright & Fisher trick (adding the origin to the points) is not needed for L1, since the facet offsets
of the plain hull already say whether the origin is inside; the GWS contains the origin by construction.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

try:  # scipy internals, used only to skip ConvexHull's area/volume pass; the public class is the fallback
    from scipy.spatial._qhull import _Qhull as _RAW_QHULL
except ImportError:  # pragma: no cover
    _RAW_QHULL = None

from dataset_gen.analytic.wrench import (
    ContactModel,
    GraspQualityError,
    contact_wrenches,
    friction_cone_edges,
    reference_directions,
    torsion_coefficient,
    validate_center,
    validate_contacts,
    validate_edges,
    validate_nonnegative,
    wrench_points_batch,
)

__all__ = [
    "GraspQualityError",
    "ContactModel",
    "WrenchNorm",
    "ContactForceResult",
    "EPS_TOL",
    "RANK_TOL",
    "LP_MARGIN_TOL",
    "DEFAULT_FRICTION_GRID",
    "friction_cone_edges",
    "contact_wrenches",
    "force_closure",
    "force_closure_batch",
    "epsilon",
    "epsilon_batch",
    "volume",
    "volume_batch",
    "gravity_wrench",
    "min_max_contact_force",
    "min_friction_for_closure",
    "min_friction_for_closure_batch",
]

EPS_TOL = 1e-9
"""Epsilon below ``EPS_TOL * max |generator|`` is reported as exactly 0.0."""
RANK_TOL = 1e-9
"""A generator matrix with ``s_min <= RANK_TOL * s_max`` is treated as lower-dimensional (no closure)."""
LP_MARGIN_TOL = 1e-9
"""Force closure needs the LP margin (smallest weight of a normalised positive null vector) above this."""
DEFAULT_FRICTION_GRID = tuple(round(0.1 * i, 10) for i in range(1, 11))
"""The GraspNet-1Billion friction grid 0.1, 0.2, ..., 1.0."""

_QHULL_OPTIONS = ("Qt Q0", "Qt Qx")  # fast (no merging), then robust (exact merges); never joggled
_HULL_CHECK_TOL = 1e-11  # a point this far (relative) outside a facet means qhull got the hull wrong
_HIGHS_OPTIONS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}
_GFO_FORCE_BOUND = 1e6  # normal forces above this many times |w_ext| count as infeasible
_MINKOWSKI_PRUNE = 2000  # prune partial Minkowski sums to their hull vertices above this many points
_EXPAND_FACETS = 4  # GWS support points added per expansion step (from this many nearest facets)
_EXPAND_MAX_ITER = 500


class WrenchNorm(enum.Enum):
    """How contact forces are bounded: L1 = total normal force <= 1 (GWH), Linf = each <= 1 (GWS)."""

    L1 = "L1"
    LINF = "Linf"

    @classmethod
    def parse(cls, value: Any) -> WrenchNorm:
        """Accept a WrenchNorm or one of ``"L1"``, ``"Linf"``, ``"L-inf"``, ``"inf"`` (case-insensitive)."""
        if isinstance(value, WrenchNorm):
            return value
        key = value.lower() if isinstance(value, str) else None
        if key not in _NORM_ALIASES:
            raise GraspQualityError(f"norm: expected one of 'L1', 'Linf', got {value!r}")
        return _NORM_ALIASES[key]


_NORM_ALIASES = {
    "l1": WrenchNorm.L1, "linf": WrenchNorm.LINF, "l-inf": WrenchNorm.LINF, "inf": WrenchNorm.LINF,
}


# ------------------------------------------------------------------------------------------ preparation


@dataclasses.dataclass(frozen=True)
class _Group:
    """Grasps of one batch that share a contact model, with their generators."""

    model: ContactModel
    index: np.ndarray  # (n,) rows of the batch
    wrenches: np.ndarray  # (n, k, w, 6)
    may_close: np.ndarray  # (n,) bool, False = certainly not in force closure


@dataclasses.dataclass(frozen=True)
class _Batch:
    size: int
    points: np.ndarray
    normals: np.ndarray
    friction: np.ndarray
    center: np.ndarray
    torque_scale: np.ndarray
    groups: tuple[_Group, ...]


def _prepare(points: Any, normals: Any, friction: Any, *, soft_fingers: bool, num_cone_edges: Any,
             torsion_radius: Any, center: Any, torque_scale: Any, batch: bool) -> _Batch:
    p, n = validate_contacts(points, normals, batch=batch)
    if not batch:
        p, n = p[None], n[None]
    size = p.shape[0]
    mu = validate_nonnegative(friction, "friction", None if not batch else (size,))
    mu = np.broadcast_to(mu, (size,)).astype(np.float64)
    m = validate_edges(num_cone_edges)
    r = float(validate_nonnegative(torsion_radius, "torsion_radius"))
    c = validate_center(center, size) if batch else validate_center(center)[None]
    ts = validate_nonnegative(torque_scale, "torque_scale", None if not batch else (size,))
    ts = np.broadcast_to(ts, (size,)).astype(np.float64)
    frictional = ContactModel.from_flags(1.0, soft_fingers)
    groups = []
    for model, mask in ((ContactModel.FRICTIONLESS, mu == 0.0), (frictional, mu > 0.0)):
        idx = np.flatnonzero(mask)
        if idx.size == 0:
            continue
        w = wrench_points_batch(p[idx], n[idx], mu[idx], model, m, r, c[idx], ts[idx])
        may = _PREFILTERS[model](p[idx], n[idx], mu[idx], r, w) & (ts[idx] > 0.0)
        may &= w.shape[1] * w.shape[2] >= 7
        groups.append(_Group(model, idx, w, may))
    return _Batch(size, p, n, mu, c, ts, tuple(groups))


def _always(points, normals, friction, torsion_radius, wrenches) -> np.ndarray:
    return np.full(points.shape[0], points.shape[1] > 1)


def _hard_may_close(points, normals, friction, torsion_radius, wrenches) -> np.ndarray:
    # Two hard fingers: every force passes through the contact line, so no moment about it (rank <= 5).
    return np.full(points.shape[0], points.shape[1] > 2)


def _soft_pair_may_close(points, normals, friction, torsion_radius, wrenches) -> np.ndarray:
    """Exact necessary condition for closure of two soft contacts (m + 2 generator set).

    Closure needs a strictly positive combination with zero net wrench: contact forces ``F1 = -F2 != 0``
    inside the (circular, half-angle atan mu) cones, and moment balance ``(p1 - p2) x F1 = -(T1 + T2)`` with
    torsion ``|T_i| <= gamma N_i <= gamma |F1|``. Hence ``sin angle(F1, line) <= 2 gamma / |p1 - p2|`` and,
    by the triangle inequality on angles, for some orientation s of the line ``u = s (p2 - p1) / |p2 - p1|``:
    ``angle(d1, u) <= atan(mu) + delta`` and ``angle(d2, -u) <= atan(mu) + delta``,
    ``delta = asin(min(1, 2 gamma / |p2 - p1|))``. This is Nguyen's condition, widened by delta.
    """
    if points.shape[1] != 2:
        return _always(points, normals, friction, torsion_radius, wrenches)
    line = points[:, 1] - points[:, 0]
    dist = np.linalg.norm(line, axis=-1)
    scale = np.maximum(np.max(np.abs(points), axis=(1, 2)), 1e-300)
    usable = dist > 1e-9 * scale
    u = line / np.where(usable, dist, 1.0)[:, None]
    gamma = torsion_coefficient(friction, torsion_radius)
    delta = np.arcsin(np.clip(2.0 * gamma / np.where(usable, dist, 1.0), 0.0, 1.0))
    limit = np.arctan(friction) + delta + 1e-7
    d1, d2 = -normals[:, 0], -normals[:, 1]
    cos1 = np.clip(np.einsum("ij,ij->i", d1, u), -1.0, 1.0)
    cos2 = np.clip(np.einsum("ij,ij->i", d2, -u), -1.0, 1.0)
    a1, a2 = np.arccos(cos1), np.arccos(cos2)
    forward = (a1 <= limit) & (a2 <= limit)
    backward = (np.pi - a1 <= limit) & (np.pi - a2 <= limit)
    return ~usable | forward | backward


_PREFILTERS: dict[ContactModel, Callable[..., np.ndarray]] = {
    ContactModel.FRICTIONLESS: _always,
    ContactModel.HARD_FINGER: _hard_may_close,
    ContactModel.SOFT_FINGER: _soft_pair_may_close,
}


def _full_rank(flat: np.ndarray) -> np.ndarray:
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


def _accepted(points: np.ndarray, eq: np.ndarray, scale: float) -> bool:
    return float(np.max(points @ eq[:, :-1].T + eq[:, -1])) <= _HULL_CHECK_TOL * scale


def _hull_equations(points: np.ndarray) -> np.ndarray | None:
    """Facet equations of the hull of (q, 6) points: fast qhull options first, then robust; None if none.

    ``"Qt Q0"`` (no merging) is several times faster on wrench sets, whose cone edges are highly
    structured, but qhull may report a precision/topology error on symmetric input: then ``"Qt Qx"``
    (exact pre-merges) is used. The fast result is accepted only if no input point lies outside a facet;
    the robust one is qhull's own answer.
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    scale = float(np.max(np.abs(points)))
    last = len(_QHULL_OPTIONS) - 1
    for i, options in enumerate(_QHULL_OPTIONS):
        try:
            eq = _qhull_equations(points, options)
        except (QhullError, ValueError):
            continue
        if i == last or _accepted(points, eq, scale):
            return eq
    return None


def _hull(points: np.ndarray) -> ConvexHull | None:
    """``scipy.spatial.ConvexHull`` (for its volume / vertices) with the same option fallback."""
    scale = float(np.max(np.abs(points)))
    last = len(_QHULL_OPTIONS) - 1
    for i, options in enumerate(_QHULL_OPTIONS):
        try:
            hull = ConvexHull(points, qhull_options=options)
        except (QhullError, ValueError):
            continue
        if i == last or _accepted(points, hull.equations, scale):
            return hull
    return None


def _minkowski_points(contacts: np.ndarray) -> np.ndarray:
    """(k, w, 6) generators -> points whose hull is the Minkowski sum of conv(generators u {0})."""
    total = np.zeros((1, 6))
    for gens in contacts:
        local = np.concatenate((np.zeros((1, 6)), gens), axis=0)
        total = (total[:, None, :] + local[None, :, :]).reshape(-1, 6)
        if total.shape[0] > _MINKOWSKI_PRUNE and _full_rank(total[None])[0]:
            hull = _hull(total)
            if hull is not None:
                total = total[hull.vertices]
    return total


def _l1_points(contacts: np.ndarray) -> np.ndarray:
    return contacts.reshape(-1, 6)


_HULL_POINTS: dict[WrenchNorm, Callable[[np.ndarray], np.ndarray]] = {
    WrenchNorm.L1: _l1_points,
    WrenchNorm.LINF: _minkowski_points,
}


def _candidates(group: _Group) -> np.ndarray:
    """Rows of ``group`` (local indices) that may be in force closure and span R^6."""
    local = np.flatnonzero(group.may_close)
    if local.size == 0:
        return local
    flat = group.wrenches[local].reshape(local.size, -1, 6)
    return local[_full_rank(flat)]


def _epsilon_l1(contacts: np.ndarray, scale: float) -> float:
    """Distance from the origin to the nearest facet of the GWH; 0.0 unless strictly inside."""
    eq = _hull_equations(contacts.reshape(-1, 6))
    if eq is None:
        return 0.0
    eps = -float(np.max(eq[:, -1]))
    return eps if eps > EPS_TOL * scale else 0.0


def _gws_support(contacts: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Support values (f,) and points (f, 6) of the GWS in unit ``directions`` (f, 6).

    ``h(u) = sum_i max(0, max_j u . w_ij)``: each contact contributes its best generator or nothing.
    """
    proj = np.einsum("kwi,fi->fkw", contacts, directions)
    best = np.argmax(proj, axis=2)  # (f, k)
    value = np.take_along_axis(proj, best[:, :, None], axis=2)[:, :, 0]
    used = value > 0.0
    points = np.einsum("fki,fk->fi", contacts[np.arange(contacts.shape[0])[None, :], best], used)
    return np.sum(value * used, axis=1), points


def _epsilon_linf_expanding(contacts: np.ndarray, incremental: bool) -> float | None:
    """GWS epsilon by an expanding inner polytope (as in EPA); None if qhull or the iteration gives up.

    Start from the GWH (inside the GWS). Repeatedly take the facets of the inner hull nearest to the
    origin; if the GWS support in the nearest facet's normal u equals its offset b, that hyperplane
    supports the GWS too, so ``eps <= h(u) = b <= eps`` and b is the answer. Otherwise add the support
    points of the few nearest facets (points of the GWS beyond them) and repeat. Each step adds new
    GWS vertices, so it ends; with ``incremental`` qhull updates the hull instead of rebuilding it.
    """
    points = contacts.reshape(-1, 6)
    scale = float(np.max(np.abs(points)))
    hull = None
    try:
        if incremental:
            hull = ConvexHull(points, incremental=True, qhull_options=_QHULL_OPTIONS[0])
        for _ in range(_EXPAND_MAX_ITER):
            eq = hull.equations if incremental else _hull_equations(points)
            if eq is None:
                return None
            nearest = np.argsort(-eq[:, -1])[:_EXPAND_FACETS]
            offsets = -eq[nearest, -1]
            if offsets[0] <= 0.0:
                return 0.0
            support, new = _gws_support(contacts, eq[nearest, :-1])
            if support[0] <= offsets[0] * (1.0 + 1e-12):
                # The unmerged incremental hull is checked like the fast path of _hull_equations.
                if incremental and not _accepted(hull.points, eq, scale):
                    return None
                return float(offsets[0])
            new = np.unique(new[support > offsets * (1.0 + 1e-12)], axis=0)
            if incremental:
                hull.add_points(new)
            else:
                points = np.vstack((points, new))
    except (QhullError, ValueError):
        return None
    finally:
        if hull is not None:
            hull.close()
    return None


def _epsilon_linf(contacts: np.ndarray, scale: float) -> float:
    """Distance from the origin to the nearest facet of the GWS; 0.0 unless strictly inside."""
    eps = _epsilon_linf_expanding(contacts, incremental=True)
    if eps is None:
        eps = _epsilon_linf_expanding(contacts, incremental=False)
    if eps is None:  # pragma: no cover - qhull failed twice: build the whole Minkowski sum
        eq = _hull_equations(_minkowski_points(contacts))
        eps = 0.0 if eq is None else -float(np.max(eq[:, -1]))
    return eps if eps > EPS_TOL * scale else 0.0


_EPSILON_OF: dict[WrenchNorm, Callable[[np.ndarray, float], float]] = {
    WrenchNorm.L1: _epsilon_l1,
    WrenchNorm.LINF: _epsilon_linf,
}


def _epsilon_batch(batch: _Batch, norm: WrenchNorm) -> np.ndarray:
    out = np.zeros(batch.size)
    epsilon_of = _EPSILON_OF[norm]
    for group in batch.groups:
        rows = _candidates(group)
        if rows.size == 0:
            continue
        flat = group.wrenches[rows].reshape(rows.size, -1, 6)
        scales = np.sqrt(np.max(np.einsum("nqi,nqi->nq", flat, flat), axis=1))
        for row, scale in zip(rows, scales):
            out[group.index[row]] = epsilon_of(group.wrenches[row], float(scale))
    return out


def _volume_batch(batch: _Batch, norm: WrenchNorm) -> np.ndarray:
    out = np.zeros(batch.size)
    to_points = _HULL_POINTS[norm]
    for group in batch.groups:
        # Volume does not need closure: only the rank test applies.
        flat = group.wrenches.reshape(group.wrenches.shape[0], -1, 6)
        centred = flat - np.mean(flat, axis=1, keepdims=True) if norm is WrenchNorm.L1 else flat
        for j in np.flatnonzero(_full_rank(centred)):
            hull = _hull(to_points(group.wrenches[j]))
            out[group.index[j]] = 0.0 if hull is None else float(hull.volume)
    return out


# ------------------------------------------------------------------------------------------- closure LP


def _closure_margin(generators: np.ndarray) -> float:
    """LP margin of (q, 6) generators: max s with G lam = 0, sum lam = 1, lam >= s (0.0 if infeasible).

    Written with ``lam = s 1 + nu`` (``nu >= 0, s >= 0``) so the LP has only the 7 equality rows
    ``G nu + s G 1 = 0`` and ``1 . nu + q s = 1``. Columns are scaled to unit length first.
    """
    g = generators / np.linalg.norm(generators, axis=1, keepdims=True)
    q = g.shape[0]
    a_eq = np.empty((7, q + 1))
    a_eq[:6, :q] = g.T
    a_eq[:6, q] = np.sum(g, axis=0)
    a_eq[6, :q] = 1.0
    a_eq[6, q] = q
    b_eq = np.zeros(7)
    b_eq[6] = 1.0
    cost = np.zeros(q + 1)
    cost[q] = -1.0
    res = linprog(cost, A_eq=a_eq, b_eq=b_eq, bounds=(0, None), method="highs", options=_HIGHS_OPTIONS)
    if res.status != 0:
        return 0.0
    return float(res.x[q])


def _closure_lp_batch(batch: _Batch) -> np.ndarray:
    out = np.zeros(batch.size, dtype=bool)
    for group in batch.groups:
        for j in _candidates(group):
            out[group.index[j]] = _closure_margin(group.wrenches[j].reshape(-1, 6)) > LP_MARGIN_TOL
    return out


def _closure_hull_batch(batch: _Batch) -> np.ndarray:
    return _epsilon_batch(batch, WrenchNorm.L1) > 0.0


_CLOSURE_METHODS: dict[str, Callable[[_Batch], np.ndarray]] = {
    "lp": _closure_lp_batch,
    "hull": _closure_hull_batch,
}


def _closure_method(method: str) -> Callable[[_Batch], np.ndarray]:
    if method not in _CLOSURE_METHODS:
        raise GraspQualityError(f"method: expected one of {sorted(_CLOSURE_METHODS)}, got {method!r}")
    return _CLOSURE_METHODS[method]


# ------------------------------------------------------------------------------------------ public API


def force_closure(points: Any, normals: Any, friction: float, *, soft_fingers: bool = False,
                  num_cone_edges: int = 8, torsion_radius: float = 0.005, center: Any = None,
                  torque_scale: float = 1.0) -> bool:
    """Whether the contacts can resist every external wrench (linear program, no hull).

    Args:
        points: (k, 3) contact positions, metres, object frame.
        normals: (k, 3) outward unit normals.
        friction: Coulomb mu >= 0 (0 = frictionless).
        soft_fingers: add soft-finger torsion ``|tau_n| <= pi r**2 mu f_n``.
        num_cone_edges: edges m >= 3 of the inscribed polyhedral friction cone.
        torsion_radius: soft contact radius r >= 0, metres.
        center: (3,) torque reference (default origin); closure does not depend on it.
        torque_scale: factor > 0 on torques (closure does not depend on it; 0 means no torques: False).

    Returns:
        True iff the origin is strictly inside the convex hull of the wrench generators.
    """
    batch = _prepare(points, normals, friction, soft_fingers=soft_fingers, num_cone_edges=num_cone_edges,
                     torsion_radius=torsion_radius, center=center, torque_scale=torque_scale, batch=False)
    return bool(_closure_lp_batch(batch)[0])


def force_closure_batch(points: Any, normals: Any, friction: Any, *, soft_fingers: bool = False,
                        num_cone_edges: int = 8, torsion_radius: float = 0.005, center: Any = None,
                        torque_scale: Any = 1.0, method: str = "lp") -> np.ndarray:
    """:func:`force_closure` of N grasps.

    Args:
        points: (N, k, 3) contact positions.
        normals: (N, k, 3) outward unit normals.
        friction: scalar or (N,) mu.
        center: (3,) or (N, 3).
        torque_scale: scalar or (N,).
        method: ``"lp"`` (the linear program) or ``"hull"`` (``epsilon > 0``, usually faster).
        Others as in :func:`force_closure`.

    Returns:
        (N,) bool.
    """
    run = _closure_method(method)
    batch = _prepare(points, normals, friction, soft_fingers=soft_fingers, num_cone_edges=num_cone_edges,
                     torsion_radius=torsion_radius, center=center, torque_scale=torque_scale, batch=True)
    return run(batch)


def epsilon(points: Any, normals: Any, friction: float, *, norm: str = "L1", soft_fingers: bool = False,
            num_cone_edges: int = 8, torsion_radius: float = 0.005, center: Any = None,
            torque_scale: float = 1.0) -> float:
    """Ferrari-Canny epsilon: radius of the largest origin-centred ball in the wrench hull.

    Args:
        points: (k, 3) contact positions, metres, object frame.
        normals: (k, 3) outward unit normals.
        friction: Coulomb mu >= 0.
        norm: ``"L1"`` (grasp wrench hull, unit total normal force) or ``"Linf"`` (grasp wrench space,
            unit normal force per contact).
        soft_fingers, num_cone_edges, torsion_radius, center, torque_scale: as in :func:`force_closure`;
            epsilon is in units of [N, torque_scale * N m] per unit normal force.

    Returns:
        epsilon >= 0; exactly 0.0 when not in force closure or degenerate.
    """
    w_norm = WrenchNorm.parse(norm)
    batch = _prepare(points, normals, friction, soft_fingers=soft_fingers, num_cone_edges=num_cone_edges,
                     torsion_radius=torsion_radius, center=center, torque_scale=torque_scale, batch=False)
    return float(_epsilon_batch(batch, w_norm)[0])


def epsilon_batch(points: Any, normals: Any, friction: Any, *, norm: str = "L1", soft_fingers: bool = False,
                  num_cone_edges: int = 8, torsion_radius: float = 0.005, center: Any = None,
                  torque_scale: Any = 1.0) -> np.ndarray:
    """:func:`epsilon` of N grasps with the same number of contacts.

    Args:
        points: (N, k, 3); normals: (N, k, 3); friction: scalar or (N,); center: (3,) or (N, 3);
        torque_scale: scalar or (N,). Others as in :func:`epsilon`.

    Returns:
        (N,) float64 epsilon.
    """
    w_norm = WrenchNorm.parse(norm)
    batch = _prepare(points, normals, friction, soft_fingers=soft_fingers, num_cone_edges=num_cone_edges,
                     torsion_radius=torsion_radius, center=center, torque_scale=torque_scale, batch=True)
    return _epsilon_batch(batch, w_norm)


def volume(points: Any, normals: Any, friction: float, *, norm: str = "L1", soft_fingers: bool = False,
           num_cone_edges: int = 8, torsion_radius: float = 0.005, center: Any = None,
           torque_scale: float = 1.0) -> float:
    """6-D volume of the wrench hull (GWH for L1, GWS for Linf); 0.0 when it is lower-dimensional.

    Args: as in :func:`epsilon`. Closure is not required.

    Returns:
        Volume in [N^3 (torque_scale N m)^3] per unit normal force.
    """
    w_norm = WrenchNorm.parse(norm)
    batch = _prepare(points, normals, friction, soft_fingers=soft_fingers, num_cone_edges=num_cone_edges,
                     torsion_radius=torsion_radius, center=center, torque_scale=torque_scale, batch=False)
    return float(_volume_batch(batch, w_norm)[0])


def volume_batch(points: Any, normals: Any, friction: Any, *, norm: str = "L1", soft_fingers: bool = False,
                 num_cone_edges: int = 8, torsion_radius: float = 0.005, center: Any = None,
                 torque_scale: Any = 1.0) -> np.ndarray:
    """:func:`volume` of N grasps (shapes as in :func:`epsilon_batch`); returns (N,)."""
    w_norm = WrenchNorm.parse(norm)
    batch = _prepare(points, normals, friction, soft_fingers=soft_fingers, num_cone_edges=num_cone_edges,
                     torsion_radius=torsion_radius, center=center, torque_scale=torque_scale, batch=True)
    return _volume_batch(batch, w_norm)


# ------------------------------------------------------------------------- minimum friction for closure


def _validate_grid(grid: Any) -> np.ndarray:
    g = validate_nonnegative(grid, "grid", (np.size(grid),)) if np.ndim(grid) == 1 else None
    if g is None or g.size == 0:
        raise GraspQualityError(f"grid: expected a non-empty 1-D sequence of friction values, got {grid!r}")
    return np.unique(g)


def min_friction_for_closure_batch(points: Any, normals: Any, *,
                                   grid: Sequence[float] = DEFAULT_FRICTION_GRID, soft_fingers: bool = False,
                                   num_cone_edges: int = 8, torsion_radius: float = 0.005, center: Any = None,
                                   torque_scale: Any = 1.0, method: str = "lp") -> np.ndarray:
    """Smallest friction on ``grid`` at which each of N grasps is in force closure (inf if none).

    Closure is monotone in mu (the mu-cone's generators are convex combinations of a larger mu's, whose
    edge average is the normal force, and gamma grows with mu), so each grasp needs only a bisection over
    the sorted grid: ceil(log2(len(grid))) + 1 closure tests, vectorised over the grasps.

    Args:
        points: (N, k, 3); normals: (N, k, 3) outward unit normals.
        grid: friction values (sorted and de-duplicated here); default 0.1, 0.2, ..., 1.0.
        method: closure test, ``"lp"`` or ``"hull"``. Others as in :func:`force_closure_batch`.

    Returns:
        (N,) float64: the grid value, or inf.
    """
    values = _validate_grid(grid)
    run = _closure_method(method)
    p, n = validate_contacts(points, normals, batch=True)
    size = p.shape[0]
    c = validate_center(center, size)
    ts = np.broadcast_to(validate_nonnegative(torque_scale, "torque_scale", (size,)), (size,))
    kwargs = {"soft_fingers": soft_fingers, "num_cone_edges": num_cone_edges,
              "torsion_radius": torsion_radius}

    def closes(rows: np.ndarray, level: np.ndarray) -> np.ndarray:
        if rows.size == 0:
            return np.zeros(0, dtype=bool)
        batch = _prepare(p[rows], n[rows], values[level], center=c[rows], torque_scale=ts[rows], batch=True,
                         **kwargs)
        return run(batch)

    lo = np.zeros(size, dtype=np.int64)  # invariant: the answer index is in [lo, hi] (hi = top -> maybe none)
    hi = np.full(size, values.size - 1, dtype=np.int64)
    possible = closes(np.arange(size), hi)
    rows = np.flatnonzero(possible)
    while rows.size:
        mid = (lo[rows] + hi[rows]) // 2
        ok = closes(rows, mid)
        hi[rows[ok]] = mid[ok]
        lo[rows[~ok]] = mid[~ok] + 1
        rows = rows[lo[rows] < hi[rows]]
    return np.where(possible, values[hi], np.inf)


def min_friction_for_closure(points: Any, normals: Any, *, grid: Sequence[float] = DEFAULT_FRICTION_GRID,
                             soft_fingers: bool = False, num_cone_edges: int = 8,
                             torsion_radius: float = 0.005, center: Any = None, torque_scale: float = 1.0,
                             method: str = "lp") -> float:
    """Smallest friction on ``grid`` giving force closure of one grasp, inf if none (GraspNet-1Billion).

    Args:
        points: (k, 3) contact positions; normals: (k, 3) outward unit normals.
        Others as in :func:`min_friction_for_closure_batch`. Two hard fingers never close (inf): use
        ``soft_fingers=True`` for parallel-jaw grasps.

    Returns:
        The grid value or ``inf``.
    """
    p, n = validate_contacts(points, normals)
    validate_nonnegative(torque_scale, "torque_scale")
    c = validate_center(center)
    return float(min_friction_for_closure_batch(p[None], n[None], grid=grid, soft_fingers=soft_fingers,
                                                num_cone_edges=num_cone_edges, torsion_radius=torsion_radius,
                                                center=c, torque_scale=torque_scale, method=method)[0])


# -------------------------------------------------------------------------- grasp-force optimisation


@dataclasses.dataclass(frozen=True, eq=False)
class ContactForceResult:
    """Result of :func:`min_max_contact_force`.

    Attributes:
        feasible: whether admissible contact forces balance the external wrench.
        max_force: the optimal largest normal (squeezing) force over the contacts, N; inf if infeasible.
        forces: (k, 3) contact forces on the object, object frame, N (NaN if infeasible).
        torsion: (k,) soft-finger torsion about the inward normal, N m (zeros for hard fingers).
    """

    feasible: bool
    max_force: float
    forces: np.ndarray
    torsion: np.ndarray


def gravity_wrench(mass: float, direction: Any = (0.0, 0.0, -1.0), g: float = 9.81, *,
                   point: Any = None, center: Any = None) -> np.ndarray:
    """External wrench of the object's weight.

    Args:
        mass: kg (>= 0).
        direction: gravity direction in the object frame (normalised here).
        g: gravitational acceleration, m/s^2 (>= 0).
        point: where the weight acts (the centre of mass), metres; default ``center``.
        center: torque reference point of the grasp metrics; default origin.

    Returns:
        (6,) ``[force N, torque N m about center]``.
    """
    m = float(validate_nonnegative(mass, "mass"))
    acc = float(validate_nonnegative(g, "g"))
    d = np.asarray(direction, dtype=np.float64)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) < 1e-12:
        raise GraspQualityError(f"direction: expected a finite non-zero 3-vector, got {direction!r}")
    c = validate_center(center)
    at = c if point is None else validate_center(point)
    force = m * acc * d / np.linalg.norm(d)
    return np.concatenate((force, np.cross(at - c, force)))


@dataclasses.dataclass(frozen=True)
class _ConeProgram:
    """minimise ``cost . y`` s.t. ``soc_a @ y + soc_b`` in the 3-D Lorentz cone, ``lin_a @ y + lin_b > 0``."""

    cost: np.ndarray  # (r,)
    soc_a: np.ndarray  # (S, 3, r)
    soc_b: np.ndarray  # (S, 3)
    lin_a: np.ndarray  # (L, r)
    lin_b: np.ndarray  # (L,)

    @property
    def degree(self) -> int:
        """Barrier parameter nu (2 per Lorentz cone, 1 per half-space): the duality gap is nu / T."""
        return 2 * self.soc_b.shape[0] + self.lin_b.shape[0]

    def value(self, y: np.ndarray) -> float | None:
        """The barrier ``-sum log(z0^2 - |z12|^2) - sum log(l)`` at y, or None outside the domain."""
        z = self.soc_a @ y + self.soc_b
        lin = self.lin_a @ y + self.lin_b
        rad = np.sqrt(z[:, 1] ** 2 + z[:, 2] ** 2)
        if (z[:, 0] - rad <= 0.0).any() or (lin <= 0.0).any():
            return None
        return -float(np.sum(np.log((z[:, 0] - rad) * (z[:, 0] + rad)))) - float(np.sum(np.log(lin)))

    def barrier(self, y: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """``(phi, grad, hess)`` of the barrier at a strictly feasible y."""
        z = self.soc_a @ y + self.soc_b
        lin = self.lin_a @ y + self.lin_b
        rad = np.sqrt(z[:, 1] ** 2 + z[:, 2] ** 2)
        gap = (z[:, 0] - rad) * (z[:, 0] + rad)
        phi = -float(np.sum(np.log(gap))) - float(np.sum(np.log(lin)))
        jz = z * _LORENTZ
        grad = np.einsum("sai,sa->i", self.soc_a, -2.0 * jz / gap[:, None]) - self.lin_a.T @ (1.0 / lin)
        hz = (-2.0 * np.diag(_LORENTZ)[None] / gap[:, None, None]
              + 4.0 * jz[:, :, None] * jz[:, None, :] / (gap ** 2)[:, None, None])
        r = y.size
        hess = self.soc_a.reshape(-1, r).T @ np.matmul(hz, self.soc_a).reshape(-1, r)
        scaled = self.lin_a / lin[:, None]
        hess += scaled.T @ scaled
        return phi, grad, hess

    def max_step(self, y: np.ndarray, step: np.ndarray) -> float:
        """Largest alpha with ``y + alpha step`` still strictly inside every cone and half-space (or inf)."""
        limit = np.inf
        lin, dlin = self.lin_a @ y + self.lin_b, self.lin_a @ step
        shrinking = dlin < 0.0
        if shrinking.any():
            limit = float(np.min(-lin[shrinking] / dlin[shrinking]))
        z, dz = self.soc_a @ y + self.soc_b, self.soc_a @ step
        # (z0 + a dz0)^2 - |z12 + a dz12|^2 = qa a^2 + 2 qb a + qc, qc > 0: first positive root.
        qa = dz[:, 0] ** 2 - dz[:, 1] ** 2 - dz[:, 2] ** 2
        qb = z[:, 0] * dz[:, 0] - z[:, 1] * dz[:, 1] - z[:, 2] * dz[:, 2]
        qc = z[:, 0] ** 2 - z[:, 1] ** 2 - z[:, 2] ** 2
        disc = qb**2 - qa * qc
        with np.errstate(divide="ignore", invalid="ignore"):
            root = np.sqrt(np.maximum(disc, 0.0))
            # Stable roots of qa a^2 + 2 qb a + qc: qc / (-qb -+ root) form avoids cancellation.
            cands = np.stack((qc / (-qb - root), qc / (-qb + root)), axis=1)
        cands = np.where((cands > 0.0) & (disc >= 0.0)[:, None], cands, np.inf)
        return min(limit, float(np.min(cands))) if cands.size else limit


_LORENTZ = np.array([1.0, -1.0, -1.0])


def _centre(prog: _ConeProgram, y: np.ndarray, weight: float, stop: Callable[[np.ndarray], bool] | None,
            max_iter: int = 50) -> np.ndarray:
    """Newton's method with backtracking on ``weight * cost . y + barrier(y)`` from a strictly feasible y.

    The Newton system is solved after symmetric diagonal (Jacobi) scaling and the line search starts at
    0.99 of the largest step that stays inside the cones. Centring ends when the Newton decrement is below
    1e-7 (the objective is then within ~1e-7 / weight of the centre) or when, close to the centre
    (decrement < 1e-4), the line search needs many halvings: roundoff then hides the decrease.
    """
    for _ in range(max_iter):
        phi, grad, hess = prog.barrier(y)
        grad = weight * prog.cost + grad
        diag = 1.0 / np.sqrt(np.maximum(np.diag(hess), 1e-300))
        scaled = hess * diag[:, None] * diag[None, :]
        try:
            step = -diag * np.linalg.solve(scaled, diag * grad)
        except np.linalg.LinAlgError:
            step = -diag * np.linalg.lstsq(scaled, diag * grad, rcond=None)[0]
        decrement = -float(grad @ step)
        if not decrement > 1e-7:
            break
        slope = weight * float(prog.cost @ step)
        size = min(1.0, 0.99 * prog.max_step(y, step))
        for _halving in range(30):
            trial = y + size * step
            got = prog.value(trial)
            # Change of the objective computed as a difference (no cancellation in weight * cost . y).
            if got is not None and size * slope + (got - phi) <= -0.25 * size * decrement:
                break
            size *= 0.5
        else:
            break
        y = trial
        if (size < 1e-3 and decrement < 1e-4) or (stop is not None and stop(y)):
            break
    return y


def _socp_solve(prog: _ConeProgram, y: np.ndarray, *, gap_tol: float = 1e-9,
                stop: Callable[[np.ndarray], bool] | None = None,
                lower_bound_above: float | None = None) -> np.ndarray:
    """Barrier method (Boyd & Vandenberghe 11.3) from a strictly feasible ``y``.

    Stops when the duality gap ``nu / T <= gap_tol * max(1, |cost . y|)``, when ``stop(y)`` holds (checked
    after every Newton step) or when the certified lower bound ``cost . y - nu / T`` of the optimum exceeds
    ``lower_bound_above``.
    """
    weight = 1.0
    while True:
        y = _centre(prog, y, weight, stop)
        value = float(prog.cost @ y)
        gap = prog.degree / weight
        if (stop is not None and stop(y)) or gap <= gap_tol * max(1.0, abs(value)):
            return y
        if lower_bound_above is not None and value - gap > lower_bound_above:
            return y
        weight *= 50.0


def _socp_strictly_feasible(prog: _ConeProgram, y: np.ndarray, keep_a: np.ndarray,
                            keep_b: np.ndarray) -> np.ndarray | None:
    """Phase I: a y strictly inside all cones of ``prog``, or None.

    Minimises s over the constraints relaxed by s (``s`` added to each cone's axis and each half-space),
    with ``s > -1`` and the half-spaces ``keep_a @ y + keep_b > 0`` kept unrelaxed (they bound the forces,
    so the phase-I problem has a minimiser), and stops as soon as ``s < 0``.
    """
    z = prog.soc_a @ y + prog.soc_b
    lin = prog.lin_a @ y + prog.lin_b
    violation = np.concatenate((np.hypot(z[:, 1], z[:, 2]) - z[:, 0], -lin, [-1.0]))
    if np.max(violation) < 0.0:
        return y
    if np.any(keep_a @ y + keep_b <= 0.0):
        return None
    r = y.size
    soc_s = np.zeros((prog.soc_b.shape[0], 3, 1))
    soc_s[:, 0, 0] = 1.0
    floor = np.zeros((1, r + 1))
    floor[0, -1] = 1.0
    relaxed = _ConeProgram(
        cost=np.concatenate((np.zeros(r), [1.0])),
        soc_a=np.concatenate((prog.soc_a, soc_s), axis=2),
        soc_b=prog.soc_b,
        lin_a=np.vstack((np.hstack((prog.lin_a, np.ones((prog.lin_b.size, 1)))), floor,
                         np.hstack((keep_a, np.zeros((keep_b.size, 1)))))),
        lin_b=np.concatenate((prog.lin_b, [1.0], keep_b)),
    )
    start = np.concatenate((y, [np.max(violation) + 1.0]))
    found = _socp_solve(relaxed, start, gap_tol=1e-10, stop=lambda x: x[-1] < -1e-6, lower_bound_above=0.0)
    return found[:r] if found[-1] < 0.0 else None


def _grasp_frames(points: np.ndarray, normals: np.ndarray, center: np.ndarray):
    t1 = reference_directions(points[None], normals[None], center[None])[0]
    d = -normals
    t2 = np.cross(normals, t1)
    return t1, t2, d


def _gfo_exact(rel: np.ndarray, t1, t2, d, mu: float, gam: float, target: np.ndarray):
    """Exact cones (SOCP): returns (forces (k, 3), torsion (k,)) in scaled units, or None if infeasible.

    Variables per contact: ``v_i = (a, b, c[, tau])``, the force ``a t1 + b t2 + c d`` in the contact frame
    and the torsion about d. The 6 equalities ``G v = target`` are eliminated (``v = v0 + Z y`` with Z a
    null-space basis; no solution means infeasible), phase I finds a y strictly inside the cones, and the
    barrier method minimises t over ``(y, t)`` with ``t > c_i``.
    """
    k = rel.shape[0]
    soft = gam > 0.0
    per = 4 if soft else 3
    frame = np.stack((t1, t2, d), axis=-1)  # (k, 3, 3): columns t1, t2, d
    g = np.zeros((6, per * k))
    for i in range(k):
        g[:3, per * i:per * i + 3] = frame[i]
        g[3:, per * i:per * i + 3] = np.cross(rel[i], frame[i].T).T
        if soft:
            g[3:, per * i + 3] = d[i]
    v0 = np.linalg.lstsq(g, target, rcond=None)[0]
    if np.linalg.norm(g @ v0 - target) > 1e-9 * max(1.0, float(np.linalg.norm(target))):
        return None
    _, s, vt = np.linalg.svd(g)
    rank = int(np.sum(s > 1e-12 * s[0]))
    null = vt[rank:].T  # (q, r)
    ia, ib, ic = (np.arange(k) * per + j for j in range(3))
    # Lorentz cones (mu c_i, a_i, b_i) and, for soft fingers, gamma c_i -+ tau_i > 0, as affine maps of y.
    soc_a = np.stack((mu * null[ic], null[ia], null[ib]), axis=1)
    soc_b = np.stack((mu * v0[ic], v0[ia], v0[ib]), axis=1)
    lin_a = np.zeros((0, null.shape[1]))
    lin_b = np.zeros(0)
    if soft:
        it = np.arange(k) * per + 3
        lin_a = np.concatenate((gam * null[ic] - null[it], gam * null[ic] + null[it]))
        lin_b = np.concatenate((gam * v0[ic] - v0[it], gam * v0[ic] + v0[it]))
    cones = _ConeProgram(np.zeros(null.shape[1]), soc_a, soc_b, lin_a, lin_b)
    if null.shape[1] == 0:
        z = soc_b
        ok = np.all(np.hypot(z[:, 1], z[:, 2]) <= z[:, 0] + 1e-9) and np.all(lin_b >= -1e-9)
        y = np.zeros(0) if ok else None
    else:
        # Phase I keeps every normal force below _GFO_FORCE_BOUND times the external wrench.
        y = _socp_strictly_feasible(cones, np.zeros(null.shape[1]), -null[ic], _GFO_FORCE_BOUND - v0[ic])
    if y is None:
        return None
    if null.shape[1]:
        c = v0[ic] + null[ic] @ y
        r = y.size
        # Phase II: variables (y, t); minimise t subject to the cones and t - c_i > 0.
        prog = _ConeProgram(
            cost=np.concatenate((np.zeros(r), [1.0])),
            soc_a=np.concatenate((soc_a, np.zeros((k, 3, 1))), axis=2),
            soc_b=soc_b,
            lin_a=np.vstack((np.hstack((lin_a, np.zeros((lin_a.shape[0], 1)))),
                             np.hstack((-null[ic], np.ones((k, 1)))))),
            lin_b=np.concatenate((lin_b, -v0[ic])),
        )
        start = np.concatenate((y, [np.max(c) + 1.0]))
        y = _socp_solve(prog, start)[:r]
    v = v0 + null @ y
    forces = np.einsum("kij,kj->ki", frame, np.stack((v[ia], v[ib], v[ic]), axis=1))
    torsion = v[np.arange(k) * per + 3] if soft else np.zeros(k)
    return forces, torsion


def _gfo_polyhedral(rel: np.ndarray, t1, t2, d, mu: float, gam: float, target: np.ndarray, m: int):
    """Inscribed m-edge cones (exact torsion bound): LP. Returns (forces, torsion) scaled, or None."""
    k = rel.shape[0]
    model = ContactModel.FRICTIONLESS if mu == 0.0 else ContactModel.HARD_FINGER
    edges = d[:, None, :] if model is ContactModel.FRICTIONLESS else None
    if edges is None:
        theta = 2.0 * np.pi * np.arange(m) / m
        tangent = np.cos(theta)[:, None] * t1[:, None, :] + np.sin(theta)[:, None] * t2[:, None, :]
        edges = d[:, None, :] + mu * tangent
    w = edges.shape[1]
    soft = gam > 0.0
    nt = k if soft else 0
    nvar = k * w + nt + 1
    a_eq = np.zeros((6, nvar))
    a_eq[:3, :k * w] = edges.reshape(-1, 3).T
    a_eq[3:, :k * w] = np.cross(np.repeat(rel, w, axis=0), edges.reshape(-1, 3)).T
    a_ub = [np.zeros((k, nvar))]
    for i in range(k):
        a_ub[0][i, i * w:(i + 1) * w] = 1.0
    a_ub[0][:, -1] = -1.0
    if soft:
        a_eq[3:, k * w:k * w + k] = d.T
        for sign in (1.0, -1.0):
            block = np.zeros((k, nvar))
            for i in range(k):
                block[i, i * w:(i + 1) * w] = -gam
                block[i, k * w + i] = sign
            a_ub.append(block)
    a_ub = np.vstack(a_ub)
    bounds = [(0, None)] * (k * w) + [(None, None)] * nt + [(0, None)]
    cost = np.zeros(nvar)
    cost[-1] = 1.0
    res = linprog(cost, A_ub=a_ub, b_ub=np.zeros(a_ub.shape[0]), A_eq=a_eq, b_eq=target, bounds=bounds,
                  method="highs", options=_HIGHS_OPTIONS)
    if res.status != 0:
        return None
    alpha = res.x[:k * w].reshape(k, w)
    forces = np.einsum("kw,kwi->ki", alpha, edges)
    torsion = res.x[k * w:k * w + k] if soft else np.zeros(k)
    return forces, torsion


def min_max_contact_force(points: Any, normals: Any, friction: float, external_wrench: Any, *,
                          exact_cones: bool = True, soft_fingers: bool = False, num_cone_edges: int = 8,
                          torsion_radius: float = 0.005, center: Any = None) -> ContactForceResult:
    """Grasp-force optimisation (Boyd & Wegbreit): minimise the largest normal force that resists a wrench.

    Solves ``min t  s.t.  sum_i G_i f_i + w_ext = 0,  f_i in K_i,  f_i . d_i <= t`` where ``d_i = -n_i`` and
    ``K_i`` is the Coulomb cone ``|f_t| <= mu f_n`` (``exact_cones``: a second-order cone program, solved by a
    log-barrier interior-point method) or its inscribed m-edge polyhedral cone (a linear program). Soft
    fingers add a torsion ``|tau_i| <= pi r**2 mu f_n`` about ``d_i``. The objective is the normal
    (squeezing) force, what a gripper's force limit bounds; Boyd & Wegbreit's ``max |f_i|`` differs from it
    by at most the factor ``sqrt(1 + mu**2)``. The exact problem must be strictly feasible (grasps that
    balance the wrench only on the cone boundary are reported infeasible).

    Args:
        points: (k, 3) contact positions, metres, object frame.
        normals: (k, 3) outward unit normals.
        friction: Coulomb mu >= 0.
        external_wrench: (6,) ``[force N, torque N m about center]`` acting on the object, e.g.
            :func:`gravity_wrench`.
        exact_cones: SOCP with exact cones (default) or LP with polyhedral cones.
        soft_fingers, num_cone_edges, torsion_radius, center: as in :func:`force_closure`.

    Returns:
        A :class:`ContactForceResult`.
    """
    p, n = validate_contacts(points, normals)
    mu = float(validate_nonnegative(friction, "friction"))
    m = validate_edges(num_cone_edges)
    r = float(validate_nonnegative(torsion_radius, "torsion_radius"))
    c = validate_center(center)
    w = np.asarray(external_wrench, dtype=np.float64) if np.ndim(external_wrench) == 1 else None
    if w is None or w.shape != (6,) or not np.all(np.isfinite(w)):
        raise GraspQualityError(
            f"external_wrench: expected a finite (6,) [force, torque], got {external_wrench!r}")
    k = p.shape[0]
    rel = p - c
    length = max(float(np.max(np.linalg.norm(rel, axis=1))), 1e-12)
    scale = max(float(np.linalg.norm(w[:3])), float(np.linalg.norm(w[3:])) / length)
    if scale == 0.0:
        return ContactForceResult(True, 0.0, np.zeros((k, 3)), np.zeros(k))
    target = -np.concatenate((w[:3], w[3:] / length)) / scale
    gam = float(torsion_coefficient(mu, r)) / length if soft_fingers else 0.0
    t1, t2, d = _grasp_frames(p, n, c)
    if exact_cones and mu > 0.0:
        sol = _gfo_exact(rel / length, t1, t2, d, mu, gam, target)
    else:
        sol = _gfo_polyhedral(rel / length, t1, t2, d, mu, gam, target, m)
    if sol is None:
        return ContactForceResult(False, float("inf"), np.full((k, 3), np.nan), np.full(k, np.nan))
    forces, torsion = sol
    normal = np.einsum("ki,ki->k", forces, d)
    return ContactForceResult(True, float(np.max(normal)) * scale, forces * scale, torsion * scale * length)
