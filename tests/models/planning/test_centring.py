"""Centring a grasp between its fingers on the observed points (models/planning/centring.py)."""

from __future__ import annotations

import numpy as np
import pytest

from dataset_gen.gripper import GripperSpec
from models.planning.centring import CentringConfig, centre_on_points

GRIPPER = GripperSpec()  # panda: 8 cm opening, 2 cm wide fingers, 2 cm pads, 5 cm long fingers
CFG = CentringConfig(max_shift=0.01)


def box_top(width_x: float, width_y: float, depth: float, *, centre=(0.0, 0.0), step: float = 0.001) -> np.ndarray:
    """(M, 3) camera-frame points of a box's top face seen straight down (camera z), a 1 mm grid."""
    xs = np.arange(-width_x / 2, width_x / 2 + 1e-9, step) + centre[0]
    ys = np.arange(-width_y / 2, width_y / 2 + 1e-9, step) + centre[1]
    X, Y = np.meshgrid(xs, ys)
    return np.stack([X.ravel(), Y.ravel(), np.full(X.size, depth)], axis=1)


def top_down(x: float, y: float, z: float, angle: float = 0.0) -> np.ndarray:
    """A grasp approaching along camera +z, its closing axis at ``angle`` from camera x in the image plane."""
    c, s = np.cos(angle), np.sin(angle)
    T = np.eye(4)
    T[:3, 0] = [c, s, 0.0]
    T[:3, 2] = [0.0, 0.0, 1.0]
    T[:3, 1] = np.cross(T[:3, 2], T[:3, 0])
    T[:3, 3] = [x, y, z]
    return T


def test_an_off_centre_grasp_moves_to_the_middle_of_the_box_top():
    cloud = box_top(0.04, 0.03, 0.65)
    T = np.stack([top_down(0.006, 0.0, 0.66), top_down(-0.004, 0.002, 0.66), top_down(0.0, 0.0, 0.66)])
    shift = centre_on_points(T, np.zeros(3, int), [cloud], GRIPPER, CFG)
    # quantile 0.02 of a 1 mm grid over 4 cm: the extent's ends move in by under 1 mm, symmetrically
    np.testing.assert_allclose(shift, [-0.006, 0.004, 0.0], atol=1e-6)
    moved = T[0] @ np.array([shift[0], 0.0, 0.0, 1.0])
    np.testing.assert_allclose(moved[:3], [0.0, 0.0, 0.66], atol=1e-6)


def test_the_shift_follows_the_grasp_axis_in_the_image_plane():
    cloud = box_top(0.03, 0.03, 0.65)  # square top: the enclosed extent is symmetric about the centre
    a = np.deg2rad(35.0)
    off = 0.005
    T = top_down(off * np.cos(a), off * np.sin(a), 0.66, angle=a)  # 5 mm off along its own closing axis
    shift = centre_on_points(T[None], np.zeros(1, int), [cloud], GRIPPER, CFG)
    assert shift[0] == pytest.approx(-off, abs=5e-4)
    T_perp = top_down(-off * np.sin(a), off * np.cos(a), 0.66, angle=a)  # 5 mm off across its axis only
    assert centre_on_points(T_perp[None], np.zeros(1, int), [cloud], GRIPPER, CFG)[0] == pytest.approx(0.0, abs=5e-4)


def test_grasps_it_cannot_judge_are_left_alone():
    cloud = box_top(0.04, 0.03, 0.65)
    side = np.eye(4)  # closing axis along the camera ray: one side of the object is hidden
    side[:3, 0], side[:3, 2] = [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]
    side[:3, 1] = np.cross(side[:3, 2], side[:3, 0])
    side[:3, 3] = [0.0, 0.0, 0.66]
    wide = box_top(0.12, 0.03, 0.65)  # wider than the open jaws: it may go on beyond them
    far = top_down(0.015, 0.0, 0.66)  # the middle is 15 mm away: more than max_shift
    few = box_top(0.003, 0.001, 0.65)[::2]  # 4 points: fewer than min_points
    shifts = [centre_on_points(side[None], np.zeros(1, int), [cloud], GRIPPER, CFG)[0],
              centre_on_points(top_down(0.005, 0.0, 0.66)[None], np.zeros(1, int), [wide], GRIPPER, CFG)[0],
              centre_on_points(far[None], np.zeros(1, int), [cloud], GRIPPER, CFG)[0],
              centre_on_points(top_down(0.001, 0.0, 0.66)[None], np.zeros(1, int), [few], GRIPPER, CFG)[0],
              centre_on_points(top_down(0.005, 0.0, 0.66)[None], np.zeros(1, int), [cloud], GRIPPER,
                               CentringConfig())[0]]  # max_shift 0: off
    assert shifts == [0.0] * 5


def test_each_grasp_reads_its_own_object_and_only_points_between_the_fingers():
    left, right = box_top(0.03, 0.03, 0.65, centre=(-0.1, 0.0)), box_top(0.03, 0.03, 0.65, centre=(0.1, 0.0))
    T = np.stack([top_down(-0.097, 0.0, 0.66), top_down(0.104, 0.0, 0.66)])
    shift = centre_on_points(T, np.array([0, 1]), [left, right], GRIPPER, CFG)
    np.testing.assert_allclose(shift, [-0.003, -0.004], atol=1e-6)
    below = box_top(0.03, 0.03, 0.72)  # 6 cm below the grasp centre: past the fingertips, not enclosed
    assert centre_on_points(T[:1], np.zeros(1, int), [below], GRIPPER, CFG)[0] == 0.0


@pytest.mark.parametrize("field,value,match", [("max_shift", -0.001, "max_shift"), ("min_points", 0, "min_points"),
                                               ("quantile", 0.5, "quantile"), ("max_view_cos", 1.5, "max_view_cos"),
                                               ("edge_margin", float("nan"), "edge_margin")])
def test_bad_settings_are_refused(field, value, match):
    with pytest.raises(ValueError, match=match):
        CentringConfig(**{field: value})
