"""Property tests (hypothesis) for the analytic grasp metrics."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from dataset_gen.analytic.quality import (
    DEFAULT_FRICTION_GRID,
    contact_wrenches,
    epsilon,
    force_closure,
    min_friction_for_closure,
    min_max_contact_force,
    volume,
)

PROPS = settings(deadline=None, max_examples=40, derandomize=True,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@st.composite
def grasps(draw, k_min: int = 2, k_max: int = 4):
    """(points, normals, mu, soft, center): contacts on a noisy sphere, the first two nearly antipodal."""
    k = draw(st.integers(k_min, k_max))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    tilt = draw(st.floats(0.0, 0.6))
    radius = draw(st.floats(0.01, 0.06))
    n = _unit(rng.normal(size=(k, 3)))
    n[1] = _unit(-n[0] + tilt * rng.normal(size=3))
    p = radius * n + rng.normal(scale=0.2 * radius, size=(k, 3))
    mu = draw(st.floats(0.05, 1.2))
    soft = draw(st.booleans())
    center = rng.normal(scale=0.1 * radius, size=3)
    return p, n, mu, soft, center


def _rotation(seed: int) -> np.ndarray:
    a, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    a = a * np.sign(np.diag(r))
    return a if np.linalg.det(a) > 0 else -a


@PROPS
@given(grasps())
def test_epsilon_positive_iff_lp_closure(g):
    p, n, mu, soft, c = g
    kw = {"soft_fingers": soft, "center": c, "torque_scale": 20.0}
    eps = epsilon(p, n, mu, **kw)
    assert eps >= 0.0
    assert (eps > 0.0) == force_closure(p, n, mu, **kw)


@PROPS
@given(grasps(), st.integers(0, 2**32 - 1))
def test_ball_fits_under_every_support_value(g, seed):
    """eps <= h(u) = max_j u . w_j for every unit direction u (the ball is inside the hull)."""
    p, n, mu, soft, c = g
    kw = {"soft_fingers": soft, "center": c, "torque_scale": 20.0}
    eps = epsilon(p, n, mu, **kw)
    assume(eps > 0.0)
    w = contact_wrenches(p, n, mu, **kw).reshape(-1, 6)
    u = _unit(np.random.default_rng(seed).normal(size=(64, 6)))
    assert np.all(np.max(u @ w.T, axis=1) >= eps * (1 - 1e-12))


@PROPS
@given(grasps(), st.floats(0.0, 0.8))
def test_monotone_in_friction_and_soft_dominates_hard(g, extra):
    p, n, mu, soft, c = g
    kw = {"center": c, "torque_scale": 20.0}
    hard = epsilon(p, n, mu, **kw)
    assume(hard > 0.0)  # 0 >= 0 would pass whatever the code does
    assert epsilon(p, n, mu + extra, **kw) >= hard * (1 - 1e-12)
    assert epsilon(p, n, mu, soft_fingers=True, **kw) >= hard * (1 - 1e-12)
    assert volume(p, n, mu, soft_fingers=True, **kw) >= volume(p, n, mu, **kw) * (1 - 1e-9)


@PROPS
@given(grasps(k_max=3))
def test_linf_dominates_l1(g):
    p, n, mu, soft, c = g
    kw = {"soft_fingers": soft, "center": c, "torque_scale": 20.0, "num_cone_edges": 4}
    l1 = epsilon(p, n, mu, **kw)
    assume(l1 > 0.0)
    assert epsilon(p, n, mu, norm="Linf", **kw) >= l1 * (1 - 1e-12)


@PROPS
@given(grasps(), st.integers(0, 2**32 - 1), st.floats(-1.0, 1.0))
def test_rigid_motion_invariance(g, seed, shift):
    p, n, mu, soft, c = g
    rot = _rotation(seed)
    t = np.array([shift, -0.5 * shift, 0.25])
    kw = {"soft_fingers": soft, "torque_scale": 20.0}
    a_eps, a_vol = epsilon(p, n, mu, center=c, **kw), volume(p, n, mu, center=c, **kw)
    assume(a_eps > 0.0)  # an invariance of 0 == 0 proves nothing
    moved = (p @ rot.T + t, n @ rot.T, mu)
    b_eps, b_vol = epsilon(*moved, center=c @ rot.T + t, **kw), volume(*moved, center=c @ rot.T + t, **kw)
    assert math.isclose(a_eps, b_eps, rel_tol=1e-9, abs_tol=1e-15)
    assert math.isclose(a_vol, b_vol, rel_tol=1e-9, abs_tol=1e-18)


@PROPS
@given(grasps(), st.floats(0.2, 5.0))
def test_size_scaling_with_torque_scale(g, s):
    p, n, mu, _, c = g
    a = epsilon(p, n, mu, center=c, torque_scale=20.0)
    assume(a > 0.0)
    b = epsilon(s * p, n, mu, center=s * c, torque_scale=20.0 / s)
    assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-15)


@PROPS
@given(grasps(k_max=3))
def test_min_friction_is_first_closing_grid_value(g):
    p, n, _, soft, c = g
    kw = {"soft_fingers": soft, "center": c}
    got = min_friction_for_closure(p, n, **kw)
    grid = list(DEFAULT_FRICTION_GRID)
    if math.isinf(got):
        assert not force_closure(p, n, grid[-1], **kw)
    else:
        assert force_closure(p, n, got, **kw)
        below = [mu for mu in grid if mu < got]
        assert not below or not force_closure(p, n, below[-1], **kw)


@settings(deadline=None, max_examples=15, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(grasps(k_max=3), st.integers(0, 2**32 - 1))
def test_exact_cones_never_need_more_force_than_polyhedral(g, seed):
    p, n, mu, soft, c = g
    assume(force_closure(p, n, mu, soft_fingers=soft, num_cone_edges=8))
    rng = np.random.default_rng(seed)
    w = np.concatenate((rng.normal(size=3), rng.normal(scale=0.02, size=3)))
    exact = min_max_contact_force(p, n, mu, w, soft_fingers=soft, center=c)
    poly = min_max_contact_force(p, n, mu, w, soft_fingers=soft, center=c, exact_cones=False)
    assert exact.feasible and poly.feasible
    assert exact.max_force <= poly.max_force * (1 + 1e-6)
