import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dataset_gen.grasps import (
    GRASP_KEYS,
    GraspBatch,
    GraspError,
    ParallelJawGrasp,
    concatenate,
    grasp_pose,
    grasp_poses,
)


def _batch(n: int, seed: int = 0) -> GraspBatch:
    rng = np.random.default_rng(seed)
    T = grasp_poses(rng.normal(size=(n, 3)) * 0.05, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)))
    contacts = T[:, None, :3, 3] + np.array([-1.0, 1.0])[None, :, None] * 0.02 * T[:, None, :3, 0]
    normals = np.array([-1.0, 1.0])[None, :, None] * T[:, None, :3, 0]
    return GraspBatch(T, np.full(n, 0.04), contacts, normals, np.arange(n) % 3 != 0)


def test_grasp_pose_axes_orthonormal_right_handed():
    rng = np.random.default_rng(3)
    for _ in range(20):
        c, a, z = rng.normal(size=(3, 3))
        T = grasp_pose(c, 2.5 * a, z)
        R = T[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert np.allclose(R[:, 0], a / np.linalg.norm(a))  # x = closing axis
        z_orth = z - (z @ R[:, 0]) * R[:, 0]
        assert np.allclose(R[:, 2], z_orth / np.linalg.norm(z_orth))  # z = approach orthogonalised against x
        assert np.allclose(R[:, 1], np.cross(R[:, 2], R[:, 0]))  # y = z cross x
        assert np.allclose(T[:3, 3], c) and np.allclose(T[3], [0, 0, 0, 1])


def test_grasp_pose_known_frame():
    T = grasp_pose([0.1, 0.2, 0.3], [0, 2, 0], [1, 1, 0])  # approach has a component along the axis
    assert np.allclose(T[:3, :3], [[0, 0, 1], [1, 0, 0], [0, 1, 0]])


@pytest.mark.parametrize("axis,approach", [([0, 0, 0], [0, 0, 1]), ([1, 0, 0], [2, 0, 0]), ([1, 0, 0], [0, 0, 0])])
def test_grasp_pose_degenerate_raises(axis, approach):
    with pytest.raises(GraspError, match="axes|approaches"):
        grasp_pose([0, 0, 0], axis, approach)
    with pytest.raises(GraspError, match="shape"):
        grasp_poses(np.zeros(3), np.zeros(3), np.zeros(3))


def test_batch_selection_returns_new_batch_and_never_mutates():
    b = _batch(6)
    before = b.to_arrays()
    sub = b[b.valid]
    assert isinstance(sub, GraspBatch) and len(sub) == 4
    assert np.array_equal(sub.T_obj_grasp, b.T_obj_grasp[b.valid])
    assert len(b[[0, 5]]) == 2 and len(b[1:3]) == 2
    with pytest.raises(ValueError):  # read-only arrays
        b.width[0] = 1.0
    with pytest.raises(GraspError, match="mask"):
        b.select(np.ones(3, bool))
    for k, v in before.items():
        assert np.array_equal(v, b.to_arrays()[k])


def test_batch_view_of_one_grasp():
    b = _batch(3)
    g = b[1]
    assert isinstance(g, ParallelJawGrasp)
    assert np.allclose(g.T_obj_grasp, b.T_obj_grasp[1])
    assert g.width == pytest.approx(0.04)
    assert np.allclose(GraspBatch.from_grasps([b[0], b[2]]).T_obj_grasp, b.T_obj_grasp[[0, 2]])
    with pytest.raises(IndexError):
        b[3]


def test_transform_moves_everything_consistently():
    b = _batch(5)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.3, -0.2, 1.1]).as_matrix()
    T[:3, 3] = [0.1, -0.3, 0.7]
    moved = b.transform(T)
    assert np.allclose(moved.T_obj_grasp, T @ b.T_obj_grasp)
    assert np.allclose(moved.contacts, b.contacts @ T[:3, :3].T + T[:3, 3])
    assert np.allclose(moved.normals, b.normals @ T[:3, :3].T)
    assert np.array_equal(moved.width, b.width) and np.array_equal(moved.valid, b.valid)
    back = moved.transform(np.linalg.inv(T))
    assert np.allclose(back.T_obj_grasp, b.T_obj_grasp) and np.allclose(back.contacts, b.contacts)
    with pytest.raises(GraspError, match="rigid"):
        b.transform(np.diag([2.0, 1.0, 1.0, 1.0]))


def test_flipped_swaps_jaws():
    b = _batch(4)
    f = b.flipped()
    assert np.allclose(f.axes, -b.axes) and np.allclose(f.approaches, b.approaches)
    assert np.allclose(f.contacts[:, 0], b.contacts[:, 1])
    assert np.allclose(f.flipped().T_obj_grasp, b.T_obj_grasp)


def test_arrays_round_trip_and_concatenate():
    b = _batch(7)
    arrays = b.to_arrays()
    assert sorted(arrays) == sorted(f"grasps/{k}" for k in GRASP_KEYS.values())
    assert arrays["grasps/transforms"].shape == (7, 4, 4) and arrays["grasps/valid"].dtype == bool
    again = GraspBatch.from_arrays(arrays)
    for k in GRASP_KEYS:
        assert np.array_equal(getattr(again, k), getattr(b, k))
    both = concatenate([b[:3], b[3:]])
    assert np.array_equal(both.contacts, b.contacts)
    assert len(concatenate([])) == 0 and len(GraspBatch.empty()) == 0
    del arrays["grasps/normals"]
    with pytest.raises(GraspError, match="grasps/normals"):
        GraspBatch.from_arrays(arrays)


def test_from_poses_has_no_contacts_and_shapes_are_checked():
    b = GraspBatch.from_poses(np.repeat(np.eye(4)[None], 2, 0))
    assert not b.valid.any() and np.isnan(b.contacts).all() and np.isnan(b.width).all()
    with pytest.raises(GraspError, match="contacts"):
        GraspBatch(np.repeat(np.eye(4)[None], 2, 0), np.zeros(2), np.zeros((2, 3)), np.zeros((2, 2, 3)),
                   np.ones(2, bool))
