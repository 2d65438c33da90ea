import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dataset_gen.analytic import quality
from dataset_gen.analytic.contacts import find_contacts
from dataset_gen.analytic.robust import RobustConfig, normal_draws, perturbed_poses, robust_epsilon, unit_draws
from dataset_gen.grasps import grasp_pose

ZERO = RobustConfig(trans_sigma=0, rot_sigma=0, obj_trans_sigma=0, obj_rot_sigma=0, friction_sigma=0, com_sigma=0)


def _box_grasps() -> np.ndarray:
    """Three grasps on the 3 x 5 x 10 cm box (two across 3 cm, one across 5 cm) and one beside it."""
    return np.stack([
        grasp_pose([0, 0, 0], [1, 0, 0], [0, 0, 1]),
        grasp_pose([0, 0.01, 0.03], [1, 0, 0], [0, 1, 0]),
        grasp_pose([0, 0, 0.02], [0, 1, 0], [1, 0, 0]),
        grasp_pose([0, 0.3, 0], [1, 0, 0], [0, 0, 1]),
    ])


def _scaled(k: float) -> RobustConfig:
    return RobustConfig(trans_sigma=0.0025 * k, rot_sigma=0.05 * k, obj_trans_sigma=0.0025 * k,
                        obj_rot_sigma=0.05 * k, friction_sigma=0.1 * k, com_sigma=0.0025 * k)


def test_zero_noise_is_the_nominal_epsilon(box_object, gripper):
    T = _box_grasps()
    res = robust_epsilon(box_object, T, gripper, ZERO, np.random.default_rng(0), friction=0.4)
    c = find_contacts(box_object, T, gripper)
    model = quality.ContactModel(0.4, soft_fingers=True, torque_scale=1 / box_object.rho)
    nominal = quality.epsilon_batch(c.points[:3], c.normals[:3], model, center=box_object.center_mass)
    assert np.all(nominal > 0)
    assert np.allclose(res.robust_epsilon[:3], nominal, rtol=1e-12, atol=0)
    assert res.p_force_closure[:3].tolist() == [1.0, 1.0, 1.0] and res.contact_rate[:3].tolist() == [1.0] * 3
    assert np.allclose(res.epsilon_std[:3], 0.0, atol=1e-15)
    # the grasp beside the box has no nominal contacts: NaN everywhere, never 0
    assert np.isnan([res.robust_epsilon[3], res.p_force_closure[3], res.contact_rate[3]]).all()


def test_mean_epsilon_decreases_as_noise_grows(box_object, gripper):
    T = _box_grasps()[:3]
    levels = [0.0, 0.5, 1.0, 2.0, 4.0]
    results = [robust_epsilon(box_object, T, gripper, _scaled(k), np.random.default_rng(3)) for k in levels]
    eps = np.array([r.robust_epsilon for r in results])  # (levels, grasps)
    assert np.all(np.diff(eps, axis=0) <= 1e-12)  # weakly decreasing for every grasp
    assert np.all(eps[-1] < 0.5 * eps[0])
    pfc = np.array([r.p_force_closure for r in results])
    assert np.all((pfc >= 0) & (pfc <= 1)) and pfc[-1].max() < 1.0
    assert np.all(results[-1].contact_rate < 1.0)  # at 1 cm / 0.2 rad noise some samples miss the box


def test_deterministic_and_rng_dependent(box_object, gripper):
    T = _box_grasps()[:2]
    a = robust_epsilon(box_object, T, gripper, _scaled(1), np.random.default_rng(7))
    b = robust_epsilon(box_object, T, gripper, _scaled(1), np.random.default_rng(7))
    c = robust_epsilon(box_object, T, gripper, _scaled(1), np.random.default_rng(8))
    assert np.array_equal(a.robust_epsilon, b.robust_epsilon)
    assert not np.array_equal(a.robust_epsilon, c.robust_epsilon)


def test_rotating_the_object_does_not_change_the_labels(box_object, gripper):
    M = np.eye(4)
    M[:3, :3] = Rotation.from_rotvec([0.7, -0.4, 1.9]).as_matrix()
    M[:3, 3] = [0.05, -0.02, 0.3]
    mesh = box_object.mesh.copy()
    mesh.apply_transform(M)
    moved = dataclasses.replace(box_object, mesh=mesh, center_mass=M[:3, :3] @ box_object.center_mass + M[:3, 3])
    T = _box_grasps()
    a = robust_epsilon(box_object, T, gripper, _scaled(1), np.random.default_rng(5))
    b = robust_epsilon(moved, M[None] @ T, gripper, _scaled(1), np.random.default_rng(5))
    assert moved.rho == pytest.approx(box_object.rho)
    assert np.allclose(a.robust_epsilon, b.robust_epsilon, rtol=1e-6, equal_nan=True)
    assert np.array_equal(a.p_force_closure, b.p_force_closure, equal_nan=True)


def test_perturbation_statistics():
    rng = np.random.default_rng(0)
    T = grasp_pose([0.1, 0.0, 0.0], [0, 1, 0], [0, 0, -1])[None]
    com = np.zeros(3)
    cfg = RobustConfig(num_samples=4000, trans_sigma=0.002, rot_sigma=0, obj_trans_sigma=0, obj_rot_sigma=0,
                       com_sigma=0.003)
    Ts, coms = perturbed_poses(T, com, cfg, rng)
    assert np.allclose(Ts[0, :, :3, :3], T[0, :3, :3])  # translation only
    offset = np.einsum("ji,sj->si", T[0, :3, :3], Ts[0, :, :3, 3] - T[0, :3, 3])  # gripper frame
    assert np.allclose(offset.std(axis=0), 0.002, rtol=0.05) and np.allclose(offset.mean(axis=0), 0, atol=2e-4)
    assert np.allclose(coms[0].std(axis=0), 0.003, rtol=0.05)
    # object rotation about the centre of mass keeps the gripper-to-COM distance
    cfg = RobustConfig(num_samples=50, trans_sigma=0, rot_sigma=0, obj_trans_sigma=0, obj_rot_sigma=0.2)
    Ts, _ = perturbed_poses(T, com, cfg, rng)
    assert np.allclose(np.linalg.norm(Ts[0, :, :3, 3] - com, axis=1), 0.1)
    R = Ts[0, :, :3, :3]
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-12) and np.allclose(np.linalg.det(R), 1)


def test_stratified_draws_are_a_latin_hypercube():
    u = unit_draws(np.random.default_rng(0), 50, 16, 3, True)
    assert u.shape == (50, 16, 3) and np.all((u > 0) & (u < 1))
    bins = np.sort(np.floor(u * 16).astype(int), axis=1)  # every bin of every (grasp, coordinate) used once
    assert np.array_equal(bins, np.broadcast_to(np.arange(16)[None, :, None], bins.shape))
    # the orders of two coordinates are independent (not the same permutation)
    assert not np.array_equal(np.argsort(u[:, :, 0], axis=1), np.argsort(u[:, :, 1], axis=1))
    # same seed, same draws; one sample: the plain draws (the physics noise trials keep their values)
    assert np.array_equal(unit_draws(np.random.default_rng(0), 50, 16, 3, True), u)
    assert np.array_equal(normal_draws(np.random.default_rng(4), 7, 1, 5, True),
                          np.random.default_rng(4).standard_normal((7, 1, 5)))
    assert np.array_equal(normal_draws(np.random.default_rng(4), 7, 3, 5, False),
                          np.random.default_rng(4).standard_normal((7, 3, 5)))


def test_stratified_means_vary_less_than_monte_carlo():
    # the sample mean of a monotone function of the noise: Latin hypercube variance << Monte Carlo's (~1/s^3 vs 1/s)
    s = 16
    mc = normal_draws(np.random.default_rng(1), 4000, s, 1, False)[..., 0]
    lhs = normal_draws(np.random.default_rng(1), 4000, s, 1, True)[..., 0]
    assert abs(lhs.std() - 1.0) < 0.02  # still standard normal draws
    f = lambda z: np.exp(0.25 * z)  # noqa: E731  (the gfo label's mass ratio)
    assert f(lhs).mean(axis=1).std() < 0.2 * f(mc).mean(axis=1).std()


def test_stratified_robust_epsilon_is_unbiased_and_steadier(box_object, gripper):
    T = np.repeat(_box_grasps()[:1], 40, axis=0)
    runs = {}
    for strat in (False, True):
        cfg = dataclasses.replace(_scaled(2.0), num_samples=16, stratified=strat)
        runs[strat] = robust_epsilon(box_object, T, gripper, cfg, np.random.default_rng(3), friction=0.4).robust_epsilon
    assert abs(runs[True].mean() - runs[False].mean()) < 3 * runs[False].std() / np.sqrt(40)
    assert runs[True].std() < runs[False].std()


def test_frictionless_samples_never_close(box_object, gripper):
    cfg = dataclasses.replace(ZERO, friction_mean=0.0)
    res = robust_epsilon(box_object, _box_grasps()[:1], gripper, cfg, np.random.default_rng(0))
    assert res.robust_epsilon[0] == 0.0 and res.p_force_closure[0] == 0.0


def test_config_errors():
    with pytest.raises(ValueError, match="num_samples"):
        RobustConfig(num_samples=0)
    with pytest.raises(ValueError, match="trans_sigma"):
        RobustConfig(trans_sigma=-1.0)
