"""Grasp-force optimisation (Boyd & Wegbreit): the smallest squeezing force that holds an external wrench.

Pipeline stage 2 (analytic labels), beside :mod:`dataset_gen.analytic.quality`: contacts in the object frame,
an external wrench (e.g. the object's weight, :func:`gravity_wrench`) -> the optimal contact forces. Exact
Coulomb cones by a small log-barrier second-order-cone solver (``_socp_solve``), polyhedral cones by an LP.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.optimize import linprog

from dataset_gen.analytic.wrench import (
    ContactType,
    GraspQualityError,
    reference_directions,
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
