"""Grasp-force optimisation (Boyd & Wegbreit): the smallest squeezing force that holds an external wrench.

Pipeline stage 2 (analytic labels), beside :mod:`dataset_gen.analytic.quality`: contacts in the object frame,
an external wrench (e.g. the object's weight, :func:`gravity_wrench`) -> the optimal contact forces. Exact
Coulomb cones are a second-order-cone program solved by Clarabel (:func:`capacity_scale`, which also serves
the pad-patch label of :mod:`dataset_gen.analytic.gfo`); polyhedral cones are an LP (HiGHS).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import clarabel
import numpy as np
from scipy import sparse
from scipy.optimize import linprog

from dataset_gen.analytic.wrench import (
    ContactType,
    GraspQualityError,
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
    t1, t2 = tangent_basis(normals)
    d = -normals
    rel = points - center
    length = max(float(np.max(np.linalg.norm(rel, axis=1), initial=0.0)), 1e-9)
    dirs = np.stack((t1, t2, d), axis=1)  # (Q, 3, 3) columns a, b, c of each contact
    g = np.zeros((q_n, nv, 6))
    g[:, :3, :3] = dirs
    g[:, :3, 3:] = np.cross(rel[:, None, :], dirs) / length
    if soft:
        g[:, 3, 3:] = d / length
    ql = np.arange(q_n * n_l)
    qq, ll = ql // n_l, ql % n_l
    col = 1 + ql * nv  # column of a_lq; variable 0 is s
    ones = np.ones(q_n * n_l)
    rows, cols, vals = [], [], []

    def put(r, c, v):
        rows.append(np.ravel(r))
        cols.append(np.ravel(c))
        vals.append(np.ravel(v))

    # Equilibrium (zero cone): 6 rows per load.
    put(np.broadcast_to((ll * 6)[:, None, None] + np.arange(6), (q_n * n_l, nv, 6)),
        np.broadcast_to(col[:, None, None] + np.arange(nv)[None, :, None], (q_n * n_l, nv, 6)), g[qq])
    w = np.array(loads, dtype=np.float64)
    w[:, 3:] /= length
    put(np.arange(6 * n_l), np.zeros(6 * n_l, dtype=np.int64), w)
    r = 6 * n_l
    rhs = [np.zeros(r)]
    if soft:  # gamma c -+ tau >= 0
        for sign in (1.0, -1.0):
            put(np.stack((r + ql, r + ql)), np.stack((col + 2, col + 3)), np.stack((-gamma * ones, -sign * ones)))
            r += q_n * n_l
        rhs.append(np.zeros(2 * q_n * n_l))
    n_g = limit.shape[0]  # group totals: limit_g - sum c >= 0
    put(r + ll * n_g + group[qq], col + 2, ones)
    rhs.append(np.tile(limit, n_l))
    r += n_g * n_l
    put([r, r + 1], [0, 0], [-1.0, 1.0])  # 0 <= s <= cap
    rhs.append(np.array([0.0, cap]))
    r += 2
    n_nonneg = r - 6 * n_l
    base = r + 3 * ql  # Lorentz cones (mu c, a, b)
    put(np.stack((base, base + 1, base + 2)), np.stack((col + 2, col, col + 1)),
        np.stack((-friction * ones, -ones, -ones)))
    rhs.append(np.zeros(3 * q_n * n_l))
    r += 3 * q_n * n_l
    nvar = 1 + q_n * n_l * nv
    a_mat = sparse.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                              shape=(r, nvar))
    cost = np.zeros(nvar)
    cost[0] = -1.0
    cones = [clarabel.ZeroConeT(6 * n_l), clarabel.NonnegativeConeT(n_nonneg)]
    cones += [clarabel.SecondOrderConeT(3)] * (q_n * n_l)
    solver = clarabel.DefaultSolver(sparse.csc_matrix((nvar, nvar)), cost, a_mat, np.concatenate(rhs), cones,
                                    _CLARABEL_SETTINGS)
    sol = solver.solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):  # pragma: no cover - s = 0 is always feasible
        raise GraspQualityError(f"grasp-force optimisation: the conic solver failed ({sol.status})")
    x = np.asarray(sol.x)
    v = x[1:].reshape(n_l, q_n, nv)
    forces = np.einsum("lqk,qki->lqi", v[..., :3], dirs)
    torsion = v[..., 3] if soft else np.zeros((n_l, q_n))
    return float(np.clip(x[0], 0.0, cap)), forces, torsion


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
