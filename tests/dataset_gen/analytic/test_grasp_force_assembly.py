"""capacity_scale's cached constraint layout gives Clarabel the same problem as the scipy triplet build it replaced."""

from __future__ import annotations

import clarabel
import numpy as np
import pytest
from scipy import sparse

from dataset_gen.analytic.grasp_force import _CLARABEL_SETTINGS, capacity_scale, socp_problem, socp_triplets
from dataset_gen.analytic.wrench import tangent_basis, torsion_coefficient


def _reference(points, normals, group, limit, loads, center, friction, gamma, cap=1e3):
    """The triplet assembly capacity_scale used before its layout cache (scipy builds the CSC matrix)."""
    q_n, n_l = points.shape[0], loads.shape[0]
    soft = gamma is not None
    nv = 4 if soft else 3
    t1, t2 = tangent_basis(normals)
    d = -normals
    rel = points - center
    length = max(float(np.max(np.linalg.norm(rel, axis=1), initial=0.0)), 1e-9)
    dirs = np.stack((t1, t2, d), axis=1)
    g = np.zeros((q_n, nv, 6))
    g[:, :3, :3] = dirs
    g[:, :3, 3:] = np.cross(rel[:, None, :], dirs) / length
    if soft:
        g[:, 3, 3:] = d / length
    ql = np.arange(q_n * n_l)
    qq, ll = ql // n_l, ql % n_l
    col = 1 + ql * nv
    ones = np.ones(q_n * n_l)
    rows, cols, vals = [], [], []

    def put(r, c, v):
        rows.append(np.ravel(r))
        cols.append(np.ravel(c))
        vals.append(np.ravel(v))

    put(np.broadcast_to((ll * 6)[:, None, None] + np.arange(6), (q_n * n_l, nv, 6)),
        np.broadcast_to(col[:, None, None] + np.arange(nv)[None, :, None], (q_n * n_l, nv, 6)), g[qq])
    w = np.array(loads, dtype=np.float64)
    w[:, 3:] /= length
    put(np.arange(6 * n_l), np.zeros(6 * n_l, dtype=np.int64), w)
    r = 6 * n_l
    rhs = [np.zeros(r)]
    if soft:
        for sign in (1.0, -1.0):
            put(np.stack((r + ql, r + ql)), np.stack((col + 2, col + 3)), np.stack((-gamma * ones, -sign * ones)))
            r += q_n * n_l
        rhs.append(np.zeros(2 * q_n * n_l))
    n_g = limit.shape[0]
    put(r + ll * n_g + group[qq], col + 2, ones)
    rhs.append(np.tile(limit, n_l))
    r += n_g * n_l
    put([r, r + 1], [0, 0], [-1.0, 1.0])
    rhs.append(np.array([0.0, cap]))
    r += 2
    n_nonneg = r - 6 * n_l
    base = r + 3 * ql
    put(np.stack((base, base + 1, base + 2)), np.stack((col + 2, col, col + 1)),
        np.stack((-friction * ones, -ones, -ones)))
    rhs.append(np.zeros(3 * q_n * n_l))
    r += 3 * q_n * n_l
    nvar = 1 + q_n * n_l * nv
    a_mat = sparse.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(r, nvar))
    cost = np.zeros(nvar)
    cost[0] = -1.0
    cones = [clarabel.ZeroConeT(6 * n_l), clarabel.NonnegativeConeT(n_nonneg)]
    cones += [clarabel.SecondOrderConeT(3)] * (q_n * n_l)
    sol = clarabel.DefaultSolver(sparse.csc_matrix((nvar, nvar)), cost, a_mat, np.concatenate(rhs), cones,
                                 _CLARABEL_SETTINGS).solve()
    x = np.asarray(sol.x)
    v = x[1:].reshape(n_l, q_n, nv)
    forces = np.einsum("lqk,qki->lqi", v[..., :3], dirs)
    torsion = v[..., 3] if soft else np.zeros((n_l, q_n))
    return float(np.clip(x[0], 0.0, cap)), forces, torsion, a_mat


def _problem(rng, q_n, n_l):
    """Two pads of contacts around a box-like object, random loads."""
    side = np.where(np.arange(q_n) < (q_n + 1) // 2, 1.0, -1.0)
    points = np.column_stack((0.03 * side, rng.uniform(-0.01, 0.01, q_n), rng.uniform(-0.01, 0.01, q_n)))
    normals = np.column_stack((side, 0.2 * rng.standard_normal(q_n), 0.2 * rng.standard_normal(q_n)))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    group = (side < 0).astype(np.int64)
    loads = rng.standard_normal((n_l, 6)) * np.array([1, 1, 1, 0.02, 0.02, 0.02])
    return points, normals, group, np.full(2, 5.0), loads, rng.uniform(-0.005, 0.005, 3)


@pytest.mark.parametrize("soft", [False, True])
def test_the_same_solution_bit_for_bit_as_the_scipy_assembly(soft):
    rng = np.random.default_rng(0)
    for trial in range(40):
        q_n, n_l = int(rng.integers(1, 12)), int(rng.integers(1, 5))
        points, normals, group, limit, loads, center = _problem(rng, q_n, n_l)
        mu = float(rng.uniform(0.0, 1.0))
        gamma = float(torsion_coefficient(mu, 0.005)) if soft else None
        cap = float(rng.choice([1e3, 2.5]))
        s, forces, torsion = capacity_scale(points, normals, group, limit, loads, center, mu, gamma, cap=cap)
        s_ref, f_ref, t_ref, a_ref = _reference(points, normals, group, limit, loads, center, mu, gamma, cap)
        assert s == s_ref, trial
        np.testing.assert_array_equal(forces, f_ref)
        np.testing.assert_array_equal(torsion, t_ref)
        a_mat = socp_problem(points, normals, group, limit, loads, center, mu, gamma, cap)[0]
        np.testing.assert_array_equal(a_mat.indptr, a_ref.indptr)
        np.testing.assert_array_equal(a_mat.indices, a_ref.indices)
        np.testing.assert_array_equal(a_mat.data, a_ref.data)  # explicit zeros too


def test_triplets_have_no_repeated_entry_and_fill_the_cone_rows():
    rows, cols, kinds, n_rows, n_nonneg = socp_triplets(5, 3, 2, np.array([0, 0, 0, 1, 1]), True)
    assert len(set(zip(rows.tolist(), cols.tolist()))) == len(rows)
    assert rows.max() == n_rows - 1 and set(np.unique(rows)) == set(range(n_rows))
    assert n_nonneg == 2 * 15 + 2 * 3 + 2  # torsion bounds, group totals, 0 <= s <= cap
    assert (kinds == 0).sum() == 15 * 4 * 6 and (kinds == 2).sum() == 30 and (kinds == 3).sum() == 15


def test_a_known_capacity_is_unchanged_after_other_shapes_used_the_cache():
    """Two opposite contacts squeezing 5 N with mu 0.5 hold 5 N of tangential load: s = 1 for 5 N."""
    points = np.array([[0.02, 0.0, 0.0], [-0.02, 0.0, 0.0]])
    normals = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    load = np.array([[0.0, 0.0, -5.0, 0.0, 0.0, 0.0]])
    args = (points, normals, np.array([0, 1]), np.full(2, 5.0), load, np.zeros(3), 0.5, None)
    first = capacity_scale(*args)[0]
    rng = np.random.default_rng(1)
    for _ in range(5):  # other problems of the same and other shapes in between
        p, n, g, lim, lo, c = _problem(rng, 2, 1)
        capacity_scale(p, n, g, lim, lo, c, 0.3, None)
    assert capacity_scale(*args)[0] == first
    assert first == pytest.approx(1.0, rel=1e-6)
