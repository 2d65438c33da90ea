import numpy as np
import pytest

from dataset_gen.gripper import GRIPPER_PRESETS, GripperError, GripperSpec, make_gripper


def test_default_is_panda_like():
    g = GripperSpec()
    assert g.max_opening == pytest.approx(0.08)
    assert make_gripper("narrow").max_opening == pytest.approx(0.05)


@pytest.mark.parametrize("name", sorted(GRIPPER_PRESETS))
def test_geometry_in_gripper_frame(name):
    g = GRIPPER_PRESETS[name]
    w = 0.6 * g.max_opening
    extents, centers = g.collision_boxes(w)
    lo, hi = centers - extents / 2, centers + extents / 2
    # Inner finger faces sit exactly at -w/2 and +w/2 on the closing axis x.
    assert hi[0, 0] == pytest.approx(-w / 2) and lo[1, 0] == pytest.approx(w / 2)
    # Fingertips reach past the grasp centre along the approach axis z; the palm is behind (z < 0).
    assert hi[0, 2] == pytest.approx(g.tip_z) and g.tip_z > 0
    assert hi[2, 2] == pytest.approx(g.palm_z) and g.palm_z < 0
    mesh = g.collision_mesh(w)
    assert mesh.is_volume and not mesh.contains([[0.0, 0.0, 0.0]])[0]


def test_control_points_flip_is_rotation_about_approach():
    g = GripperSpec()
    cp = g.control_points()
    Rz = np.diag([-1.0, -1.0, 1.0])  # rotation by pi about z
    assert np.allclose(cp @ Rz.T, g.flipped_control_points())
    assert cp.shape == (5, 3)


def test_bad_specs_and_widths():
    with pytest.raises(GripperError, match="max_opening"):
        GripperSpec(max_opening=-1)
    with pytest.raises(GripperError, match="min_opening"):
        GripperSpec(min_opening=0.1)
    with pytest.raises(GripperError, match="outside gripper"):
        GripperSpec().check_width(0.09)
    with pytest.raises(GripperError, match="unknown gripper preset"):
        make_gripper("robotiq-9000")
