import numpy as np
import pytest

from dataset_gen.observe.views import grasps_above_table
from dataset_gen.sample.aligned import AlignedGraspConfig, table_aligned_grasps


def test_box_top_down_grasps_are_planar_and_antipodal(box_object, gripper):
    grasps, pose = table_aligned_grasps(box_object, gripper, AlignedGraspConfig(per_pose=20, max_poses=2),
                                        np.random.default_rng(0))
    assert len(grasps) > 10 and set(pose.tolist()) <= {0, 1}
    for p in (0, 1):
        T_table_grasp = box_object.stable_poses[p] @ grasps.T_obj_grasp[pose == p]
        assert np.allclose(T_table_grasp[:, 2, 0], 0.0, atol=1e-9)  # closing axis in the table plane
        assert np.allclose(T_table_grasp[:, :3, 2], [0.0, 0.0, -1.0], atol=1e-9)  # approach straight down
        assert grasps_above_table(T_table_grasp, gripper).all()
    # Contacts lie on opposite box faces: normals opposite, width across the faces equal to a box side.
    n = grasps.normals
    assert np.allclose(np.einsum("nj,nj->n", n[:, 0], n[:, 1]), -1.0, atol=1e-6)
    across = grasps.width * np.abs(np.einsum("nj,nj->n", grasps.axes, n[:, 0]))
    sides = np.array([0.03, 0.05, 0.1])
    assert np.all(np.min(np.abs(across[:, None] - sides[None]), axis=1) < 1e-6)
    # The axis stays inside both friction cones (mu = 0.5).
    assert np.all(np.abs(np.einsum("nj,nj->n", grasps.axes, n[:, 0])) >= 1 / np.sqrt(1.25) - 1e-9)
    assert np.all(grasps.width <= gripper.max_opening)


def test_deterministic_and_disabled(box_object, gripper):
    cfg = AlignedGraspConfig(per_pose=10, max_poses=1)
    a, _ = table_aligned_grasps(box_object, gripper, cfg, np.random.default_rng(3))
    b, _ = table_aligned_grasps(box_object, gripper, cfg, np.random.default_rng(3))
    assert np.array_equal(a.T_obj_grasp, b.T_obj_grasp)
    off, pose = table_aligned_grasps(box_object, gripper, AlignedGraspConfig(enabled=False), np.random.default_rng(3))
    assert len(off) == 0 and len(pose) == 0
    with pytest.raises(ValueError, match="aligned"):
        AlignedGraspConfig(candidates=0)
