import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dataset_gen.analytic import quality
from dataset_gen.analytic.gfo import GfoConfig
from dataset_gen.analytic.labels import LABEL_KEYS, AnalyticLabelConfig, analytic_labels
from dataset_gen.analytic.robust import RobustConfig
from dataset_gen.config import ConfigError, from_dict
from dataset_gen.grasps import grasp_pose
from dataset_gen.sample.antipodal import SamplerConfig, sample_antipodal_grasps

FAST = RobustConfig(num_samples=8)


def _grasps() -> np.ndarray:
    return np.stack([
        grasp_pose([0, 0, 0], [1, 0, 0], [0, 0, 1]),  # centred across 3 cm: antipodal
        grasp_pose([0, 0.01, 0.03], [1, 0, 0], [0, 1, 0]),  # off-centre across 3 cm
        grasp_pose([0.005, 0, 0.02], [0.25, 1, 0], [0, 0, 1]),  # across 5 cm, axis tilted 14 deg
        grasp_pose([0, 0.3, 0], [1, 0, 0], [0, 0, 1]),  # beside the box: no contacts
    ])


def test_keys_dtypes_and_nan_for_failed_grasps(box_object, gripper):
    labels = analytic_labels(box_object, _grasps(), gripper, AnalyticLabelConfig(robust=FAST),
                             np.random.default_rng(0))
    assert list(labels) == list(LABEL_KEYS)
    # Approaching along z, the palm of grasps 0 and 2 hits the 10 cm long box: their load labels are NaN.
    assert labels["analytic/approach_collision"].tolist() == [1, 0, 1, 0]
    loads = ("gfo_margin", "gfo_p_hold", "gfo_nominal", "com_line_dist", "task_epsilon")
    for key, value in labels.items():
        assert value.dtype == np.float32 and value.shape == (4,), key
        if key == "analytic/approach_collision":  # a flag of the pose, defined without contacts
            continue
        assert np.isnan(value[3]), key  # a failed contact is NaN, never 0
        if key.split("/")[1] in loads:
            assert np.isfinite(value[1]) and np.isnan(value[[0, 2]]).all(), key
        else:
            assert np.isfinite(value[:3]).all(), key


def test_values_on_a_box(box_object, gripper):
    T = _grasps()
    cfg = AnalyticLabelConfig(robust=FAST, collision=None, gfo=GfoConfig(noise=FAST))
    labels = analytic_labels(box_object, T, gripper, cfg, np.random.default_rng(0))
    # centred antipodal grasp: L1 epsilon as quality computes it about the COM with torque scale 1/rho
    p = np.array([[-0.015, 0, 0], [0.015, 0, 0]])
    n = np.array([[-1.0, 0, 0], [1.0, 0, 0]])
    expected = quality.epsilon(p, n, 0.5, soft_fingers=True, center=box_object.center_mass,
                               torque_scale=1 / box_object.rho)
    assert labels["analytic/epsilon"][0] == pytest.approx(expected, rel=1e-6)
    eps, linf = labels["analytic/epsilon"][:3], labels["analytic/epsilon_linf"][:3]
    assert np.all(linf >= eps - 1e-9) and np.all(eps > 0)
    assert labels["analytic/force_closure"][:3].tolist() == [1.0, 1.0, 1.0]
    # antipodal pairs close with any friction (soft fingers): the smallest grid value; the 14-degree tilt
    # needs mu >= tan(14 deg) = 0.25 (0.27 for the inscribed 8-edge cone): 0.3 on the grid
    assert labels["analytic/min_friction"][:3] == pytest.approx([0.1, 0.1, 0.3])
    assert np.all(labels["analytic/volume"][:3] > 0)
    assert np.all(labels["analytic/robust_epsilon"][:3] <= eps * 1.05)
    assert np.all((labels["analytic/p_force_closure"][:3] >= 0) & (labels["analytic/p_force_closure"][:3] <= 1))
    # The centred grasp's contact line passes through the COM; the 3 cm off-centre one is 3.2 cm from it.
    assert labels["analytic/com_line_dist"][:2] == pytest.approx([0.0, np.hypot(0.01, 0.03)], abs=1e-6)
    assert np.all(labels["analytic/gfo_margin"][:3] > 0) and np.all(labels["analytic/task_epsilon"][:3] > 0)
    assert np.all(labels["analytic/gfo_nominal"][:3] <= GfoConfig().cap)


def test_labels_invariant_under_a_rigid_motion(box_object, gripper):
    M = np.eye(4)
    M[:3, :3] = Rotation.from_rotvec([-0.5, 1.2, 0.3]).as_matrix()
    M[:3, 3] = [0.1, 0.2, -0.05]
    mesh = box_object.mesh.copy()
    mesh.apply_transform(M)
    R = M[:3, :3]
    moved = dataclasses.replace(box_object, mesh=mesh, center_mass=R @ box_object.center_mass + M[:3, 3],
                                inertia=R @ box_object.inertia @ R.T)
    cfg = AnalyticLabelConfig(robust=FAST, norms=("L1",), gfo=GfoConfig(noise=FAST))
    grasps = sample_antipodal_grasps(box_object, gripper, SamplerConfig(num_grasps=6), np.random.default_rng(1))
    gravity = np.array([0.2, -0.3, -1.0])
    a = analytic_labels(box_object, grasps, gripper, cfg, np.random.default_rng(9), gravity=gravity)
    b = analytic_labels(moved, grasps.transform(M), gripper, cfg, np.random.default_rng(9), gravity=R @ gravity)
    assert a.keys() == b.keys()
    for key in a:
        assert np.allclose(a[key], b[key], rtol=1e-4, atol=1e-9, equal_nan=True), key


def test_config_selects_labels(box_object, gripper):
    off = {"robust": None, "friction_grid": (), "volume": False, "gfo": None, "com_line": False, "collision": None}
    cfg = AnalyticLabelConfig(norms=("L1",), **off)
    labels = analytic_labels(box_object, _grasps()[:2], gripper, cfg)
    assert sorted(labels) == ["analytic/epsilon", "analytic/force_closure"]
    cfg = AnalyticLabelConfig(norms=(), **off)
    assert analytic_labels(box_object, _grasps(), gripper, cfg)["analytic/force_closure"].tolist()[:3] == [1, 1, 1]
    built = from_dict(AnalyticLabelConfig, {"friction": 0.3, "robust": {"num_samples": 5}, "norms": ["L1"],
                                            "gfo": {"noise": {"num_samples": 7}, "loads": {"grip_force": 20.0}}})
    assert built.robust.num_samples == 5 and built.norms == ("L1",)
    assert built.gfo.noise.num_samples == 7 and built.gfo.loads.grip_force == 20.0
    with pytest.raises(ConfigError, match="grip_forse"):
        from_dict(AnalyticLabelConfig, {"gfo": {"loads": {"grip_forse": 20.0}}})
    with pytest.raises(ConfigError, match="norms"):
        from_dict(AnalyticLabelConfig, {"norms": ["L2"]})
    with pytest.raises(ValueError, match="rng"):
        analytic_labels(box_object, _grasps(), gripper, AnalyticLabelConfig(norms=()), rng=None)


def test_gravity_directions_of_stable_poses():
    from dataset_gen.analytic.labels import gravity_directions

    R = Rotation.from_rotvec([0.4, -0.2, 1.0]).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R
    g = gravity_directions(np.stack((np.eye(4), T)), [-1, 0, 1])
    np.testing.assert_allclose(g[0], [0, 0, -1])
    np.testing.assert_allclose(g[1], [0, 0, -1])
    np.testing.assert_allclose(R @ g[2], [0, 0, -1], atol=1e-12)  # back in the table frame: straight down
    with pytest.raises(ValueError, match="pose_index"):
        gravity_directions(np.stack((np.eye(4),)), [1])
