import numpy as np
import pytest
import trimesh

from dataset_gen.analytic.collision import CollisionChecker
from dataset_gen.analytic.contacts import ContactConfig
from dataset_gen.config import ConfigError, from_dict
from dataset_gen.grasps import GraspError
from dataset_gen.objects import GraspableObject
from dataset_gen.sample.antipodal import (
    SamplerConfig,
    approach_directions,
    cone_axes,
    pair_distance,
    sample_antipodal_grasps,
)


@pytest.fixture(scope="module")
def sphere_object():
    """A 3 cm icosphere (320 faces; built directly, skipping the stable-pose search)."""
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    return GraspableObject(id="sphere", mesh=mesh, mass=0.1, center_mass=np.asarray(mesh.center_mass),
                           inertia=np.eye(3) * 1e-5, stable_poses=np.eye(4)[None], stable_probs=np.ones(1))


def _check_grasps(obj, gripper, batch, cfg):
    assert len(batch) > 0 and batch.valid.all()
    assert np.all((batch.width >= gripper.min_opening) & (batch.width <= gripper.max_opening))
    # contacts on the surface, on the closing line, centred
    _, dist, _ = trimesh.proximity.closest_point(obj.mesh, batch.contacts.reshape(-1, 3))
    assert dist.max() < 1e-9
    assert np.allclose(batch.contacts.mean(axis=1), batch.centers, atol=1e-12)
    chord = batch.contacts[:, 1] - batch.contacts[:, 0]
    assert np.allclose(np.cross(chord, batch.axes), 0.0, atol=1e-12)
    assert np.allclose(np.linalg.norm(chord, axis=1), batch.width, atol=1e-12)
    # both contact normals inside the friction cone of the closing axis (forces push along -n)
    cos_max = np.cos(np.arctan(cfg.friction))
    assert np.all(-np.sum(batch.normals[:, 0] * batch.axes, axis=1) >= cos_max - 1e-9)
    assert np.all(np.sum(batch.normals[:, 1] * batch.axes, axis=1) >= cos_max - 1e-9)
    # approach perpendicular to the axis, collision-free along the approach
    assert np.allclose(np.sum(batch.axes * batch.approaches, axis=1), 0.0, atol=1e-12)
    assert not CollisionChecker(obj, gripper, cfg.collision)(batch.T_obj_grasp).any()


def test_sampler_grasps_satisfy_all_constraints(urdf_object, gripper):
    cfg = SamplerConfig(num_grasps=40, min_contact_spacing=0.004)
    batch = sample_antipodal_grasps(urdf_object, gripper, cfg, np.random.default_rng(5))
    assert len(batch) == 40
    _check_grasps(urdf_object, gripper, batch, cfg)
    # contact pairs spread over the object: pairwise spacing respected
    for i in range(len(batch)):
        others = np.delete(batch.contacts, i, axis=0)
        assert pair_distance(batch.contacts[i], others).min() >= cfg.min_contact_spacing


def test_sampler_is_deterministic_per_seed(box_object, gripper):
    cfg = SamplerConfig(num_grasps=15)
    a = sample_antipodal_grasps(box_object, gripper, cfg, np.random.default_rng(11))
    b = sample_antipodal_grasps(box_object, gripper, cfg, np.random.default_rng(11))
    c = sample_antipodal_grasps(box_object, gripper, cfg, np.random.default_rng(12))
    for k, v in a.to_arrays().items():
        assert np.array_equal(v, b.to_arrays()[k], equal_nan=True)
    assert not np.allclose(a.T_obj_grasp[: len(c)], c.T_obj_grasp[: len(a)])
    _check_grasps(box_object, gripper, a, cfg)


def test_box_grasps_close_on_opposite_faces(box_object, gripper):
    cfg = SamplerConfig(num_grasps=20, friction=0.3)
    batch = sample_antipodal_grasps(box_object, gripper, cfg, np.random.default_rng(0))
    # on a box every antipodal pair within the friction cone lies on two parallel faces: the normals are exactly
    # opposite and the face separation (width projected on the normal) is a box size that fits the 8 cm
    # gripper, 3 or 5 cm
    assert np.allclose(batch.normals[:, 0], -batch.normals[:, 1])
    gap = batch.width * np.abs(np.sum(batch.axes * batch.normals[:, 1], axis=1))
    assert np.all(np.isclose(gap, 0.03) | np.isclose(gap, 0.05)) and np.isclose(gap, 0.05).any()


def test_com_aligned_axes_pass_through_the_sphere_centre(sphere_object, gripper):
    com = sphere_object.center_mass
    cfg = SamplerConfig(num_grasps=20, strategy="com_aligned")
    batch = sample_antipodal_grasps(sphere_object, gripper, cfg, np.random.default_rng(2))
    _check_grasps(sphere_object, gripper, batch, cfg)
    miss = np.linalg.norm(np.cross(batch.axes, com - batch.centers), axis=1)  # centre-of-mass to axis line
    assert miss.max() < 1e-9
    plain = sample_antipodal_grasps(sphere_object, gripper, SamplerConfig(num_grasps=20), np.random.default_rng(2))
    assert np.linalg.norm(np.cross(plain.axes, com - plain.centers), axis=1).mean() > 1e-3


def test_com_aligned_prefers_torque_free_contacts(box_object, gripper):
    def lever(batch):
        # distance from the centre of mass to the contact normal lines, mean over both contacts
        rel = box_object.center_mass - batch.contacts
        return np.linalg.norm(np.cross(rel, batch.normals), axis=2).mean()

    rng = np.random.default_rng(4)
    com = sample_antipodal_grasps(box_object, gripper, SamplerConfig(num_grasps=20, strategy="com_aligned"), rng)
    plain = sample_antipodal_grasps(box_object, gripper, SamplerConfig(num_grasps=20), np.random.default_rng(4))
    assert lever(com) < 0.5 * lever(plain)


def test_table_aware_filter(box_object, gripper):
    T_table_obj = box_object.stable_poses[0]
    cfg = SamplerConfig(num_grasps=30)
    free = sample_antipodal_grasps(box_object, gripper, cfg, np.random.default_rng(1))
    table = sample_antipodal_grasps(box_object, gripper, cfg, np.random.default_rng(1), T_table_obj=T_table_obj)
    checker = CollisionChecker(box_object, gripper, cfg.collision)
    assert checker.table_collisions(free.T_obj_grasp, T_table_obj).any()  # the filter matters
    assert not checker.table_collisions(table.T_obj_grasp, T_table_obj).any()
    _check_grasps(box_object, gripper, table, cfg)


def test_max_attempts_bounds_the_work(box_object, gripper):
    cfg = SamplerConfig(num_grasps=1000, max_attempts=64, batch_size=32)
    batch = sample_antipodal_grasps(box_object, gripper, cfg, np.random.default_rng(0))
    assert 0 < len(batch) < 64


def test_helpers():
    rng = np.random.default_rng(0)
    inward = np.tile([0.0, 0.0, 1.0], (2000, 1))
    v = cone_axes(inward, 0.5, rng)
    cos = v[:, 2]
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0) and cos.min() >= np.cos(np.arctan(0.5)) - 1e-12
    # uniform by solid angle: cos(theta) uniform on [cos(alpha), 1]
    assert np.mean(cos) == pytest.approx((1 + np.cos(np.arctan(0.5))) / 2, abs=0.005)
    z = approach_directions(np.array([[1.0, 0.0, 0.0]]), 4, np.array([0.0]))[0]
    assert np.allclose(z @ [1.0, 0.0, 0.0], 0.0)
    assert np.allclose(z @ z.T, [[1, 0, -1, 0], [0, 1, 0, -1], [-1, 0, 1, 0], [0, -1, 0, 1]], atol=1e-12)
    a = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    assert pair_distance(a, a[None, ::-1])[0] == 0.0  # jaw order does not matter


def test_config_errors(box_object, gripper):
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(SamplerConfig, {"num_grasp": 3})
    with pytest.raises(ConfigError, match="strategy"):
        from_dict(SamplerConfig, {"strategy": "random"})
    assert from_dict(SamplerConfig, {"collision": {"approach_distance": 0.02}}).collision.approach_distance == 0.02
    with pytest.raises(ValueError, match="num_grasps"):
        SamplerConfig(num_grasps=0)
    with pytest.raises(GraspError, match="rng"):
        sample_antipodal_grasps(box_object, gripper, SamplerConfig(), rng=None)


def test_several_approaches_per_pair_and_pad_rays(box_object, gripper):
    cfg = SamplerConfig(num_grasps=10, approaches_per_pair=2)
    batch = sample_antipodal_grasps(box_object, gripper, cfg, np.random.default_rng(3))
    assert len(batch) == 10
    assert np.array_equal(batch.contacts[0::2], batch.contacts[1::2])  # two approaches share each pair
    assert np.all(np.sum(batch.approaches[0::2] * batch.approaches[1::2], axis=1) < 1 - 1e-6)
    _check_grasps(box_object, gripper, batch, cfg)
    pads = SamplerConfig(num_grasps=10, contacts=ContactConfig(pad_grid=3))
    batch = sample_antipodal_grasps(box_object, gripper, pads, np.random.default_rng(3))
    assert len(batch) > 0 and batch.valid.all()
    _, dist, _ = trimesh.proximity.closest_point(box_object.mesh, batch.contacts.reshape(-1, 3))
    assert dist.max() < 1e-9
    assert np.allclose(batch.normals[:, 0], -batch.normals[:, 1])
