"""Image sampler: table plane, segmentation, depth edges, antipodal pairs and the jaw check on rendered boxes."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from dataset_gen.camera import back_project, depth_to_points
from dataset_gen.gripper import GripperSpec
from dataset_gen.observe.render import CameraConfig, render_depth, sphere_view
from dataset_gen.observe.views import PlanarGrasps, planar_grasp_pose
from models.planning.image_sampler import (
    ImageSamplerConfig,
    Plane,
    fingertip_depth_cap,
    fit_table_plane,
    jaw_check,
    plane_heights,
    sample_image_antipodal_grasps,
    segment_object,
    wrap_angle,
)


def box_scene(size=(0.03, 0.12, 0.04), yaw=0.0, elevation=0.0, azimuth=0.0, radius=0.6, width=320, height=240,
              offset=(0.0, 0.0)):
    """A box resting on the table (z = 0), rendered by dataset_gen.observe.render from a view-sphere camera.

    Returns:
        depth (H, W) float32 m, K (3, 3), seg (H, W) (2 = box), T_world_cam (4, 4), T_world_box (4, 4).
    """
    f = 525.0 * width / 640
    cfg = CameraConfig(width=width, height=height, fx=f, fy=f)
    T_world_box = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    T_world_box[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T_world_box[:3, 3] = (offset[0], offset[1], size[2] / 2)
    box = trimesh.creation.box(extents=size, transform=T_world_box)
    T_world_cam = sphere_view(radius, elevation, azimuth, 0.0, target=(0.0, 0.0, 0.0))
    depth, seg = render_depth([(box, 2)], cfg.camera(T_world_cam))
    return depth, cfg.K, seg, T_world_cam, T_world_box


def image_angle(direction_world, T_world_cam):
    """Image angle of a world direction (camera x-y plane, fx = fy)."""
    d = T_world_cam[:3, :3].T @ np.asarray(direction_world, dtype=float)
    return float(wrap_angle(math.atan2(d[1], d[0])))


def angle_diff(a, b):
    """Smallest difference of planar grasp angles modulo pi, rad."""
    return np.abs(wrap_angle(np.asarray(a) - b))


def test_fit_table_plane_with_outliers(rng):
    n_true = np.array([0.1, -0.2, -1.0])
    n_true /= np.linalg.norm(n_true)
    basis = np.linalg.svd(n_true[None])[2][1:]
    plane_pts = rng.uniform(-0.3, 0.3, (700, 2)) @ basis + 0.7 * -n_true  # plane through -0.7 n
    outliers = rng.uniform(-0.3, 0.3, (300, 3)) + [0, 0, 0.6]
    plane = fit_table_plane(np.concatenate([plane_pts, outliers]), rng)
    assert plane is not None
    assert np.degrees(np.arccos(abs(plane.normal @ n_true))) < 0.5
    assert plane.normal @ n_true > 0  # oriented towards the camera at the origin
    assert plane.offset == pytest.approx(0.7, abs=1e-3)
    assert plane.inlier_fraction == pytest.approx(0.7, abs=0.02)


@pytest.mark.parametrize("elevation", [0.0, math.radians(35)])
def test_segmentation_finds_the_box(rng, elevation):
    depth, K, seg, T_world_cam, _ = box_scene(size=(0.05, 0.07, 0.04), elevation=elevation, azimuth=0.7)
    out = segment_object(depth, K, rng)
    truth = seg == 2
    iou = (out.mask & truth).sum() / (out.mask | truth).sum()
    assert iou > 0.9
    # the plane is the table: normal = world +z seen from the camera, offset = camera height
    n_cam = T_world_cam[:3, :3].T @ [0.0, 0.0, 1.0]
    assert out.plane.normal @ n_cam > math.cos(math.radians(0.5))
    assert out.plane.offset == pytest.approx(T_world_cam[2, 3], abs=2e-3)
    heights = plane_heights(depth, K, out.plane)
    assert np.nanmax(heights[truth]) == pytest.approx(0.04, abs=3e-3)


def test_segmentation_of_an_empty_table_is_empty(rng):
    depth, K, _, _, _ = box_scene(size=(0.05, 0.07, 0.04), offset=(5.0, 5.0))  # box far outside the view
    out = segment_object(depth, K, rng)
    assert out.plane is not None and not out.mask.any()


@pytest.mark.parametrize("yaw", [0.0, math.radians(30), math.radians(-70)])
def test_antipodal_pair_across_the_box(rng, gripper, yaw):
    """A 3 x 12 cm box: only the 3 cm side fits the 8 cm gripper, so every pair spans it."""
    depth, K, seg, T_world_cam, T_world_box = box_scene(yaw=yaw, elevation=math.radians(5), azimuth=1.0)
    cfg = ImageSamplerConfig(friction=0.3)
    seg_out = segment_object(depth, K, rng)
    g = sample_image_antipodal_grasps(depth, K, seg_out.mask, gripper, rng, cfg, plane=seg_out.plane)
    assert len(g) >= 20
    expected = image_angle(T_world_box[:3, 0], T_world_cam)  # box x axis = the 3 cm side
    assert np.median(angle_diff(g.angle, expected)) < math.radians(4)
    # inside the friction cone about the edge normal (a few pairs at the corners, where normals turn, may not be)
    assert np.mean(angle_diff(g.angle, expected) < math.atan(0.3) + 0.05) > 0.9
    # centre between the two long edges: on the box's mid-line (its long axis through the centre)
    centre_px = K @ (T_world_cam[:3, :3].T @ (T_world_box[:3, 3] - T_world_cam[:3, 3]))
    centre_px = centre_px[:2] / centre_px[2]
    normal = np.array([math.cos(expected), math.sin(expected)])
    across = (g.centers - centre_px) @ normal
    assert np.median(np.abs(across)) < 1.5
    # width ~ the box: never narrower than it, at most the finger clearance (2 x 4 mm) and the view's side face wider
    assert np.all(g.width > 0.03 - 0.002) and 0.03 <= np.median(g.width) <= 0.03 + 0.012
    # grasp depths lie between the box top and the table, fingertips above the table
    top = depth[seg == 2].min()
    assert np.all(g.depth > top) and np.all(g.depth + gripper.tip_z < depth[seg == 1].max())


def test_jaw_check_width_and_collisions(gripper):
    depth, K, seg, _, _ = box_scene(size=(0.03, 0.12, 0.04))  # camera straight above, box along the image u or v
    vv, uu = np.nonzero(seg == 2)
    u0, v0 = uu.mean(), vv.mean()
    span_u = (uu.max() - uu.min() + 1) * 0.56 / K[0, 0]
    short = 0.0 if span_u < 0.06 else math.pi / 2  # image direction of the 3 cm side
    g = PlanarGrasps(u=np.array([u0, u0, u0]), v=np.array([v0, v0, v0]),
                    angle=np.array([short, short + math.pi / 2, short]), depth=np.array([0.575, 0.575, 0.5]),
                    width=np.full(3, np.nan))
    width, ok = jaw_check(depth, K, g, gripper)
    assert ok.tolist() == [True, False, False]  # across: fits; along 12 cm: fingers land on the box; above: air
    assert 0.03 <= width[0] <= 0.03 + 0.006  # the box plus the fingers' clearance (straight above: no side faces)
    assert np.isnan(width[1]) and np.isnan(width[2])


@pytest.mark.parametrize("shift, feasible", [(0.0, True), (0.008, True), (0.018, False), (-0.018, False)])
def test_jaw_check_wants_the_centre_between_the_contacts(gripper, shift, feasible):
    """Across a 2 cm wide box, the grasp centre slid along the closing axis: inside the box (0, 8 mm) it is a grasp;
    1.8 cm off (beside the box, which still lies wholly between the open 8 cm jaws, 8-28 mm from the centre) it is
    not: one finger would reach the box 3.6 cm before the other and shove it. The line checks alone passed it."""
    depth, K, seg, _, _ = box_scene(size=(0.02, 0.12, 0.04))  # straight above
    vv, uu = np.nonzero(seg == 2)
    span_u = (uu.max() - uu.min() + 1) * 0.56 / K[0, 0]
    short = 0.0 if span_u < 0.06 else math.pi / 2  # image direction of the 2 cm side
    du = shift * K[0, 0] / 0.56  # px at the box top (0.56 m)
    g = PlanarGrasps(u=np.array([uu.mean() + du * math.cos(short)]), v=np.array([vv.mean() + du * math.sin(short)]),
                     angle=np.array([short]), depth=np.array([0.575]), width=np.array([np.nan]))
    width, ok = jaw_check(depth, K, g, gripper)
    assert ok[0] == feasible
    assert np.isnan(width[0]) != feasible


@pytest.mark.parametrize("post_y, feasible", [(0.025, False), (0.06, True)])
def test_jaw_check_palm_collision(gripper, post_y, feasible):
    """A 10 cm post beside a low bar: between the fingers' and the palm's footprint it only blocks the palm."""
    cfg = CameraConfig(width=320, height=240, fx=262.5, fy=262.5)
    bar = trimesh.creation.box(extents=(0.03, 0.12, 0.02))
    bar.apply_translation((0, 0, 0.01))
    post = trimesh.creation.box(extents=(0.02, 0.02, 0.10))
    post.apply_translation((0.0, post_y + 0.01, 0.05))
    T_world_cam = sphere_view(0.6, 0.0, 0.0, 0.0)
    depth, _ = render_depth([(bar, 2), (post, 3)], cfg.camera(T_world_cam))
    K = cfg.K
    centre = K @ (T_world_cam[:3, :3].T @ (np.array([0, 0, 0.01]) - T_world_cam[:3, 3]))
    angle = image_angle([1.0, 0, 0], T_world_cam)  # across the bar's 3 cm side
    g = PlanarGrasps(u=np.array([centre[0] / centre[2]]), v=np.array([centre[1] / centre[2]]),
                    angle=np.array([angle]), depth=np.array([0.6 - 0.012]), width=np.array([np.nan]))
    _, ok = jaw_check(depth, K, g, gripper)
    assert ok[0] == feasible


def _bar_grasp_with(obstacle: trimesh.Trimesh, gripper: GripperSpec, elevation: float = 0.0,
                    azimuth: float = 0.0, yaw: float = 0.0) -> tuple[bool, bool]:
    """Jaw-check a grasp across a low 3 x 4 cm bar at the origin (turned by ``yaw`` about the vertical) with a box
    ``obstacle`` beside it (camera 0.6 m away).

    Returns:
        (feasible, palm_meets_obstacle): the check's answer, and the known one, from the geometry alone: whether
        the palm box (the physics hand's) meets the obstacle at the grasp or on the 5 cm approach to it (along the
        camera axis, as the physics check executes a planar grasp).
    """
    cfg = CameraConfig(width=640, height=480, fx=525.0, fy=525.0)
    bar = trimesh.creation.box(extents=(0.03, 0.04, 0.02))
    bar.apply_transform(trimesh.transformations.rotation_matrix(yaw, (0, 0, 1)))
    bar.apply_translation((0, 0, 0.01))
    T_world_cam = sphere_view(0.6, elevation, azimuth, 0.0)
    depth, _ = render_depth([(bar, 2), (obstacle, 3)], cfg.camera(T_world_cam))
    K = cfg.K
    c = T_world_cam[:3, :3].T @ (np.array([0, 0, 0.012]) - T_world_cam[:3, 3])  # grasp centre, camera frame
    g = PlanarGrasps(u=np.array([K[0, 0] * c[0] / c[2] + K[0, 2]]), v=np.array([K[1, 1] * c[1] / c[2] + K[1, 2]]),
                    angle=np.array([image_angle([math.cos(yaw), math.sin(yaw), 0], T_world_cam)]),
                    depth=np.array([c[2]]), width=np.array([np.nan]))  # closing across the bar's 3 cm side
    _, ok = jaw_check(depth, K, g, gripper)
    T_world_grasp = T_world_cam @ planar_grasp_pose(g.u[0], g.v[0], g.angle[0], g.depth[0], K)
    ext, cen = gripper.collision_boxes()
    grid = np.stack(np.meshgrid(*[np.linspace(-0.5, 0.5, 21)] * 3, indexing="ij"), -1).reshape(-1, 3)
    palm = cen[2] + grid * ext[2]  # the palm box, gripper frame
    swept = np.concatenate([palm - [0.0, 0.0, back] for back in np.linspace(0.0, 0.05, 26)])
    pts = swept @ T_world_grasp[:3, :3].T + T_world_grasp[:3, 3]
    lo, hi = obstacle.bounds
    meets = bool(np.all((pts > lo) & (pts < hi), axis=1).any())
    return bool(ok[0]), meets


@pytest.mark.parametrize("y0, feasible", [(0.050, False), (0.062, True)])
def test_palm_sweep_sees_a_wall_at_the_palms_corner(gripper, y0, feasible):
    """A bin wall (1 cm thick, 8 cm tall) at 30 degrees to the closing axis, its face 5.0 cm from the grasp centre,
    clips the palm's corner (which reaches 5.2 cm) by 2 mm, clear of the fingers' lines: the footprint projected at
    the grasp depth (the check before 2026-12-24) passed it, as it did in the bin benchmark; 6.2 cm away it clears
    the palm and its 4 mm clearance."""
    wall = trimesh.creation.box(extents=(0.3, 0.01, 0.08))
    wall.apply_translation((0.0, y0 + 0.005, 0.04))
    ok, meets = _bar_grasp_with(wall, gripper, yaw=math.radians(30))
    assert meets == (not feasible)
    assert ok == feasible


def test_palm_sweep_sees_a_thin_rod_between_the_old_samples(gripper):
    """A 5 mm rod inside the palm's footprint, clear of the fingers' lines: the 13 x 5 samples before 2026-12-24
    (1.5 cm apart across the palm) passed beside it; the check samples every 4 mm now."""
    rod = trimesh.creation.box(extents=(0.005, 0.005, 0.08))
    rod.apply_translation((0.0303, 0.0225, 0.04))
    ok, meets = _bar_grasp_with(rod, gripper)
    assert meets and not ok


def test_sample_line_nearest_pixel_lookup():
    """Nearest pixel rounded half to even, ``fill`` off the image and at non-finite coordinates, float64 out (an exact
    fill), the same on a non-contiguous view; a bool mask reads as 0 / 1."""
    from models.planning.image_sampler import _sample_line

    img = np.arange(12, dtype=np.float32).reshape(3, 4)  # value = 4 v + u
    u = np.array([0.0, 1.5, 2.5, 3.4, -0.6, 4.0, np.nan, np.inf, 1e30, 0.4])
    v = np.array([0.0, 0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.5])
    out = _sample_line(img, u, v, 0.1)
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, [0.0, 2.0, 6.0, 11.0, 0.1, 0.1, 0.1, 0.1, 0.1, 0.0])  # -0.5 rounds to -0: row 0
    np.testing.assert_array_equal(_sample_line(np.asfortranarray(img), u, v, 0.1), out)
    wide = np.zeros((3, 8), np.float32)
    wide[:, ::2] = img
    np.testing.assert_array_equal(_sample_line(wide[:, ::2], u, v, 0.1), out)  # a strided view
    mask = img > 5
    np.testing.assert_array_equal(_sample_line(mask, u[:4], v[:4], 0.0), [0.0, 0.0, 1.0, 1.0])


def test_compiled_palm_sweep_rounds_half_to_even():
    """One column point projecting exactly onto u = 160.5: the compiled loop reads pixel 160 (np.rint, as the array
    version), not 161."""
    from models.planning.image_sampler import _compiled_palm_sweep

    f = np.float32
    one, zero = np.ones(1, f), np.zeros(1, f)
    k = np.array([500.0, 0.0, 500.0, 160.5, 120.0], f)  # fx, skew, fy, cx, cy
    for blocked, hit in ((160, True), (161, False)):
        img = np.full((240, 320), np.inf, f)
        img[:, blocked] = 0.1
        got = _compiled_palm_sweep()(img, zero, zero, zero, zero, one, zero, np.array([0.6]), np.array([0.0, 0.05]),
                                     k, f(0.004))
        assert got.tolist() == [hit]


def test_compiled_palm_sweep_matches_the_array_version(gripper):
    """The compiled palm sweep (first blocked point ends a grasp's test) gives the array version's answer, grasp for
    grasp, on blocks at random depths, grasps partly off the image and a skewed, asymmetric K (about 8% blocked)."""
    from models.planning.image_sampler import _palm_sweep_hits, _palm_sweep_hits_numpy

    rng = np.random.default_rng(5)
    cfg, blocked, total = ImageSamplerConfig(), 0, 0
    for _ in range(6):
        img = np.full((240, 320), np.inf, np.float32)
        for _ in range(rng.integers(1, 6)):
            u0, v0 = rng.integers(0, 320), rng.integers(0, 240)
            img[v0:v0 + rng.integers(2, 40), u0:u0 + rng.integers(2, 40)] = rng.uniform(0.4, 0.8)
        n = 400
        g = PlanarGrasps(u=rng.uniform(-20, 340, n), v=rng.uniform(-20, 260, n),
                         angle=rng.uniform(-math.pi, math.pi, n), depth=rng.uniform(0.3, 0.9, n),
                         width=np.full(n, np.nan))
        K = np.array([[rng.uniform(200, 300), rng.uniform(-2, 2), 160.0], [0, rng.uniform(200, 300), 120.0], [0, 0, 1]])
        fast = _palm_sweep_hits(img, K, g, gripper, cfg)
        np.testing.assert_array_equal(fast, _palm_sweep_hits_numpy(img, K, g, gripper, cfg))
        blocked, total = blocked + int(fast.sum()), total + n
    assert 0.02 < blocked / total < 0.5  # both answers occur
    assert _palm_sweep_hits(img, K, g[:0], gripper, cfg).shape == (0,)


def test_sampler_config_rejects_a_bad_sweep():
    for bad in ({"approach_offset": -0.01}, {"palm_spacing": 0.0}, {"sweep_levels": 1}):
        with pytest.raises(ValueError, match="approach_offset >= 0"):
            ImageSamplerConfig(**bad)


def test_fingertip_cap_keeps_tips_above_the_table(gripper):
    plane = Plane(normal=np.array([0.0, 0.0, -1.0]), offset=0.7, inlier_fraction=1.0)
    K = np.array([[500.0, 0, 160], [0, 500.0, 120], [0, 0, 1]])
    cap = fingertip_depth_cap(np.array([[160.0, 120.0]]), np.array([0.3]), K, plane, gripper, ImageSamplerConfig())
    assert cap[0] == pytest.approx(0.7 - gripper.tip_z - ImageSamplerConfig().table_clearance)


def test_no_pairs_on_a_box_wider_than_the_gripper(rng):
    gripper = GripperSpec(max_opening=0.02)
    depth, K, _, _, _ = box_scene(size=(0.05, 0.07, 0.04))
    seg = segment_object(depth, K, rng)
    assert len(sample_image_antipodal_grasps(depth, K, seg.mask, gripper, rng, plane=seg.plane)) == 0


def test_skewed_intrinsics_use_the_one_back_projection():
    """With a skew term the sampler's plane heights and fingertip rays agree with dataset_gen.camera's points."""
    rng = np.random.default_rng(5)
    depth = rng.uniform(0.5, 0.7, (24, 32)).astype(np.float32)
    K = np.array([[300.0, 12.0, 15.5], [0.0, 310.0, 11.5], [0.0, 0.0, 1.0]])
    plane = Plane(normal=np.array([0.1, -0.2, -1.0]) / np.linalg.norm([0.1, -0.2, -1.0]), offset=0.6,
                  inlier_fraction=1.0)
    heights = plane_heights(depth, K, plane)
    points = depth_to_points(depth, K).astype(np.float64)  # row-major: every pixel, all valid
    np.testing.assert_allclose(heights.reshape(-1), plane.height(points), atol=2e-6)
    # the fingertip cap moves the grasp centre along the pixel's skewed ray (x/z, y/z, 1) of dataset_gen.camera
    gripper, cfg = GripperSpec(), ImageSamplerConfig()
    centre, angle = np.array([[20.0, 5.0]]), np.array([0.3])
    ray = np.array([*back_project(20.0, 5.0, K), 1.0])
    axis = np.array([math.cos(0.3), math.sin(0.3), 0.0])
    n = plane.normal
    rest = plane.offset - abs(axis @ n) * gripper.max_opening / 2 + gripper.tip_z * n[2] - cfg.table_clearance
    cap = fingertip_depth_cap(centre, angle, K, plane, gripper, cfg)
    assert cap[0] == pytest.approx(rest / -(ray @ n), rel=1e-12)
