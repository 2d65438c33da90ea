"""Known answers of the 6-DoF collision test and the collision-aware refinement (models.sixdof.collision)."""

from dataclasses import replace

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dataset_gen.gripper import GripperSpec
from models.sixdof.collision import CollisionCheckConfig, collision_free, executed_opening, swept_boxes
from models.sixdof.refine import RefineConfig, refine_grasps
from tests.models.sixdof.test_refine import _Bowl
from tests.models.synth_cloud import one_thread  # noqa: F401 (autouse fixture)

G = GripperSpec()  # panda: 8 cm opening, 12 mm fingers, 5 cm long, tips at z = 1 cm


def test_executed_opening_follows_the_physics_protocol():
    w = np.array([0.02, 0.075, np.nan])
    assert np.allclose(executed_opening(w, G, CollisionCheckConfig()), 0.08)  # "max": fully open
    got = executed_opening(w, G, CollisionCheckConfig(opening="width", open_margin=0.01))
    assert np.allclose(got, [0.03, 0.08, 0.08])  # width + margin, capped at max_opening; NaN: fully open


def test_swept_boxes_extend_back_along_the_approach():
    half, cen = swept_boxes(np.array([0.04]), G, 0.05)
    ext, c0 = G.collision_boxes(0.04)
    assert np.allclose(half[0, :, 2] * 2, ext[:, 2] + 0.05)
    assert np.allclose(cen[0, :, 2] + half[0, :, 2], c0[:, 2] + ext[:, 2] / 2)  # front faces unchanged
    assert np.allclose(cen[0, :2, 0], [-0.026, 0.026])  # fingers at +-(opening / 2 + thickness / 2)


def test_cloud_collision_at_the_executed_opening():
    T = np.eye(4)[None]
    between = np.array([[0.0, 0.0, 0.0]])  # between the jaws
    at_narrow_finger = np.array([[0.021, 0.0, -0.01]])  # inside the finger of a 3 cm opening, free at 8 cm
    behind = np.array([[0.0, 0.0, -0.10]])  # behind the palm: hit only by the palm at the pregrasp pose
    cfg_max = CollisionCheckConfig()
    cfg_w = CollisionCheckConfig(opening="width", open_margin=0.01)
    w = np.array([0.02])
    assert collision_free(T, w, G, cfg_max, points=between)[0]
    assert collision_free(T, w, G, cfg_max, points=at_narrow_finger)[0]
    assert not collision_free(T, w, G, cfg_w, points=at_narrow_finger)[0]
    assert not collision_free(T, w, G, cfg_max, points=behind)[0]
    assert collision_free(T, w, G, CollisionCheckConfig(approach_offset=0.0), points=behind)[0]
    assert collision_free(T, w, G, CollisionCheckConfig(max_inside=1), points=behind)[0]


def test_structure_points_are_kept_clear_by_their_own_margin():
    """A wall's observed top edge 2 mm beside the palm's side (palm 6 cm wide: y = +-3 cm): as an object's points
    they are clear of the boxes; as structure (a bin wall) the 4 mm structure margin rejects the grasp, and at 6 mm
    it is clear again."""
    T = np.eye(4)[None]
    w = np.array([0.02])
    _, cen = G.collision_boxes()
    z = cen[2, 2]  # the palm's middle, gripper frame
    edge = np.array([[x, 0.032, z] for x in np.linspace(-0.04, 0.04, 9)])
    cfg = CollisionCheckConfig()
    assert cfg.structure_margin == 0.004
    assert collision_free(T, w, G, cfg, points=edge)[0]
    assert not collision_free(T, w, G, cfg, structure=edge)[0]
    assert collision_free(T, w, G, cfg, structure=edge + [0.0, 0.004, 0.0])[0]  # 6 mm away
    assert collision_free(T, w, G, replace(cfg, structure_margin=0.0), structure=edge)[0]
    with pytest.raises(ValueError, match="structure must be"):
        collision_free(T, w, G, cfg, structure=edge[:, :2])


def test_table_collision_known_heights():
    # approach straight down (gripper z = -world z) onto a table z = 0 seen in a frame where n = +z
    R = np.diag([1.0, -1.0, -1.0])
    T = np.tile(np.eye(4), (3, 1, 1))
    T[:, :3, :3] = R
    tip = G.tip_z  # the fingertips stand tip_z ahead of the grasp centre
    T[:, 2, 3] = [tip + 0.003, tip - 0.003, tip + 0.0005]
    ok = collision_free(T, np.zeros(3), G, CollisionCheckConfig(), plane_normal=np.array([0, 0, 1.0]))
    assert ok.tolist() == [True, False, True]
    ok = collision_free(T, np.zeros(3), G, CollisionCheckConfig(table_clearance=-0.005),
                        plane_normal=np.array([0, 0, 1.0]))
    assert ok.tolist() == [True, True, True]
    side = np.eye(4)  # approach along +x lying on its side, centre 2 cm up: the 6 cm palm reaches below
    side[:3, :3] = Rotation.from_euler("y", 90, degrees=True).as_matrix()
    side[2, 3] = 0.02
    assert not collision_free(side[None], np.zeros(1), G, CollisionCheckConfig(), plane_normal=np.array([0, 0, 1.0]))[0]


def test_bad_collision_config_is_a_clear_error():
    with pytest.raises(ValueError, match="collision.opening"):
        CollisionCheckConfig(opening="half")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="approach_offset"):
        CollisionCheckConfig(approach_offset=-0.01)
    with pytest.raises(ValueError, match="structure_margin"):
        CollisionCheckConfig(structure_margin=-0.001)


@pytest.mark.parametrize("method", ["gradient", "metropolis"])
def test_refinement_never_adds_a_collision(method):
    """The bowl's optimum lies in the forbidden half-space z > 0: without the test refinement walks into it, with
    it every grasp that started allowed stays allowed, and the count of forbidden grasps never grows."""
    t_star = torch.tensor([0.0, 0.0, 0.004])
    R_star = torch.eye(3)[None, None]
    rng = np.random.default_rng(7)
    t0 = torch.tensor(rng.normal(0, 0.004, (1, 32, 3)), dtype=torch.float32)
    R0 = torch.tensor(Rotation.from_rotvec(rng.normal(0, 0.1, (32, 3))).as_matrix(), dtype=torch.float32)[None]
    feasible = lambda R, t: t[..., 2] <= 0.0  # noqa: E731
    cfg = RefineConfig(method=method, steps=15, step_translation=0.003, sigma_translation=0.003)
    ok0 = feasible(R0, t0)
    free = refine_grasps(_Bowl(R_star, t_star), None, R0, t0, cfg, torch.Generator().manual_seed(0))
    assert (~feasible(free.R, free.t) & ok0).sum() > 0  # the case is not trivial
    res = refine_grasps(_Bowl(R_star, t_star), None, R0, t0, cfg, torch.Generator().manual_seed(0), feasible)
    ok1 = feasible(res.R, res.t)
    assert torch.all(ok1[ok0]) and (~ok1).sum() <= (~ok0).sum()
    assert torch.all(res.logit[ok0] >= res.history[0][ok0] - 1e-6)  # still climbs where it may
    assert res.logit[ok0].mean() > res.history[0][ok0].mean()


def test_box_points_fill_the_boxes():
    from models.sixdof.collision import box_points

    half = np.array([[[0.01, 0.02, 0.03]]])
    centre = np.array([[[0.1, 0.0, -0.05]]])
    pts = box_points(half, centre, (3, 3, 8))
    assert pts.shape == (1, 72, 3)
    assert np.allclose(pts.min(axis=1), centre[0] - half[0]) and np.allclose(pts.max(axis=1), centre[0] + half[0])


def test_shadow_test_blocks_only_what_lies_behind_an_observed_surface():
    from models.sixdof.collision import in_shadow

    g = GripperSpec()
    K = np.array([[500.0, 0, 160], [0, 500.0, 120], [0, 0, 1]])
    depth = np.full((240, 320), 0.5, dtype=np.float32)  # a wall 0.5 m in front of the camera
    depth[:, :40] = 0.0  # no reading on the left edge
    pts = np.array([[0.0, 0.0, 0.45], [0.0, 0.0, 0.505], [0.0, 0.0, 0.52], [-0.3, 0.0, 0.6], [5.0, 0.0, 0.6]])
    assert in_shadow(pts, depth, K, 0.01).tolist() == [False, False, True, False, False]  # no reading / off image
    # top-down grasps (approach = camera +z): in front of the wall clear, reaching 1 cm+ into it blocked
    T = np.repeat(np.eye(4)[None], 3, axis=0)
    tip = g.tip_z
    T[:, 2, 3] = [0.5 - tip - 0.02, 0.5 - tip + 0.005, 0.5 - tip + 0.03]
    cfg = CollisionCheckConfig()
    ok = collision_free(T, np.full(3, 0.04), g, cfg, depth=depth, K=K)
    assert ok.tolist() == [True, True, False]
    assert collision_free(T, np.full(3, 0.04), g, CollisionCheckConfig(shadow_margin=None), depth=depth, K=K).all()
    # what lies under the table plane is the plane test's: with the wall as the table, only that test fails
    n, off = np.array([0.0, 0.0, -1.0]), 0.5  # n . p + off = 0 at z = 0.5, free side towards the camera
    below = collision_free(T[2:], np.full(1, 0.04), g, replace(cfg, table_clearance=-1.0), depth=depth, K=K,
                           plane_normal=n, plane_offset=off)
    assert below.tolist() == [True]
    with pytest.raises(ValueError, match="shadow_margin"):
        CollisionCheckConfig(shadow_margin=-0.01)


def test_a_cloud_that_is_not_p_by_3_is_refused():
    T = np.eye(4)[None]
    for bad in (np.zeros((10, 6)), np.zeros((4, 5, 3)), np.zeros(9)):
        with pytest.raises(ValueError, match=r"points must be \(P, 3\)"):
            collision_free(T, np.array([0.04]), GripperSpec(), CollisionCheckConfig(), points=bad)


def test_shadow_test_projects_with_the_skew_and_fy():
    """A skewed K with fx != fy: the point's pixel is (fx x + s y) / z + cx, fy y / z + cy (hand-computed here)."""
    from models.sixdof.collision import in_shadow

    K = np.array([[500.0, 200.0, 160], [0, 400.0, 120], [0, 0, 1]])
    depth = np.full((240, 320), 0.5, dtype=np.float32)
    depth[:, 190:230] = 0.0  # no reading in a band of columns
    pt = np.array([[0.0, 0.1, 0.52]])  # u = 200 * 0.1 / 0.52 + 160 = 198.5, v = 400 * 0.1 / 0.52 + 120 = 196.9
    assert not in_shadow(pt, depth, K, 0.01)[0]  # its pixel (198, 197) has no reading: free
    assert in_shadow(pt, depth, K * np.array([[1, 0, 1], [1, 1, 1], [1, 1, 1]]), 0.01)[0]  # without skew: u = 160
    depth[197, 198] = 0.5  # that one pixel sees the wall: the point lies 2 cm behind it
    assert in_shadow(pt, depth, K, 0.01)[0]



def test_collision_tests_name_what_blocks_each_grasp():
    """Five top-down grasps 0.5 m ahead of the camera, 15 cm apart: a structure edge 2 mm beside grasp 0's palm
    (only the structure margin catches it), a surface the camera sees 2 cm in front of grasp 1's centre (its fingers
    reach behind it), an object point inside grasp 3's palm; 2 and 4 are clear. :func:`collision_tests` names each
    one's test, :func:`collision_free` is their conjunction, and a grasp the object's points already block is not
    counted against the structure again."""
    from models.sixdof.collision import COLLISION_TESTS, collision_tests

    K = np.array([[500.0, 0, 160], [0, 500.0, 120], [0, 0, 1]])
    T = np.repeat(np.eye(4)[None], 5, axis=0)
    T[:, 0, 3] = [-0.3, -0.15, 0.0, 0.15, 0.3]
    T[:, 2, 3] = 0.5
    w = np.full(5, 0.04)
    _, cen = G.collision_boxes()
    palm = T[:, :3, 3] + [0.0, 0.0, cen[2, 2]]  # each grasp's palm middle
    edge = palm[0] + np.array([[x, 0.032, 0.0] for x in np.linspace(-0.04, 0.04, 9)])
    obj = palm[3][None]
    depth = np.full((240, 320), 0.9, dtype=np.float32)  # a far background
    u1 = int(round(500 * T[1, 0, 3] / 0.5 + 160))
    depth[:, max(u1 - 40, 0):u1 + 41] = 0.48  # grasp 1 (its other finger is off the image)
    cfg = CollisionCheckConfig()
    got = collision_tests(T, w, G, cfg, points=obj, structure=edge, depth=depth, K=K)
    assert list(got) == ["points", "structure", "shadow"]  # the tests that ran, in COLLISION_TESTS order
    assert got["points"].tolist() == [False, False, False, True, False]
    assert got["structure"].tolist() == [True, False, False, False, False]
    assert got["shadow"].tolist() == [False, True, False, False, False]
    ok = collision_free(T, w, G, cfg, points=obj, structure=edge, depth=depth, K=K)
    assert ok.tolist() == [False, False, True, False, True]
    # a table plane 3 mm above every fingertip (free side towards the camera): the plane test alone, "table"
    table = collision_tests(T, w, G, cfg, plane_normal=np.array([0.0, 0.0, -1.0]), plane_offset=0.5 + G.tip_z - 0.003)
    assert list(table) == ["table"] and table["table"].all()
    assert COLLISION_TESTS == ("table", "points", "structure", "shadow")
    both = collision_tests(T, w, G, cfg, points=np.vstack([obj, palm[0][None]]), structure=edge)
    assert both["points"].tolist() == [True, False, False, True, False]
    assert not both["structure"].any()
    assert collision_tests(T[:0], w[:0], G, cfg, points=obj) == {}
    # max_inside bounds the two clouds' counts together: one point of each in grasp 3's palm is two
    one = replace(cfg, max_inside=1)
    near = (palm[3] + [0.01, 0.0, 0.0])[None]
    assert collision_free(T, w, G, one, points=obj)[3] and collision_free(T, w, G, one, structure=near)[3]
    summed = collision_tests(T, w, G, one, points=obj, structure=near)
    assert not summed["points"][3] and summed["structure"][3]
    assert not collision_free(T, w, G, one, points=obj, structure=near)[3]
