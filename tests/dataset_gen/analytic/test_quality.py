"""Analytic grasp metrics: known answers, invariances, LP vs hull agreement, grasp forces, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dataset_gen.analytic import hull as hl
from dataset_gen.analytic import quality as q
from dataset_gen.analytic import wrench as wr
from dataset_gen.analytic.quality import (
    ContactModel,
    ContactType,
    GraspQualityError,
    contact_wrenches,
    epsilon,
    epsilon_batch,
    force_closure,
    force_closure_batch,
    friction_cone_edges,
    gravity_wrench,
    min_friction_for_closure,
    min_friction_for_closure_batch,
    min_max_contact_force,
    volume,
    volume_batch,
)

R = 0.05  # sphere radius, m
TORSION_R = 0.005


# ------------------------------------------------------------------------------------------------ helpers


def rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random proper rotation."""
    a, r = np.linalg.qr(rng.normal(size=(3, 3)))
    a = a * np.sign(np.diag(r))
    return a if np.linalg.det(a) > 0 else -a


def antipodal_pair(radius: float = R) -> tuple[np.ndarray, np.ndarray]:
    p = np.array([[-radius, 0.0, 0.0], [radius, 0.0, 0.0]])
    return p, p / radius


def equator(angles_deg, radius: float = R) -> tuple[np.ndarray, np.ndarray]:
    a = np.deg2rad(np.asarray(angles_deg, dtype=float))
    n = np.stack((np.cos(a), np.sin(a), np.zeros_like(a)), axis=1)
    return radius * n, n


def cube12(h: float = 0.03, rho: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """12 frictionless contacts on a cube whose wrenches (torque_scale 1/rho) are +-(e_a, +-e_b).

    Face x = -h at z = +-rho pushes +x with torque +-y (times rho), faces y at x = +-rho give torques
    +-z, faces z at y = +-rho give torques +-x: 6 mutually orthogonal wrenches of norm sqrt(2) and their
    negatives (from the opposite faces).
    """
    pts, nrm = [], []
    for axis, lever in ((0, 2), (1, 0), (2, 1)):
        for side in (-1.0, 1.0):
            for off in (-1.0, 1.0):
                p = np.zeros(3)
                p[axis], p[lever] = side * h, off * rho
                n = np.zeros(3)
                n[axis] = side
                pts.append(p)
                nrm.append(n)
    return np.array(pts), np.array(nrm)


def frictionless_seven(h: float = 0.03, rho: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Six cube12 contacts pushing +x, +y, +z (wrenches orthogonal) plus one pushing -(1,1,1) through O."""
    p, n = cube12(h, rho)
    keep = np.flatnonzero(np.sum(n, axis=1) < 0)  # outward normal -axis: force along +axis
    corner = np.ones(3) / math.sqrt(3.0)
    return np.vstack((p[keep], h * math.sqrt(3.0) * corner)), np.vstack((n[keep], corner))


def random_grasps(rng: np.random.Generator, size: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Half near-antipodal (k = 2) or contacts on a noisy sphere; a mix of closure and not."""
    n = rng.normal(size=(size, k, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    p = 0.04 * n + rng.normal(scale=0.01, size=(size, k, 3))
    if k == 2:
        half = size // 2
        u = rng.normal(size=(half, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        axis = np.stack((-u, u), axis=1)
        tilted = axis + rng.normal(scale=0.35, size=(half, 2, 3))
        n[:half] = tilted / np.linalg.norm(tilted, axis=-1, keepdims=True)
        p[:half] = axis * rng.uniform(0.01, 0.04, (half, 1, 1)) + rng.normal(scale=0.005, size=(half, 1, 3))
    return p, n


def closure_grasps(rng: np.random.Generator, size: int, k: int, soft: bool, mu: float = 0.6):
    """Random grasps in force closure with 4-edge cones, hence with 8, 16, ... edges (rejection sampling)."""
    out_p, out_n = [], []
    while len(out_p) < size:
        p, n = random_grasps(rng, 4 * size, k)
        ok = epsilon_batch(p, n, ContactModel(mu, soft_fingers=soft, torque_scale=20.0, num_cone_edges=4)) > 0
        out_p.extend(p[ok])
        out_n.extend(n[ok])
    return np.array(out_p[:size]), np.array(out_n[:size])


# ------------------------------------------------------------------------------------- wrench generators


def test_friction_cone_edges_geometry():
    n = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.6, 0.0, 0.8]])
    e = friction_cone_edges(n, 0.4, 6)
    assert e.shape == (3, 6, 3)
    np.testing.assert_allclose(np.einsum("kmi,ki->km", e, -n), 1.0, atol=1e-12)  # unit normal component
    tangent = e + n[:, None, :]
    np.testing.assert_allclose(np.linalg.norm(tangent, axis=-1), 0.4, atol=1e-12)  # on the Coulomb cone
    cos = np.einsum("kmi,kmi->km", tangent, np.roll(tangent, -1, axis=1)) / 0.16
    np.testing.assert_allclose(cos, math.cos(2 * math.pi / 6), atol=1e-12)  # evenly spaced


def test_friction_cone_reference_fixes_edge_zero():
    n = np.array([[0.0, 0.0, 1.0]])
    e = friction_cone_edges(n, 0.5, 8, reference=[[1.0, 1.0, 3.0]])
    np.testing.assert_allclose(e[0, 0], [0.5 / math.sqrt(2), 0.5 / math.sqrt(2), -1.0], atol=1e-12)


def test_contact_wrenches_soft_set_and_torques():
    rng = np.random.default_rng(0)
    p = rng.normal(scale=0.03, size=(3, 3))
    n = rng.normal(size=(3, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    c = np.array([0.01, -0.02, 0.005])
    mu, ts, m = 0.7, 12.0, 8
    w = contact_wrenches(p, n, mu, soft_fingers=True, num_cone_edges=m, center=c, torque_scale=ts)
    assert w.shape == (3, m + 2, 6)
    f, tau = w[..., :3], w[..., 3:]
    np.testing.assert_allclose(np.einsum("kwi,ki->kw", f, -n), 1.0, atol=1e-12)
    gamma = 2.0 / 3.0 * mu * TORSION_R
    torsion = tau / ts - np.cross((p - c)[:, None, :], f)
    np.testing.assert_allclose(torsion[:, :m], 0.0, atol=1e-15)
    np.testing.assert_allclose(torsion[:, m], gamma * -n, atol=1e-15)
    np.testing.assert_allclose(torsion[:, m + 1], -gamma * -n, atol=1e-15)
    np.testing.assert_allclose(f[:, m], -n, atol=1e-15)
    hard = contact_wrenches(p, n, mu, num_cone_edges=m, center=c, torque_scale=ts)
    np.testing.assert_allclose(hard, w[:, :m], atol=1e-15)  # soft set = hard set + 2 torsion points


@pytest.mark.parametrize(
    ("friction", "soft", "model", "count"),
    [
        (0.0, False, ContactType.FRICTIONLESS, 1),
        (0.0, True, ContactType.FRICTIONLESS, 1),
        (0.3, False, ContactType.HARD_FINGER, 8),
        (0.3, True, ContactType.SOFT_FINGER, 10),
    ],
)
def test_contact_model_dispatch(friction, soft, model, count):
    assert ContactType.from_flags(friction, soft) is model
    assert model.generators_per_contact(8) == count
    p, n = antipodal_pair()
    assert contact_wrenches(p, n, friction, soft_fingers=soft).shape == (2, count, 6)
    assert contact_wrenches(p, n, 0.3, model=model).shape == (2, count, 6)


def test_cone_frames_rotate_with_the_grasp():
    rng = np.random.default_rng(1)
    p, n = random_grasps(rng, 1, 3)
    c = np.array([0.002, 0.001, -0.003])
    rot = rotation(rng)
    w = contact_wrenches(p[0], n[0], 0.5, center=c)
    wr_ = contact_wrenches(p[0] @ rot.T + 0.3, n[0] @ rot.T, 0.5, center=c @ rot.T + 0.3)
    np.testing.assert_allclose(wr_[..., :3], w[..., :3] @ rot.T, atol=1e-12)
    np.testing.assert_allclose(wr_[..., 3:], w[..., 3:] @ rot.T, atol=1e-12)


# ---------------------------------------------------------------------------------- known answers


def test_two_antipodal_hard_fingers_not_in_closure():
    p, n = antipodal_pair()
    assert force_closure(p, n, 0.8) is False
    assert epsilon(p, n, 0.8) == 0.0
    assert epsilon(p, n, 0.8, norm="Linf") == 0.0


def test_two_antipodal_soft_fingers_in_closure():
    p, n = antipodal_pair()
    assert force_closure(p, n, 0.5, soft_fingers=True) is True
    eps = epsilon(p, n, 0.5, soft_fingers=True, torque_scale=1 / R)
    assert eps > 0.0
    # The torsion bounds the pure torque about the contact line: h(e_tau_x) = gamma / R.
    assert eps <= 2.0 / 3.0 * 0.5 * TORSION_R / R * (1 + 1e-12)
    assert epsilon(p, n, 0.0, soft_fingers=True) == 0.0  # frictionless: no torsion either


def test_symmetric_soft_pair_torsional_epsilon_scales_with_two_thirds_mu_r():
    p, n = antipodal_pair()
    ratios = []
    for mu in (0.3, 0.5, 0.8):
        for r in (0.0025, 0.005):
            gamma = 2.0 / 3.0 * mu * r  # DESIGN.md: torsion of a uniformly pressed disc, a length
            assert wr.torsion_coefficient(mu, r) == pytest.approx(gamma, rel=1e-15)
            eps = epsilon(p, n, mu, soft_fingers=True, torque_scale=1 / R, torsion_radius=r)
            # The weakest direction is the pure torque about the jaw axis, whose support is gamma / R.
            assert 0.99 * gamma / R < eps <= gamma / R * (1 + 1e-12)
            ratios.append((r, eps / gamma))
    for r in (0.0025, 0.005):  # at a fixed r / R epsilon is exactly proportional to mu
        same = [v for rr, v in ratios if rr == r]
        np.testing.assert_allclose(same, same[0], rtol=1e-9)


def test_soft_pair_at_90_degrees_needs_friction_above_one():
    p = np.array([[-R, 0.0, 0.0], [0.0, R, 0.0]])
    n = p / R  # the contact line is 45 degrees off both normals: closure needs mu > tan 45 = 1
    assert force_closure(p, n, 0.3, soft_fingers=True) is False
    assert epsilon(p, n, 0.3, soft_fingers=True) == 0.0
    assert force_closure(p, n, 0.9, soft_fingers=True) is False
    assert force_closure(p, n, 1.2, soft_fingers=True) is True
    assert epsilon(p, n, 1.2, soft_fingers=True) > 0.0
    assert min_friction_for_closure(p, n, soft_fingers=True, grid=(0.5, 0.9, 1.1, 1.5)) == pytest.approx(1.1)


def test_three_hard_fingers_on_equator_in_closure():
    p, n = equator([0, 120, 240])
    assert force_closure(p, n, 0.3) is True
    assert epsilon(p, n, 0.3) > 0.0
    assert force_closure(p, n, 0.0) is False  # 3 frictionless contacts < 7
    assert epsilon(p, n, 0.0) == 0.0
    assert min_friction_for_closure(p, n) == pytest.approx(0.1)


def test_hard_fingers_all_on_one_side_not_in_closure_but_have_volume():
    p, n = equator([0, 40, 80])
    assert force_closure(p, n, 0.5) is False
    assert epsilon(p, n, 0.5) == 0.0
    assert volume(p, n, 0.5) > 0.0  # full-dimensional hull that misses the origin


def test_frictionless_fewer_than_seven_or_planar_not_in_closure():
    p, n = frictionless_seven()
    for drop in range(7):
        keep = np.delete(np.arange(7), drop)
        assert force_closure(p[keep], n[keep], 0.0) is False
        assert epsilon(p[keep], n[keep], 0.0) == 0.0
    planar_p, planar_n = equator(np.arange(0, 360, 30))  # 12 contacts in the plane z = 0
    planar_p[:, :2] += 0.01 * np.cos(np.arange(12))[:, None]
    assert force_closure(planar_p, planar_n, 0.0) is False
    assert epsilon(planar_p, planar_n, 0.0) == 0.0
    assert volume(planar_p, planar_n, 0.0) == 0.0


def test_frictionless_seven_contact_closure():
    p, n = frictionless_seven()
    assert force_closure(p, n, 0.0) is True
    assert epsilon(p, n, 0.0, torque_scale=100.0) > 0.0


def test_frictionless_cube_closed_form():
    """The 12 wrenches are +-v_a with v_a orthogonal, |v_a| = sqrt 2: the GWH is a cross-polytope and the
    GWS a cube in that basis, so eps_L1 = sqrt(2 / 6), eps_Linf = sqrt 2, vol_L1 = 2^6 sqrt(2)^6 / 6!,
    vol_Linf = (2 sqrt 2)^6."""
    rho = 0.01
    p, n = cube12(rho=rho)
    kw = {"torque_scale": 1.0 / rho}
    assert force_closure(p, n, 0.0, **kw)
    assert epsilon(p, n, 0.0, **kw) == pytest.approx(1.0 / math.sqrt(3.0), rel=1e-9)
    assert epsilon(p, n, 0.0, norm="Linf", **kw) == pytest.approx(math.sqrt(2.0), rel=1e-9)
    assert volume(p, n, 0.0, **kw) == pytest.approx(64 * 8 / 720, rel=1e-9)
    assert volume(p, n, 0.0, norm="Linf", **kw) == pytest.approx(512.0, rel=1e-9)
    # torque_scale = 1/rho is what makes the torque part comparable: doubling the size halves it.
    p2, n2 = cube12(h=0.06, rho=2 * rho)
    assert epsilon(p2, n2, 0.0, torque_scale=0.5 / rho) == pytest.approx(1.0 / math.sqrt(3.0), rel=1e-9)


def test_single_contact_and_coincident_contacts_are_degenerate_not_errors():
    p, n = antipodal_pair()
    assert epsilon(p[:1], n[:1], 0.5, soft_fingers=True) == 0.0
    assert force_closure(p[:1], n[:1], 0.5) is False
    same = np.repeat(p[:1], 3, axis=0)
    assert epsilon(same, np.repeat(n[:1], 3, axis=0), 0.5) == 0.0
    assert volume(same, np.repeat(n[:1], 3, axis=0), 0.5) == 0.0


def test_torque_scale_zero_means_no_torques():
    p, n = equator([0, 120, 240])
    assert epsilon(p, n, 0.5, torque_scale=0.0) == 0.0
    assert force_closure(p, n, 0.5, torque_scale=0.0) is False


def test_symmetric_input_falls_back_to_robust_qhull(monkeypatch):
    p, n = cube12()
    kw = {"soft_fingers": True, "torque_scale": 20.0}
    fast = [epsilon(p, n, 0.3, **kw), volume(p, n, 0.3, **kw)]
    monkeypatch.setattr(hl, "QHULL_OPTIONS", ("Qt Qx",))
    robust = [epsilon(p, n, 0.3, **kw), volume(p, n, 0.3, **kw)]
    np.testing.assert_allclose(fast, robust, rtol=1e-12)
    monkeypatch.setattr(hl, "_RAW_QHULL", None)  # public ConvexHull path gives the same facets
    assert epsilon(p, n, 0.3, **kw) == pytest.approx(robust[0], rel=1e-12)


# ----------------------------------------------------------------------------------------- invariances


@pytest.mark.parametrize(("k", "soft"), [(2, True), (3, False), (3, True), (4, False)])
def test_rigid_motion_invariance(k, soft):
    rng = np.random.default_rng(10 + k)
    p, n = closure_grasps(rng, 4, k, soft)
    for pi, ni in zip(p, n):
        c = rng.normal(scale=0.004, size=3)
        rot, shift = rotation(rng), rng.normal(scale=0.2, size=3)
        kw = {"soft_fingers": soft, "torque_scale": 20.0}
        moved = (pi @ rot.T + shift, ni @ rot.T)
        for fn, norm in ((epsilon, "L1"), (volume, "L1"), (epsilon, "Linf")):
            if norm == "Linf" and k > 2:
                kw_n = {**kw, "num_cone_edges": 4}
            else:
                kw_n = kw
            a = fn(pi, ni, 0.6, norm=norm, center=c, **kw_n)
            b = fn(*moved, 0.6, norm=norm, center=c @ rot.T + shift, **kw_n)
            assert a > 0.0
            assert b == pytest.approx(a, rel=1e-9)


def test_collinear_grasp_invariance():
    """Contacts, normals and centre on one line: the cone azimuth falls back to one shared frame."""
    rng = np.random.default_rng(3)
    p, n = antipodal_pair()
    base = epsilon(p, n, 0.4, soft_fingers=True, torque_scale=20.0)
    for _ in range(5):
        rot = rotation(rng)
        assert epsilon(p @ rot.T, n @ rot.T, 0.4, soft_fingers=True, torque_scale=20.0) == pytest.approx(
            base, rel=1e-9)


def test_scaling_object_with_torque_scale_one_over_size():
    rng = np.random.default_rng(4)
    p, n = closure_grasps(rng, 3, 3, soft=False)
    for pi, ni in zip(p, n):
        a = epsilon(pi, ni, 0.5, torque_scale=1 / 0.04)
        b = epsilon(3.0 * pi, ni, 0.5, torque_scale=1 / 0.12)
        assert b == pytest.approx(a, rel=1e-9)
    # Soft fingers: gamma = (2/3) mu r is a length, so the torsion radius scales with the object.
    ps, ns = closure_grasps(rng, 2, 2, soft=True)
    for pi, ni in zip(ps, ns):
        a = epsilon(pi, ni, 0.5, soft_fingers=True, torque_scale=25.0)
        b = epsilon(2 * pi, ni, 0.5, soft_fingers=True, torque_scale=12.5, torsion_radius=2 * TORSION_R)
        assert b == pytest.approx(a, rel=1e-9)


def test_linf_at_least_l1_soft_at_least_hard_monotone_in_friction():
    rng = np.random.default_rng(5)
    p, n = closure_grasps(rng, 6, 3, soft=False, mu=0.5)
    kw = {"torque_scale": 20.0, "num_cone_edges": 4}
    for pi, ni in zip(p, n):
        l1 = epsilon(pi, ni, 0.5, **kw)
        assert epsilon(pi, ni, 0.5, norm="Linf", **kw) >= l1
        assert epsilon(pi, ni, 0.5, soft_fingers=True, **kw) >= l1
        values = [epsilon(pi, ni, mu, **kw) for mu in (0.3, 0.5, 0.7, 1.0)]
        assert all(b >= a * (1 - 1e-12) for a, b in zip(values, values[1:]))
        assert volume(pi, ni, 0.5, norm="Linf", **kw) >= volume(pi, ni, 0.5, **kw)


def test_more_cone_edges_approach_from_below():
    """Doubling m keeps the old edges, so epsilon grows; the circumscribed m-gon (mu / cos(pi/m)) bounds the
    exact-cone limit from above, and the sandwich closes as m grows."""
    rng = np.random.default_rng(6)
    p, n = closure_grasps(rng, 4, 3, soft=False, mu=0.5)
    for pi, ni in zip(p, n):
        edges = (4, 8, 16, 32)
        inner = [epsilon(pi, ni, 0.5, num_cone_edges=m, torque_scale=20.0) for m in edges]
        outer = [epsilon(pi, ni, 0.5 / math.cos(math.pi / m), num_cone_edges=m, torque_scale=20.0)
                 for m in edges]
        assert all(b >= a * (1 - 1e-12) for a, b in zip(inner, inner[1:]))
        assert max(inner) <= min(outer) * (1 + 1e-12)
        gaps = np.subtract(outer, inner)
        assert np.all(np.diff(gaps) < 0) and gaps[-1] < 0.1 * gaps[0]


# ------------------------------------------------------------------------------ LP vs hull agreement


def test_lp_closure_agrees_with_hull_on_random_grasps():
    rng = np.random.default_rng(2024)
    total = closed = 0
    for k in (2, 3, 4):
        for soft in (False, True):
            size = 340
            p, n = random_grasps(rng, size, k)
            mu = rng.uniform(0.05, 1.0, size)
            mu[: size // 10] = 0.0  # some frictionless grasps in the same batch
            c = rng.normal(scale=0.005, size=(size, 3))
            model = ContactModel(soft_fingers=soft, torque_scale=20.0)
            eps = epsilon_batch(p, n, model, friction=mu, center=c)
            lp = force_closure_batch(p, n, model, friction=mu, center=c)
            np.testing.assert_array_equal(eps > 0.0, lp)
            total += size
            closed += int(lp.sum())
    assert total >= 2000
    assert 0.15 * total < closed < 0.85 * total  # both outcomes well represented


def test_prefilters_never_reject_a_closure_grasp(monkeypatch):
    rng = np.random.default_rng(8)
    p, n = random_grasps(rng, 600, 2)
    mu = rng.uniform(0.05, 1.0, 600)
    model = ContactModel(soft_fingers=True, torque_scale=20.0, torsion_radius=0.02)
    with_filters = epsilon_batch(p, n, model, friction=mu)
    assert 0 < np.count_nonzero(with_filters) < 600
    monkeypatch.setattr(q, "_PREFILTERS", dict.fromkeys(q._PREFILTERS, q._always))
    np.testing.assert_array_equal(epsilon_batch(p, n, model, friction=mu), with_filters)


def test_batch_matches_scalar_and_broadcasts():
    rng = np.random.default_rng(9)
    p, n = random_grasps(rng, 12, 3)
    mu = np.linspace(0.0, 1.0, 12)
    c = rng.normal(scale=0.005, size=(12, 3))
    ts = rng.uniform(5, 30, 12)
    kw = {"soft_fingers": True}
    model = ContactModel(**kw)
    eps = epsilon_batch(p, n, model, friction=mu, center=c, torque_scale=ts)
    vol = volume_batch(p, n, model, friction=mu, center=c, torque_scale=ts)
    fc = force_closure_batch(p, n, model, friction=mu, center=c, torque_scale=ts)
    for i in range(12):
        one = {"center": c[i], "torque_scale": ts[i], **kw}
        assert eps[i] == epsilon(p[i], n[i], mu[i], **one)
        assert vol[i] == volume(p[i], n[i], mu[i], **one)
        assert fc[i] == force_closure(p[i], n[i], mu[i], **one)
    by_hull = force_closure_batch(p, n, model, friction=mu, center=c, torque_scale=ts, method="hull")
    np.testing.assert_array_equal(by_hull, fc)
    assert epsilon_batch(p, n, ContactModel(0.5)).shape == (12,)
    assert epsilon_batch(np.zeros((0, 2, 3)), np.ones((0, 2, 3)), ContactModel(0.5)).shape == (0,)


# ------------------------------------------------------------------------------ minimum friction


def test_min_friction_known_cases_and_batch():
    p, n = antipodal_pair()
    assert min_friction_for_closure(p, n, soft_fingers=True) == pytest.approx(0.1)
    assert min_friction_for_closure(p, n, soft_fingers=True, grid=(0.0, 0.05)) == pytest.approx(0.05)
    assert min_friction_for_closure(p, n) == math.inf  # two hard fingers never close
    rng = np.random.default_rng(11)
    bp, bn = random_grasps(rng, 30, 2)
    grid = (0.1, 0.2, 0.3, 0.5, 0.8, 1.2)
    soft = ContactModel(soft_fingers=True, torque_scale=20.0)
    got = min_friction_for_closure_batch(bp, bn, soft, grid=grid)
    hull = min_friction_for_closure_batch(bp, bn, soft, grid=grid,
                                          method="hull")
    np.testing.assert_array_equal(got, hull)
    for i in range(30):
        closes = [force_closure(bp[i], bn[i], mu, soft_fingers=True, torque_scale=20.0) for mu in grid]
        assert closes == sorted(closes)  # monotone in mu, so bisection is valid
        expected = next((mu for mu, ok in zip(grid, closes) if ok), math.inf)
        assert got[i] == expected
    assert np.isfinite(got).any() and np.isinf(got).any()


# ------------------------------------------------------------------------- grasp-force optimisation


def _squeeze_box(width: float = 0.04):
    p = np.array([[-width / 2, 0.0, 0.0], [width / 2, 0.0, 0.0]])
    return p, np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])


@pytest.mark.parametrize("exact", [True, False])
def test_gfo_box_squeeze_closed_form(exact):
    mass, mu = 0.3, 0.4
    p, n = _squeeze_box()
    res = min_max_contact_force(p, n, mu, gravity_wrench(mass), exact_cones=exact)
    assert res.feasible
    assert res.max_force == pytest.approx(mass * 9.81 / (2 * mu), rel=1e-7)
    np.testing.assert_allclose(res.forces[:, 2], mass * 9.81 / 2, rtol=1e-6)  # each carries half the weight
    np.testing.assert_allclose(res.forces.sum(axis=0), [0, 0, mass * 9.81], atol=1e-8)


def test_gfo_polyhedral_cone_costs_cos_pi_over_m_between_edges():
    """Gravity half-way between two cone edges: the inscribed 8-gon reaches only mu cos(pi/8) there."""
    mass, mu, phi = 0.3, 0.4, math.pi / 8
    p, n = _squeeze_box()
    w = gravity_wrench(mass, direction=(0.0, -math.sin(phi), -math.cos(phi)))
    exact = min_max_contact_force(p, n, mu, w)
    poly = min_max_contact_force(p, n, mu, w, exact_cones=False)
    assert exact.max_force == pytest.approx(mass * 9.81 / (2 * mu), rel=1e-7)
    assert poly.max_force == pytest.approx(mass * 9.81 / (2 * mu * math.cos(math.pi / 8)), rel=1e-7)


def test_gfo_torque_about_the_jaw_axis():
    p, n = _squeeze_box()
    w = np.array([0.0, 0.0, 0.0, 0.1, 0.0, 0.0])  # 0.1 N m about the contact line
    for exact in (True, False):
        hard = min_max_contact_force(p, n, 0.5, w, exact_cones=exact)
        assert not hard.feasible and hard.max_force == math.inf and np.isnan(hard.forces).all()
        soft = min_max_contact_force(p, n, 0.5, w, exact_cones=exact, soft_fingers=True)
        gamma = 2.0 / 3.0 * 0.5 * TORSION_R
        assert soft.feasible
        assert soft.max_force == pytest.approx(0.1 / (2 * gamma), rel=1e-7)  # both torsions at their limit
        assert soft.torsion @ np.array([1.0, -1.0]) == pytest.approx(-0.1, rel=1e-7)


def test_gfo_frictionless_and_zero_wrench():
    p, n = cube12()
    res = min_max_contact_force(p, n, 0.0, gravity_wrench(1.0))
    assert res.feasible and res.max_force == pytest.approx(9.81 / 2, rel=1e-9)
    zero = min_max_contact_force(p, n, 0.5, np.zeros(6))
    assert zero.feasible and zero.max_force == 0.0 and not zero.forces.any()


def _equilibrium_residual(p, n, forces, torsion, w, center):
    f = forces.sum(axis=0) + w[:3]
    tau = np.cross(p - center, forces).sum(axis=0) + (torsion[:, None] * -n).sum(axis=0) + w[3:]
    return np.linalg.norm(np.concatenate((f, tau)))


@pytest.mark.parametrize("soft", [False, True])
def test_gfo_exact_between_circumscribed_and_inscribed_cones(soft):
    rng = np.random.default_rng(12 + soft)
    k = 2 if soft else 3
    p, n = closure_grasps(rng, 8, k, soft=soft, mu=0.6)
    m = 8
    for pi, ni in zip(p, n):
        c = rng.normal(scale=0.003, size=3)
        w = np.concatenate((rng.normal(size=3), rng.normal(scale=0.02, size=3)))
        kw = {"soft_fingers": soft, "center": c, "num_cone_edges": m}
        exact = min_max_contact_force(pi, ni, 0.6, w, **kw)
        inner = min_max_contact_force(pi, ni, 0.6, w, exact_cones=False, **kw)
        outer = min_max_contact_force(pi, ni, 0.6 / math.cos(math.pi / m), w, exact_cones=False, **kw)
        assert exact.feasible and inner.feasible and outer.feasible
        assert outer.max_force * (1 - 1e-6) <= exact.max_force <= inner.max_force * (1 + 1e-6)
        scale = max(1.0, exact.max_force)
        assert _equilibrium_residual(pi, ni, exact.forces, exact.torsion, w, c) < 1e-6 * scale
        normal = np.einsum("ki,ki->k", exact.forces, -ni)
        tangential = np.linalg.norm(exact.forces + normal[:, None] * ni, axis=1)
        assert np.all(tangential <= 0.6 * normal * (1 + 1e-6) + 1e-9)
        assert np.max(normal) == pytest.approx(exact.max_force, rel=1e-9)


def test_gravity_wrench():
    np.testing.assert_allclose(gravity_wrench(2.0), [0, 0, -19.62, 0, 0, 0])
    w = gravity_wrench(1.0, direction=(0, 0, -2), g=10.0, point=(0.1, 0, 0), center=(0, 0, 0))
    np.testing.assert_allclose(w, [0, 0, -10, 0, 1.0, 0], atol=1e-12)


# ------------------------------------------------------------------------------------- bad input


def _good():
    p, n = equator([0, 120, 240])
    return {"points": p, "normals": n, "friction": 0.5}


@pytest.mark.parametrize(
    ("change", "name"),
    [
        ({"points": np.full((3, 3), np.nan)}, "points"),
        ({"normals": np.array([[1.0, 0, 0], [0, np.inf, 0], [0, 0, 1.0]])}, "normals"),
        ({"normals": np.array([[1.0, 0, 0], [0, 0, 0], [0, 0, 1.0]])}, "normals"),
        ({"normals": np.array([[2.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])}, "normals"),
        ({"normals": np.ones((2, 3)) / math.sqrt(3)}, "normals"),
        ({"points": np.zeros((3, 2))}, "points"),
        ({"points": np.zeros(3)}, "points"),
        ({"friction": -0.1}, "friction"),
        ({"friction": np.nan}, "friction"),
        ({"friction": [0.1, 0.2]}, "friction"),
        ({"torsion_radius": -0.001}, "torsion_radius"),
        ({"num_cone_edges": 2}, "num_cone_edges"),
        ({"num_cone_edges": 8.0}, "num_cone_edges"),
        ({"center": [0.0, 0.0]}, "center"),
        ({"torque_scale": -1.0}, "torque_scale"),
        ({"norm": "L2"}, "norm"),
    ],
)
def test_bad_input_raises_named_error(change, name):
    args = {**_good(), **change}
    fns = (epsilon,) if name == "norm" else (epsilon, force_closure, volume, contact_wrenches)
    for fn in fns:
        kwargs = dict(args)
        if fn is not epsilon and fn is not volume:
            kwargs.pop("norm", None)
        with pytest.raises(GraspQualityError, match=name):
            fn(kwargs.pop("points"), kwargs.pop("normals"), kwargs.pop("friction"), **kwargs)
    assert issubclass(GraspQualityError, ValueError)


def test_nearly_unit_normals_are_renormalised():
    p, n = equator([0, 120, 240])
    assert epsilon(p, n * (1 + 1e-5), 0.5) == pytest.approx(epsilon(p, n, 0.5), rel=1e-12)
    assert wr.NORMAL_LENGTH_TOL == 1e-3


def test_bad_batch_and_other_inputs():
    p, n = random_grasps(np.random.default_rng(0), 4, 2)
    with pytest.raises(GraspQualityError, match="friction"):
        epsilon_batch(p, n, ContactModel(), friction=np.ones(3))
    with pytest.raises(GraspQualityError, match="center"):
        epsilon_batch(p, n, ContactModel(), center=np.zeros((3, 3)))
    with pytest.raises(GraspQualityError, match="points"):
        epsilon_batch(p[0], n[0], ContactModel())
    with pytest.raises(GraspQualityError, match="method"):
        force_closure_batch(p, n, ContactModel(), method="qp")
    with pytest.raises(GraspQualityError, match="model"):
        epsilon_batch(p, n, 0.5)
    with pytest.raises(GraspQualityError, match="norm"):
        ContactModel(norm="L2")
    with pytest.raises(GraspQualityError, match="torsion_radius"):
        ContactModel(torsion_radius=-1.0)
    for grid in ((), [[0.1, 0.2]], (0.1, -0.2), (np.nan,)):
        with pytest.raises(GraspQualityError, match="grid"):
            min_friction_for_closure(p[0], n[0], grid=grid)
    with pytest.raises(GraspQualityError, match="external_wrench"):
        min_max_contact_force(p[0], n[0], 0.5, np.zeros(5))
    with pytest.raises(GraspQualityError, match="direction"):
        gravity_wrench(1.0, direction=(0, 0, 0))
    with pytest.raises(GraspQualityError, match="mass"):
        gravity_wrench(-1.0)


# ------------------------------------------------------------------------------- task metric (Li & Sastry)


def test_task_epsilon_of_known_ellipsoids():
    p, n = cube12()
    kw = {"torque_scale": 100.0}
    base = epsilon(p, n, 0.0, **kw)
    assert base == pytest.approx(1.0 / math.sqrt(3.0), rel=1e-9)
    assert epsilon(p, n, 0.0, task=np.eye(6), **kw) == pytest.approx(base, rel=1e-12)
    assert epsilon(p, n, 0.0, task=2.5 * np.eye(6), **kw) == pytest.approx(base / 2.5, rel=1e-9)  # a ball of radius 2.5
    # An ellipsoid k times longer in every torque axis is the same as a k times smaller torque scale.
    rng = np.random.default_rng(21)
    gp, gn = closure_grasps(rng, 4, 3, soft=True)
    for pi, ni in zip(gp, gn):
        for k in (0.5, 3.0):
            task = np.diag([1.0, 1.0, 1.0, k, k, k])
            got = epsilon(pi, ni, 0.5, soft_fingers=True, torque_scale=20.0, task=task)
            assert got == pytest.approx(epsilon(pi, ni, 0.5, soft_fingers=True, torque_scale=20.0 / k), rel=1e-9)
    batch = epsilon_batch(gp, gn, ContactModel(0.5, soft_fingers=True, torque_scale=20.0),
                          task=np.broadcast_to(np.diag([1.0, 1.0, 1.0, 3.0, 3.0, 3.0]), (4, 6, 6)))
    np.testing.assert_allclose(batch, epsilon_batch(gp, gn, ContactModel(0.5, soft_fingers=True,
                                                                         torque_scale=20.0 / 3.0)), rtol=1e-9)
    with pytest.raises(GraspQualityError, match="task"):
        epsilon(p, n, 0.0, task=np.zeros((6, 6)))
    with pytest.raises(GraspQualityError, match="task"):
        epsilon(p, n, 0.0, task=np.eye(5))
