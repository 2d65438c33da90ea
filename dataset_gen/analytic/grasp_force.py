"""Grasp-force optimisation (Boyd & Wegbreit): the smallest squeezing force that holds an external wrench.

Pipeline stage 2 (analytic labels), beside :mod:`dataset_gen.analytic.quality`: contacts in the object frame,
an external wrench (e.g. the object's weight, :func:`gravity_wrench`) -> the optimal contact forces. Exact
Coulomb cones are a second-order-cone program solved by Clarabel (:func:`capacity_scale`, which also serves
the pad-patch label of :mod:`dataset_gen.analytic.gfo`); polyhedral cones are an LP (HiGHS).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import clarabel
import numpy as np
from scipy import sparse
from scipy.optimize import linprog

from dataset_gen.analytic.wrench import (
    ContactType,
    GraspQualityError,
    cross3,
    reference_directions,
    tangent_basis,
    torsion_coefficient,
    validate_center,
    validate_contacts,
    validate_edges,
    validate_nonnegative,
)

__all__ = ["ContactForceResult", "gravity_wrench", "min_max_contact_force"]

_HIGHS_OPTIONS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}
_GFO_FORCE_BOUND = 1e6  # normal forces above this many times |w_ext| count as infeasible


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


def capacity_scale(points: np.ndarray, normals: np.ndarray, group: np.ndarray, limit: np.ndarray,
                   loads: np.ndarray, center: np.ndarray, friction: float, gamma: float | None, *,
                   cap: float = 1e3) -> tuple[float, np.ndarray, np.ndarray]:
    """Largest scale s <= cap such that contact forces resist ``s * loads[l]`` for every load (exact cones).

    Solves with Clarabel the second-order-cone program ``max s  s.t.  for each load l:
    sum_q [f_lq; (p_q - center) x f_lq + tau_lq d_q] + s w_l = 0,  |f_t| <= mu f_n,  |tau_lq| <= gamma f_n,
    sum_{q in group g} f_n,lq <= limit_g``, each load with its own contact forces (the loads act at
    different times). ``s = 0`` is always feasible, so there is no infeasible case: a grasp that cannot
    resist a load at all gets 0. Torque rows are scaled by the largest lever arm for conditioning.

    Args:
        points: (Q, 3) contact points, m. normals: (Q, 3) OUTWARD unit normals (force along -n).
        group: (Q,) int group of each contact (a finger pad); limit: (G,) bound on each group's total
            normal force, N.
        loads: (L, 6) external wrenches on the object ``[force N, torque N m about center]``.
        center: (3,) torque reference. friction: Coulomb mu >= 0.
        gamma: soft-finger torsion coefficient (m) of every contact, or None for hard contacts.
        cap: upper bound of s.

    Returns:
        ``(s, forces (L, Q, 3) N, torsion (L, Q) N m)`` at ``s`` (forces resisting ``s * loads``).
    """
    q_n, n_l = points.shape[0], loads.shape[0]
    soft = gamma is not None
    nv = 4 if soft else 3
    a_mat, rhs, lay, dirs = socp_problem(points, normals, group, limit, loads, center, friction, gamma, cap)
    solver = clarabel.DefaultSolver(lay.p_mat, lay.cost, a_mat, rhs, lay.cones, _CLARABEL_SETTINGS)
    sol = solver.solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):  # pragma: no cover - s = 0 is always feasible
        raise GraspQualityError(f"grasp-force optimisation: the conic solver failed ({sol.status})")
    x = np.asarray(sol.x)
    v = x[1:].reshape(n_l, q_n, nv)
    forces = np.einsum("lqk,qki->lqi", v[..., :3], dirs)
    torsion = v[..., 3] if soft else np.zeros((n_l, q_n))
    return float(np.clip(x[0], 0.0, cap)), forces, torsion


def socp_problem(points: np.ndarray, normals: np.ndarray, group: np.ndarray, limit: np.ndarray, loads: np.ndarray,
                 center: np.ndarray, friction: float, gamma: float | None, cap: float) -> tuple[Any, ...]:
    """The constraint matrix and right-hand side of :func:`capacity_scale` (same arguments).

    Returns:
        ``(A (rows, 1 + Q L nv) CSC, b (rows,), layout, dirs (Q, 3, 3))``: the entries are written into the
        cached pattern of this problem shape (:func:`_socp_layout`); ``dirs`` are each contact's force axes.
    """
    q_n, n_l = points.shape[0], loads.shape[0]
    soft = gamma is not None
    nv = 4 if soft else 3
    t1, t2 = tangent_basis(normals)
    d = -normals
    rel = points - center
    length = max(float(np.max(np.linalg.norm(rel, axis=1), initial=0.0)), 1e-9)
    dirs = np.stack((t1, t2, d), axis=1)  # (Q, 3, 3) columns a, b, c of each contact
    g = np.zeros((q_n, nv, 6))
    g[:, :3, :3] = dirs
    g[:, :3, 3:] = cross3(rel[:, None, :], dirs) / length  # np.cross's arithmetic, without its overhead
    if soft:
        g[:, 3, 3:] = d / length
    w = np.array(loads, dtype=np.float64)
    w[:, 3:] /= length  # torque rows scaled by the largest lever arm
    group = np.asarray(group, dtype=np.int64)
    lay = _socp_layout(q_n, n_l, int(limit.shape[0]), group.tobytes(), soft)
    vals = lay.template.copy()  # the entries in the order of socp_triplets
    vals[: lay.n_g_entries] = np.repeat(g, n_l, axis=0).ravel()
    vals[lay.n_g_entries: lay.n_g_entries + w.size] = w.ravel()
    if soft:
        vals[lay.gamma_at] = -gamma
    vals[lay.friction_at] = -friction
    a_mat = sparse.csc_matrix((vals[lay.order], lay.indices, lay.indptr), shape=lay.shape)
    rhs = np.zeros(lay.shape[0])
    rhs[lay.limit_rows] = np.tile(limit, n_l)
    rhs[lay.cap_row] = cap
    return a_mat, rhs, lay, dirs


def socp_triplets(q_n: int, n_l: int, n_g: int, group: np.ndarray, soft: bool) -> tuple[np.ndarray, ...]:
    """Sparsity of :func:`capacity_scale`'s constraint matrix: ``(rows, cols, kinds, n_rows, n_nonneg)``.

    ``kinds`` marks each entry: 0 the equilibrium block's ``G`` (``(Q n_l, nv, 6)`` in C order), 1 the loads,
    2 a soft-finger ``-gamma``, 3 a ``-mu``, 4 a constant (``-1``, ``1``); ``n_rows`` is the number of rows,
    ``n_nonneg`` the size of the non-negative cone. The row blocks: 6 equilibrium rows per load (zero cone), the
    soft-finger torsion bounds, the group totals, ``0 <= s <= cap`` (non-negative cone), one Lorentz cone
    ``(mu c, a, b)`` per contact and load. No (row, column) appears twice.
    """
    nv = 4 if soft else 3
    ql = np.arange(q_n * n_l)
    qq, ll = ql // n_l, ql % n_l
    col = 1 + ql * nv  # column of a_lq; variable 0 is s
    blocks: list[tuple[np.ndarray, np.ndarray, int]] = []
    shape = (q_n * n_l, nv, 6)
    blocks.append((np.broadcast_to((ll * 6)[:, None, None] + np.arange(6), shape),
                   np.broadcast_to(col[:, None, None] + np.arange(nv)[None, :, None], shape), 0))
    blocks.append((np.arange(6 * n_l), np.zeros(6 * n_l, dtype=np.int64), 1))
    r = 6 * n_l
    if soft:  # gamma c -+ tau >= 0
        for _ in range(2):
            blocks.append((r + ql, col + 2, 2))
            blocks.append((r + ql, col + 3, 4))
            r += q_n * n_l
    blocks.append((r + ll * n_g + group[qq], col + 2, 4))  # group totals: limit_g - sum c >= 0
    r += n_g * n_l
    blocks.append((np.array([r, r + 1]), np.array([0, 0]), 4))  # 0 <= s <= cap
    r += 2
    n_nonneg = r - 6 * n_l
    base = r + 3 * ql  # Lorentz cones (mu c, a, b)
    blocks.append((base, col + 2, 3))
    blocks.append((base + 1, col, 4))
    blocks.append((base + 2, col + 1, 4))
    r += 3 * q_n * n_l
    rows = np.concatenate([np.ravel(b[0]) for b in blocks])
    cols = np.concatenate([np.ravel(b[1]) for b in blocks])
    kinds = np.concatenate([np.full(np.size(b[0]), b[2], dtype=np.int8) for b in blocks])
    return rows, cols, kinds, r, n_nonneg


@dataclasses.dataclass(frozen=True, eq=False)
class _SocpLayout:
    """The fixed part of one problem shape of :func:`capacity_scale` (built once, reused)."""

    template: np.ndarray  # (nnz,) entries in triplet order, constants set
    n_g_entries: int
    gamma_at: np.ndarray
    friction_at: np.ndarray
    order: np.ndarray  # triplet order -> CSC order
    indices: np.ndarray  # CSC row indices
    indptr: np.ndarray  # CSC column pointers
    p_mat: sparse.csc_matrix
    cost: np.ndarray
    cones: list
    shape: tuple[int, int]
    limit_rows: np.ndarray
    cap_row: int


@functools.lru_cache(maxsize=1024)
def _socp_layout(q_n: int, n_l: int, n_g: int, group: bytes, soft: bool) -> _SocpLayout:
    """CSC pattern of the constraint matrix, the same arrays ``scipy.sparse.csc_matrix`` builds from the
    triplets (columns ascending, rows ascending in each column, explicit zeros kept), so Clarabel gets the
    same problem bit for bit (tested)."""
    nv = 4 if soft else 3
    rows, cols, kinds, n_rows, n_nonneg = socp_triplets(q_n, n_l, n_g, np.frombuffer(group, dtype=np.int64), soft)
    nvar = 1 + q_n * n_l * nv
    template = np.zeros(len(kinds))
    template[kinds == 4] = _constant_entries(q_n, n_l, soft)
    order = np.lexsort((rows, cols))
    index = np.int32 if max(len(rows), n_rows, nvar) < np.iinfo(np.int32).max else np.int64  # as scipy picks
    indptr = np.zeros(nvar + 1, dtype=index)
    np.cumsum(np.bincount(cols, minlength=nvar), out=indptr[1:])
    indices = rows[order].astype(index)
    cost = np.zeros(nvar)
    cost[0] = -1.0
    cones = [clarabel.ZeroConeT(6 * n_l), clarabel.NonnegativeConeT(n_nonneg)]
    cones += [clarabel.SecondOrderConeT(3)] * (q_n * n_l)
    first_limit = 6 * n_l + (2 * q_n * n_l if soft else 0)
    return _SocpLayout(template, q_n * n_l * nv * 6, np.flatnonzero(kinds == 2), np.flatnonzero(kinds == 3),
                       order, indices, indptr, sparse.csc_matrix((nvar, nvar)), cost, cones, (n_rows, nvar),
                       np.arange(first_limit, first_limit + n_g * n_l), first_limit + n_g * n_l + 1)


def _constant_entries(q_n: int, n_l: int, soft: bool) -> np.ndarray:
    """The constant entries of :func:`socp_triplets` (kind 4), in their order."""
    ones = np.ones(q_n * n_l)
    parts = [-ones, ones] if soft else []  # the two torsion bounds' tau coefficients: -sign
    parts += [ones, np.array([-1.0, 1.0]), -ones, -ones]  # group totals, s bounds, cone rows a and b
    return np.concatenate(parts)


def _clarabel_settings() -> Any:
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    return settings


_CLARABEL_SETTINGS = _clarabel_settings()


def _grasp_frames(points: np.ndarray, normals: np.ndarray, center: np.ndarray):
    t1 = reference_directions(points[None], normals[None], center[None])[0]
    d = -normals
    t2 = np.cross(normals, t1)
    return t1, t2, d


def _gfo_exact(rel: np.ndarray, normals: np.ndarray, mu: float, gam: float, target: np.ndarray):
    """Exact cones (Clarabel SOCP) on a normalised problem: (forces (k, 3), torsion (k,)), or None if infeasible.

    The smallest largest normal force t for ``target`` is ``1 / s`` with s the largest scale of ``target``
    that normal forces <= 1 resist (:func:`capacity_scale`, one group per contact).
    """
    k = rel.shape[0]
    s, forces, torsion = capacity_scale(rel, normals, np.arange(k), np.ones(k), -target[None], np.zeros(3), mu,
                                        gam if gam > 0.0 else None, cap=_GFO_FORCE_BOUND)
    if not s > 1.0 / _GFO_FORCE_BOUND:
        return None
    return forces[0] / s, torsion[0] / s


def _gfo_polyhedral(rel: np.ndarray, t1, t2, d, mu: float, gam: float, target: np.ndarray, m: int):
    """Inscribed m-edge cones (exact torsion bound): LP. Returns (forces, torsion) scaled, or None."""
    k = rel.shape[0]
    model = ContactType.FRICTIONLESS if mu == 0.0 else ContactType.HARD_FINGER
    edges = d[:, None, :] if model is ContactType.FRICTIONLESS else None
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
    fingers add a torsion ``|tau_i| <= (2/3) mu r f_n`` about ``d_i``. The objective is the normal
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
        sol = _gfo_exact(rel / length, n, mu, gam, target)
    else:
        sol = _gfo_polyhedral(rel / length, t1, t2, d, mu, gam, target, m)
    if sol is None:
        return ContactForceResult(False, float("inf"), np.full((k, 3), np.nan), np.full(k, np.nan))
    forces, torsion = sol
    normal = np.einsum("ki,ki->k", forces, d)
    return ContactForceResult(True, float(np.max(normal)) * scale, forces * scale, torsion * scale * length)
