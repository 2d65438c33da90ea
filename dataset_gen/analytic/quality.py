"""Analytic grasp quality: force closure, epsilon, volume, minimum friction (pure numpy/scipy).

Pipeline stage 2 (analytic labels): contacts in the object frame -> wrench generators -> hull -> metric.

Conventions (DESIGN.md, binding): ``points`` (k, 3) contact positions in metres in the object frame;
``normals`` (k, 3) OUTWARD unit surface normals; contact forces push along ``-n`` into the object;
``friction`` is the Coulomb mu (0 = frictionless, normal force only); torques are
``(p - center) x f`` times ``torque_scale`` (pass ``1 / rho`` with rho the largest centre-of-mass to surface
distance to make epsilon comparable across object sizes). Wrench generators are built by
:mod:`dataset_gen.analytic.wrench` (m-edge inscribed cones, unit normal force per generator; the soft-finger set is
"cone edges + normal force with +/- gamma n torsion", m + 2 points a contact, ``gamma = (2/3) mu r``).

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
* ``force_closure`` - a linear program, no hull: closure iff ``rank(G) = 6`` and the generator matrix G has a
  strictly positive null vector (``max s  s.t.  G lam = 0, sum(lam) = 1, lam_j >= s >= 0``, HiGHS, see
  ``_closure_margin`` and docs/metrics.md); ``s > LP_MARGIN_TOL``.
* ``min_max_contact_force`` - grasp-force optimisation, re-exported from :mod:`dataset_gen.analytic.grasp_force`.
* ``min_friction_for_closure`` - the GraspNet-1Billion label: smallest mu on a grid that gives closure.

Degenerate input is detected *before* qhull (:mod:`dataset_gen.analytic.hull`: rank test, qhull options).
Cheap exact necessary conditions skip qhull for grasps that cannot be in closure (fewer than 7 generators,
one contact, two hard fingers whose wrenches have no moment about the contact line, and for two soft fingers
Nguyen's condition that the contact line lies in both friction cones, widened by the angle the small torsion
can make up, see ``_soft_pair_may_close``). An epsilon below ``EPS_TOL`` times the largest generator norm is
reported as exactly 0.0 (origin on the boundary).
The origin need not be added to the points (Wright & Fisher): the facet offsets already tell.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

from dataset_gen.analytic import hull as _hulls
from dataset_gen.analytic.grasp_force import ContactForceResult, gravity_wrench, min_max_contact_force
from dataset_gen.analytic.hull import (
    QHULL_OPTIONS,
    RANK_TOL,
    accepted_hull,
    full_rank,
    hull_equations,
)
from dataset_gen.analytic.wrench import (
    DEFAULT_FRICTION,
    ContactModel,
    ContactType,
    GraspQualityError,
    WrenchNorm,
    contact_wrenches,
    friction_cone_edges,
    torsion_coefficient,
    validate_center,
    validate_contacts,
    validate_nonnegative,
    wrench_points_batch,
)

__all__ = [
    "GraspQualityError",
    "ContactModel",
    "ContactType",
    "WrenchNorm",
    "ContactForceResult",
    "DEFAULT_FRICTION",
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
LP_MARGIN_TOL = 1e-9
"""Force closure needs the LP margin (smallest weight of a normalised positive null vector) above this."""
DEFAULT_FRICTION_GRID = tuple(round(0.1 * i, 10) for i in range(1, 11))
"""The GraspNet-1Billion friction grid 0.1, 0.2, ..., 1.0."""

_HIGHS_OPTIONS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}
_MINKOWSKI_PRUNE = 2000  # prune partial Minkowski sums to their hull vertices above this many points
_EXPAND_FACETS = 4  # GWS support points added per expansion step (from this many nearest facets)
_EXPAND_MAX_ITER = 500


# ------------------------------------------------------------------------------------------ preparation


@dataclasses.dataclass(frozen=True)
class _Group:
    """Grasps of one batch that share a contact model, with their generators."""

    model: ContactType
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


def _prepare(points: Any, normals: Any, model: ContactModel, *, friction: Any = None, center: Any = None,
             torque_scale: Any = None, task: Any = None, batch: bool) -> _Batch:
    """Validate contacts and build the generators of each contact-type group (frictionless / frictional).

    ``friction`` and ``torque_scale`` (scalar or, in batch form, (N,)) override the model's values; with a
    ``task`` ellipsoid the generators are mapped by its inverse (:func:`epsilon`).
    """
    if not isinstance(model, ContactModel):
        raise GraspQualityError(f"model: expected a ContactModel, got {type(model).__name__}")
    p, n = validate_contacts(points, normals, batch=batch)
    if not batch:
        p, n = p[None], n[None]
    size = p.shape[0]
    shape = None if not batch else (size,)
    mu = model.friction if friction is None else validate_nonnegative(friction, "friction", shape)
    mu = np.broadcast_to(mu, (size,)).astype(np.float64)
    ts = model.torque_scale if torque_scale is None else validate_nonnegative(torque_scale, "torque_scale", shape)
    ts = np.broadcast_to(ts, (size,)).astype(np.float64)
    c = validate_center(center, size) if batch else validate_center(center)[None]
    m, r = model.num_cone_edges, model.torsion_radius
    inv = None if task is None else _task_inverse(task, size, batch)
    groups = []
    for kind, mask in ((ContactType.FRICTIONLESS, mu == 0.0), (model.frictional_type(), mu > 0.0)):
        idx = np.flatnonzero(mask)
        if idx.size == 0:
            continue
        w = wrench_points_batch(p[idx], n[idx], mu[idx], kind, m, r, c[idx], ts[idx])
        if inv is not None:
            w = np.einsum("nij,nkwj->nkwi", inv[idx], w)
        may = _PREFILTERS[kind](p[idx], n[idx], mu[idx], r, w) & (ts[idx] > 0.0)
        may &= w.shape[1] * w.shape[2] >= 7
        groups.append(_Group(kind, idx, w, may))
    return _Batch(size, p, n, mu, c, ts, tuple(groups))


def _task_inverse(task: Any, size: int, batch: bool) -> np.ndarray:
    """(N, 6, 6) inverses of the task ellipsoid matrices (scalar form: one (6, 6); batch: (6, 6) or (N, 6, 6))."""
    a = np.asarray(task, dtype=np.float64)
    if a.shape == (6, 6):
        a = np.broadcast_to(a, (size, 6, 6))
    if a.shape != (size, 6, 6) or not np.all(np.isfinite(a)):
        want = "(6, 6) or (N, 6, 6)" if batch else "(6, 6)"
        raise GraspQualityError(f"task: expected a finite {want} ellipsoid matrix, got shape {np.shape(task)}")
    s = np.linalg.svd(a, compute_uv=False)
    if np.any(s[:, -1] <= RANK_TOL * s[:, 0]):
        raise GraspQualityError("task: expected an invertible ellipsoid matrix (every semi-axis > 0)")
    return np.linalg.inv(a)


def _scalar_model(friction: Any, soft_fingers: bool, num_cone_edges: Any, torsion_radius: Any,
                  torque_scale: Any, norm: Any = "L1") -> ContactModel:
    """The ContactModel of the DESIGN.md scalar keywords."""
    return ContactModel(friction=friction, soft_fingers=soft_fingers, num_cone_edges=num_cone_edges,
                        torsion_radius=torsion_radius, torque_scale=torque_scale, norm=norm)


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


_PREFILTERS: dict[ContactType, Callable[..., np.ndarray]] = {
    ContactType.FRICTIONLESS: _always,
    ContactType.HARD_FINGER: _hard_may_close,
    ContactType.SOFT_FINGER: _soft_pair_may_close,
}


def _minkowski_points(contacts: np.ndarray) -> np.ndarray:
    """(k, w, 6) generators -> points whose hull is the Minkowski sum of conv(generators u {0})."""
    total = np.zeros((1, 6))
    for gens in contacts:
        local = np.concatenate((np.zeros((1, 6)), gens), axis=0)
        total = (total[:, None, :] + local[None, :, :]).reshape(-1, 6)
        if total.shape[0] > _MINKOWSKI_PRUNE and full_rank(total[None])[0]:
            found = _hulls.hull(total)
            if found is not None:
                total = total[found.vertices]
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
    return local[full_rank(flat)]


def _epsilon_l1(contacts: np.ndarray, scale: float) -> float:
    """Distance from the origin to the nearest facet of the GWH; 0.0 unless strictly inside."""
    eq = hull_equations(contacts.reshape(-1, 6))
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
            hull = ConvexHull(points, incremental=True, qhull_options=QHULL_OPTIONS[0])
        for _ in range(_EXPAND_MAX_ITER):
            eq = hull.equations if incremental else hull_equations(points)
            if eq is None:
                return None
            nearest = np.argsort(-eq[:, -1])[:_EXPAND_FACETS]
            offsets = -eq[nearest, -1]
            if offsets[0] <= 0.0:
                return 0.0
            support, new = _gws_support(contacts, eq[nearest, :-1])
            if support[0] <= offsets[0] * (1.0 + 1e-12):
                # The unmerged incremental hull is checked like the fast path of _hull_equations.
                if incremental and not accepted_hull(hull.points, eq, scale):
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
        eq = hull_equations(_minkowski_points(contacts))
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
        for j in np.flatnonzero(full_rank(centred)):
            found = _hulls.hull(to_points(group.wrenches[j]))
            out[group.index[j]] = 0.0 if found is None else float(found.volume)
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

_BATCH_ARGS = """points: (N, k, 3) contact positions, metres, object frame.
        normals: (N, k, 3) outward unit normals.
        model: the contact model (friction, soft fingers, cone edges, torsion radius, torque scale, norm).
        friction: optional scalar or (N,) mu overriding ``model.friction`` (e.g. robust samples).
        center: (3,) or (N, 3) torque reference point (default origin).
        torque_scale: optional scalar or (N,) overriding ``model.torque_scale``."""


def force_closure(points: Any, normals: Any, friction: float, *, soft_fingers: bool = False,
                  num_cone_edges: int = 8, torsion_radius: float = 0.005, center: Any = None,
                  torque_scale: float = 1.0) -> bool:
    """Whether the contacts can resist every external wrench (linear program, no hull).

    Args:
        points: (k, 3) contact positions, metres, object frame.
        normals: (k, 3) outward unit normals.
        friction: Coulomb mu >= 0 (0 = frictionless).
        soft_fingers: add soft-finger torsion ``|tau_n| <= gamma f_n`` (:func:`torsion_coefficient`).
        num_cone_edges: edges m >= 3 of the inscribed polyhedral friction cone.
        torsion_radius: soft contact radius r >= 0, metres.
        center: (3,) torque reference (default origin); closure does not depend on it.
        torque_scale: factor > 0 on torques (closure does not depend on it; 0 means no torques: False).

    Returns:
        True iff the origin is strictly inside the convex hull of the wrench generators.
    """
    model = _scalar_model(friction, soft_fingers, num_cone_edges, torsion_radius, torque_scale)
    return bool(_closure_lp_batch(_prepare(points, normals, model, center=center, batch=False))[0])


def force_closure_batch(points: Any, normals: Any, model: ContactModel, *, friction: Any = None,
                        center: Any = None, torque_scale: Any = None, method: str = "lp") -> np.ndarray:
    """:func:`force_closure` of N grasps with the same number of contacts.

    Args:
        {batch}
        method: ``"lp"`` (the linear program) or ``"hull"`` (``epsilon > 0``, usually faster).

    Returns:
        (N,) bool.
    """
    run = _closure_method(method)
    return run(_prepare(points, normals, model, friction=friction, center=center, torque_scale=torque_scale,
                        batch=True))


def epsilon(points: Any, normals: Any, friction: float, *, norm: str = "L1", soft_fingers: bool = False,
            num_cone_edges: int = 8, torsion_radius: float = 0.005, center: Any = None,
            torque_scale: float = 1.0, task: Any = None) -> float:
    """Ferrari-Canny epsilon: radius of the largest origin-centred ball in the wrench hull.

    Args:
        points: (k, 3) contact positions, metres, object frame.
        normals: (k, 3) outward unit normals.
        friction: Coulomb mu >= 0.
        norm: ``"L1"`` (grasp wrench hull, unit total normal force) or ``"Linf"`` (grasp wrench space,
            unit normal force per contact).
        soft_fingers, num_cone_edges, torsion_radius, center, torque_scale: as in :func:`force_closure`;
            epsilon is in units of [N, torque_scale * N m] per unit normal force.
        task: optional (6, 6) matrix A of a task wrench ellipsoid ``{A u : |u| <= 1}`` (wrench units as the
            generators). Then the result is Li & Sastry's task metric, the largest s with ``s E`` inside the
            hull, computed as the epsilon of the generators mapped by ``A^-1`` (A = I is plain epsilon).

    Returns:
        epsilon >= 0; exactly 0.0 when not in force closure or degenerate.
    """
    model = _scalar_model(friction, soft_fingers, num_cone_edges, torsion_radius, torque_scale, norm)
    return float(_epsilon_batch(_prepare(points, normals, model, center=center, task=task, batch=False),
                                model.wrench_norm)[0])


def epsilon_batch(points: Any, normals: Any, model: ContactModel, *, friction: Any = None, center: Any = None,
                  torque_scale: Any = None, task: Any = None) -> np.ndarray:
    """:func:`epsilon` of N grasps with the same number of contacts, in the norm ``model.norm``.

    Args:
        {batch}
        task: optional (6, 6) or (N, 6, 6) task ellipsoid matrices (Li & Sastry, see :func:`epsilon`).

    Returns:
        (N,) float64 epsilon.
    """
    batch = _prepare(points, normals, model, friction=friction, center=center, torque_scale=torque_scale,
                     task=task, batch=True)
    return _epsilon_batch(batch, model.wrench_norm)


def volume(points: Any, normals: Any, friction: float, *, norm: str = "L1", soft_fingers: bool = False,
           num_cone_edges: int = 8, torsion_radius: float = 0.005, center: Any = None,
           torque_scale: float = 1.0) -> float:
    """6-D volume of the wrench hull (GWH for L1, GWS for Linf); 0.0 when it is lower-dimensional.

    Args: as in :func:`epsilon`. Closure is not required.

    Returns:
        Volume in [N^3 (torque_scale N m)^3] per unit normal force.
    """
    model = _scalar_model(friction, soft_fingers, num_cone_edges, torsion_radius, torque_scale, norm)
    return float(_volume_batch(_prepare(points, normals, model, center=center, batch=False),
                               model.wrench_norm)[0])


def volume_batch(points: Any, normals: Any, model: ContactModel, *, friction: Any = None, center: Any = None,
                 torque_scale: Any = None) -> np.ndarray:
    """:func:`volume` of N grasps in the norm ``model.norm``; arguments as in :func:`epsilon_batch`; (N,)."""
    batch = _prepare(points, normals, model, friction=friction, center=center, torque_scale=torque_scale,
                     batch=True)
    return _volume_batch(batch, model.wrench_norm)


for _fn in (force_closure_batch, epsilon_batch):
    _fn.__doc__ = _fn.__doc__.replace("{batch}", _BATCH_ARGS)


# ------------------------------------------------------------------------- minimum friction for closure


def _validate_grid(grid: Any) -> np.ndarray:
    g = validate_nonnegative(grid, "grid", (np.size(grid),)) if np.ndim(grid) == 1 else None
    if g is None or g.size == 0:
        raise GraspQualityError(f"grid: expected a non-empty 1-D sequence of friction values, got {grid!r}")
    return np.unique(g)


def min_friction_for_closure_batch(points: Any, normals: Any, model: ContactModel, *,
                                   grid: Sequence[float] = DEFAULT_FRICTION_GRID, center: Any = None,
                                   torque_scale: Any = None, method: str = "lp") -> np.ndarray:
    """Smallest friction on ``grid`` at which each of N grasps is in force closure (inf if none).

    Closure is monotone in mu (the mu-cone's generators are convex combinations of a larger mu's, whose
    edge average is the normal force, and gamma grows with mu), so each grasp needs only a bisection over
    the sorted grid: ceil(log2(len(grid))) + 1 closure tests, vectorised over the grasps.

    Args:
        points: (N, k, 3); normals: (N, k, 3) outward unit normals.
        model: contact model (its friction is replaced by the grid values).
        grid: friction values (sorted and de-duplicated here); default 0.1, 0.2, ..., 1.0.
        center, torque_scale: as in :func:`epsilon_batch`.
        method: closure test, ``"lp"`` or ``"hull"``.

    Returns:
        (N,) float64: the grid value, or inf.
    """
    values = _validate_grid(grid)
    run = _closure_method(method)
    p, n = validate_contacts(points, normals, batch=True)
    size = p.shape[0]
    c = validate_center(center, size)
    ts = model.torque_scale if torque_scale is None else torque_scale
    ts = np.broadcast_to(validate_nonnegative(ts, "torque_scale", (size,)), (size,))

    def closes(rows: np.ndarray, level: np.ndarray) -> np.ndarray:
        if rows.size == 0:
            return np.zeros(0, dtype=bool)
        return run(_prepare(p[rows], n[rows], model, friction=values[level], center=c[rows],
                            torque_scale=ts[rows], batch=True))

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
        Others as in :func:`force_closure` and :func:`min_friction_for_closure_batch`. Two hard fingers never
        close (inf): use ``soft_fingers=True`` for parallel-jaw grasps.

    Returns:
        The grid value or ``inf``.
    """
    p, n = validate_contacts(points, normals)
    model = _scalar_model(0.0, soft_fingers, num_cone_edges, torsion_radius, torque_scale)
    c = validate_center(center)
    return float(min_friction_for_closure_batch(p[None], n[None], model, grid=grid, center=c,
                                                method=method)[0])
