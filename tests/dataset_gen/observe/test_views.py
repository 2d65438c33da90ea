import math

import cv2
import numpy as np
import pytest

from dataset_gen.camera import IntrinsicsError
from dataset_gen.observe.crop import CropError, crop_sample_points
from dataset_gen.observe.views import (
    ObservationError,
    crop_grasps,
    depth_to_points,
    farthest_point_sampling,
    grasps_above_table,
    grasps_in_view,
    planar_grasp_pose,
    points_to_pixels,
    project_planar_grasps,
)

K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
SIZE = (480, 640)


def rot(axis: str, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def pose(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


# --- planar grasps ----------------------------------------------------------------------------------------------


def test_project_planar_grasp_hand_values():
    T = pose(rot("z", 0.3), [0.1, -0.05, 0.5])[None]
    g = project_planar_grasps(T, np.array([0.04]), K, image_size=SIZE, planar_tol_rad=0.1)
    assert (g.u[0], g.v[0]) == pytest.approx((420.0, 190.0))
    assert g.angle[0] == pytest.approx(0.3) and g.depth[0] == pytest.approx(0.5) and g.width[0] == 0.04
    assert g.valid.tolist() == [True] and len(g) == 1 and np.allclose(g.centers, [[420.0, 190.0]])


def test_planarity_approach_and_visibility_tests():
    t = [0.0, 0.0, 0.6]
    tilted = pose(rot("z", 0.2) @ rot("y", math.radians(15)), t)  # closing axis 15 degrees out of the image plane
    facing_camera = pose(rot("x", math.pi), t)  # approach towards the camera
    approach_30 = pose(rot("x", math.radians(30)), t)  # closing axis still in plane, approach 30 degrees off
    outside = pose(np.eye(3), [0.5, 0.0, 0.6])  # u = 736 > 639
    behind = pose(np.eye(3), [0.0, 0.0, -0.6])
    near_border = pose(np.eye(3), [0.0, -0.264, 0.6])  # v = 240 - 500 * 0.44 = 20 px from the top
    T = np.stack([tilted, facing_camera, approach_30, outside, behind, near_border])
    w = np.full(len(T), 0.05)
    g = project_planar_grasps(T, w, K, image_size=SIZE, planar_tol_rad=math.radians(10))
    assert g.valid.tolist() == [False, False, False, False, False, True]
    assert g.angle[0] == pytest.approx(0.2)
    g = project_planar_grasps(T, w, K, image_size=SIZE, planar_tol_rad=math.radians(16),
                              approach_tol_rad=math.radians(31), margin=30.0)
    assert g.valid.tolist() == [True, False, True, False, False, False]
    assert g.select(g.valid).u.shape == (2,)
    with pytest.raises(ObservationError, match="widths"):
        project_planar_grasps(T, w[:2], K, image_size=SIZE, planar_tol_rad=0.1)


def test_planar_pose_round_trip(rng):
    n = 50
    u, v = rng.uniform(50, 590, n), rng.uniform(50, 430, n)
    angle, depth = rng.uniform(-math.pi, math.pi, n), rng.uniform(0.5, 0.8, n)
    T = planar_grasp_pose(u, v, angle, depth, K)
    assert T.shape == (n, 4, 4)
    assert np.allclose(T[:, :3, :3] @ T[:, :3, :3].transpose(0, 2, 1), np.eye(3))
    assert np.allclose(np.linalg.det(T[:, :3, :3]), 1.0) and np.allclose(T[:, :3, 2], [0, 0, 1])
    g = project_planar_grasps(T, np.full(n, 0.03), K, image_size=SIZE, planar_tol_rad=1e-6, approach_tol_rad=1e-6)
    assert g.valid.all()
    assert np.allclose(g.u, u) and np.allclose(g.v, v) and np.allclose(g.angle, angle) and np.allclose(g.depth, depth)
    back = planar_grasp_pose(g.u, g.v, g.angle, g.depth, K)
    assert np.allclose(back, T)
    single = planar_grasp_pose(320.0, 240.0, 0.0, 0.7, K)
    assert single.shape == (4, 4) and np.allclose(single, pose(np.eye(3), [0, 0, 0.7]))


# --- crops ------------------------------------------------------------------------------------------------------


def bar_image(center, angle, half_thickness=6.0, shape=SIZE):
    """0.7 m background with a 0.6 m bar through ``center`` along image direction (cos a, sin a)."""
    vv, uu = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    du, dv = uu - center[0], vv - center[1]
    perp = -math.sin(angle) * du + math.cos(angle) * dv
    return np.where(np.abs(perp) <= half_thickness, 0.6, 0.7).astype(np.float32)


@pytest.mark.parametrize("angle", [0.0, 0.5, 1.2, -2.0, math.pi / 2])
def test_rotated_bar_becomes_horizontal(angle):
    c = (310.0, 250.0)
    crop = crop_grasps(bar_image(c, angle), np.array([c]), np.array([angle]), crop_size=96, out_size=32)[0]
    # 12 px bar = 4 crop px: the middle rows are the bar, rows away from the middle are background.
    assert np.allclose(crop[15:17], 0.6, atol=1e-6)
    assert np.allclose(crop[:12], 0.7, atol=1e-6) and np.allclose(crop[20:], 0.7, atol=1e-6)


def test_crop_plus_u_is_the_closing_axis():
    angle, c = 0.8, np.array([300.0, 200.0])
    img = np.full(SIZE, 0.7, np.float32)
    mark = c + 24 * np.array([math.cos(angle), math.sin(angle)])  # 24 px along the closing axis = 8 crop px
    cv2.circle(img, (int(round(mark[0])), int(round(mark[1]))), 4, 0.5, -1)
    crop = crop_grasps(img, c[None], np.array([angle]))[0]
    r, col = np.unravel_index(np.argmin(crop), crop.shape)
    assert abs(r - 15.5) <= 1 and abs(col - (15.5 + 8)) <= 1


def test_constant_image_and_missing_pixels(rng):
    img = np.full(SIZE, 0.65, np.float32)
    centers = rng.uniform([60, 60], [580, 420], size=(20, 2))
    angles = rng.uniform(-math.pi, math.pi, 20)
    assert np.allclose(crop_grasps(img, centers, angles), 0.65, atol=1e-6)
    holes = img.copy()
    holes[rng.random(SIZE) < 0.3] = 0.0
    holes[100:102, :] = np.nan
    crops = crop_grasps(holes, centers, angles)
    assert np.allclose(crops[crops > 0], 0.65, atol=1e-6) and (crops > 0).mean() > 0.99
    # Outside the image is missing: a crop at the corner is part zero, the rest keeps the depth.
    corner = crop_grasps(img, np.array([[0.0, 0.0]]), np.array([0.0]))[0]
    assert np.all(corner[:15, :15] == 0) and np.allclose(corner[17:, 17:], 0.65)


def test_inpaint_fills_holes():
    img = np.full(SIZE, 0.7, np.float32)
    img[:, 320:] = 0.6
    img[230:250, 300:340] = 0.0
    crop = crop_grasps(img, np.array([[320.0, 240.0]]), np.array([0.0]), crop_size=48, out_size=48, inpaint=True)[0]
    assert np.all(crop > 0) and np.all((crop >= 0.6 - 1e-6) & (crop <= 0.7 + 1e-6))
    raw = crop_grasps(img, np.array([[320.0, 240.0]]), np.array([0.0]), crop_size=48, out_size=48)[0]
    assert np.all(raw[18:30, 6:42] == 0)


def test_centre_value_preserved(rng):
    img = rng.uniform(0.5, 0.8, SIZE).astype(np.float32)
    centers = np.array([[100.0, 50.0], [400.0, 300.0]])
    crops = crop_grasps(img, centers, np.array([0.4, -1.0]), crop_size=33, out_size=33)
    assert crops[0, 16, 16] == pytest.approx(img[50, 100]) and crops[1, 16, 16] == pytest.approx(img[300, 400])
    disc = np.full(SIZE, 0.7, np.float32)
    cv2.circle(disc, (200, 150), 8, 0.55, -1)
    c = crop_grasps(disc, np.array([[200.0, 150.0]]), np.array([1.0]))[0]  # 96 -> 32
    assert np.allclose(c[15:17, 15:17], 0.55)


def test_half_turn_rotates_the_crop_by_180_degrees(rng):
    img = cv2.GaussianBlur(rng.uniform(0.5, 0.8, SIZE).astype(np.float32), (0, 0), 3)
    centers = rng.uniform([100, 100], [540, 380], size=(8, 2))
    a = rng.uniform(-math.pi, math.pi, 8)
    c0 = crop_grasps(img, centers, a)
    c1 = crop_grasps(img, centers, a + math.pi)
    assert np.allclose(c1, np.rot90(c0, 2, axes=(1, 2)), atol=1e-6)


def test_matches_cv2_warp_affine_and_is_vectorised(rng):
    img = cv2.GaussianBlur(rng.uniform(0.5, 0.8, SIZE).astype(np.float32), (0, 0), 2)
    centers = rng.uniform([100, 100], [540, 380], size=(5, 2))
    angles = rng.uniform(-math.pi, math.pi, 5)
    crops = crop_grasps(img, centers, angles, crop_size=40, out_size=40)
    for i in range(5):
        # Map destination (c, r) -> source: center + R(a) @ ((c, r) - 19.5).
        ca, sa = math.cos(angles[i]), math.sin(angles[i])
        A = np.array([[ca, -sa, 0.0], [sa, ca, 0.0]])
        A[:, 2] = centers[i] - A[:, :2] @ [19.5, 19.5]
        ref = cv2.warpAffine(img, A, (40, 40), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        assert np.allclose(crops[i], ref, atol=2e-4)
        assert np.allclose(crop_grasps(img, centers[i:i + 1], angles[i:i + 1], crop_size=40, out_size=40)[0],
                           crops[i])
    pts = crop_sample_points(centers, angles, 40, 40)
    assert pts.shape == (5, 40, 40, 2)
    assert np.allclose(pts[:, 19:21, 19:21].mean(axis=(1, 2)), centers)


def test_crop_argument_errors():
    with pytest.raises(CropError, match="centers"):
        crop_grasps(np.ones(SIZE), np.zeros((3, 3)), np.zeros(3))
    with pytest.raises(CropError, match="angles"):
        crop_grasps(np.ones(SIZE), np.zeros((3, 2)), np.zeros(2))
    with pytest.raises(CropError, match="depth"):
        crop_grasps(np.ones(5), np.zeros((1, 2)), np.zeros(1))
    assert crop_grasps(np.ones(SIZE), np.zeros((0, 2)), np.zeros(0)).shape == (0, 32, 32)


# --- clouds -----------------------------------------------------------------------------------------------------


def test_depth_to_points_and_back_hand_values():
    Ks = np.array([[100.0, 0.0, 1.0], [0.0, 100.0, 1.0], [0.0, 0.0, 1.0]])
    d = np.zeros((3, 3), np.float32)
    d[0, 2] = 2.0
    d[1, 1] = 1.0
    d[2, 0] = np.nan
    pts = depth_to_points(d, Ks)
    assert pts.dtype == np.float32
    assert np.allclose(pts, [[0.02, -0.02, 2.0], [0.0, 0.0, 1.0]])
    mask = np.zeros((3, 3), bool)
    mask[1, 1] = True
    assert np.allclose(depth_to_points(d, Ks, mask), [[0.0, 0.0, 1.0]])
    assert np.allclose(points_to_pixels(pts, Ks), [[2.0, 0.0], [1.0, 1.0]], atol=1e-6)
    assert np.isnan(points_to_pixels(np.array([[0.0, 0.0, -1.0]]), Ks)).all()
    with pytest.raises(IntrinsicsError, match="mask"):
        depth_to_points(d, Ks, np.ones((2, 2), bool))


def brute_force_fps(points, n, start):
    D = np.linalg.norm(points[:, None] - points[None], axis=-1)
    chosen = [start]
    for _ in range(n - 1):
        chosen.append(int(np.argmax(D[:, chosen].min(axis=1))))
    return np.array(chosen)


def test_farthest_point_sampling_matches_brute_force(rng):
    pts = rng.normal(size=(300, 3))
    idx = farthest_point_sampling(pts, 40, np.random.default_rng(7))
    start = int(np.random.default_rng(7).integers(300))
    assert idx[0] == start
    assert np.array_equal(idx, brute_force_fps(pts, 40, start))
    assert len(set(idx.tolist())) == 40
    assert np.array_equal(idx, farthest_point_sampling(pts, 40, np.random.default_rng(7)))


def numpy_fps(points, n, start):
    """The numpy-call loop the compiled kernel replaced (same arithmetic order, np.argmax ties)."""
    x, y, z = (np.ascontiguousarray(points[:, j]) for j in range(3))
    dist, out = np.full(len(points), np.inf), [start]
    for _ in range(min(n, len(points)) - 1):
        q = points[out[-1]]
        d2 = (x - q[0]) * (x - q[0])
        d2 += (y - q[1]) * (y - q[1])
        d2 += (z - q[2]) * (z - q[2])
        np.minimum(dist, d2, out=dist)
        out.append(int(np.argmax(dist)))
    return np.array(out)


def test_farthest_point_sampling_equals_the_numpy_loop_with_ties_and_duplicates():
    r = np.random.default_rng(3)
    for trial in range(60):
        m = int(r.integers(1, 2500))
        pts = r.normal(size=(m, 3)) * r.uniform(1e-3, 1.0)
        if trial % 3 == 0:
            pts = np.round(pts, 1)  # many equal distances and duplicate points
        n = int(r.integers(1, 1200))
        idx = farthest_point_sampling(pts, n, np.random.default_rng(trial))
        ref = numpy_fps(pts, n, int(np.random.default_rng(trial).integers(m)))
        assert np.array_equal(idx[: len(ref)], ref)


def test_fps_kernel_refuses_an_empty_pick_or_a_first_index_out_of_range():
    from dataset_gen.observe.views import fps_kernel

    x = np.arange(5.0)
    for first, k in ((0, 0), (5, 3), (-1, 2)):
        with pytest.raises(ValueError, match="fps_kernel"):
            fps_kernel(x, x, x, first, k)


def test_farthest_point_sampling_rejects_non_finite_points(rng):
    pts = rng.normal(size=(20, 3))
    pts[4, 1] = np.nan
    with pytest.raises(ObservationError, match="1 of 20 points are not finite"):
        farthest_point_sampling(pts, 8, rng)


def test_farthest_point_sampling_pads_by_repetition(rng):
    pts = rng.normal(size=(5, 3))
    idx = farthest_point_sampling(pts, 12, rng)
    assert sorted(idx[:5].tolist()) == [0, 1, 2, 3, 4]
    assert np.array_equal(idx[5:10], idx[:5]) and np.array_equal(idx[10:], idx[:2])
    with pytest.raises(ObservationError, match="points"):
        farthest_point_sampling(np.zeros((0, 3)), 4, rng)


# --- transforms and the table -----------------------------------------------------------------------------------


def test_grasps_in_view_composes_transforms():
    T_cam_obj = pose(rot("x", 0.4), [0.1, 0.0, 0.6])
    T_obj_grasp = np.stack([pose(rot("z", 0.2), [0.0, 0.01, 0.02]), np.eye(4)])
    out = grasps_in_view(T_cam_obj, T_obj_grasp)
    assert np.allclose(out[1], T_cam_obj) and np.allclose(out[0], T_cam_obj @ T_obj_grasp[0])


def test_grasps_above_table(gripper):
    down = rot("x", math.pi)  # approach = -z (top-down), closing axis = +x
    side = np.column_stack([[0, 1, 0], [0, 0, 1], [1, 0, 0]]).astype(float)  # approach +x, closing +y, y_g = +z
    h_tip = gripper.tip_z  # fingertips sit tip_z past the grasp centre
    h_side = gripper.palm_width / 2  # lowest corner of a side grasp: the palm's half width along y_g
    T = np.stack([pose(down, [0, 0, h_tip + 1e-3]), pose(down, [0, 0, h_tip - 1e-3]),
                  pose(side, [0, 0, h_side + 1e-3]), pose(side, [0, 0, h_side - 1e-3])])
    assert grasps_above_table(T, gripper).tolist() == [True, False, True, False]
    assert grasps_above_table(T, gripper, clearance=2e-3).tolist() == [False, False, False, False]
    widths = np.array([0.02, 0.02, 0.05, 0.05])
    assert grasps_above_table(T, gripper, widths=widths).tolist() == [True, False, True, False]
