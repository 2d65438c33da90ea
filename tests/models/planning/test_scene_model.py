"""Scene model (issue 31): support plane with a gravity prior, bin walls, a border arm, holes, fx != fy, point clouds.

Scenes are boxes rendered by ``dataset_gen.observe.render`` (segment ids: 2 the object, 50 bin walls or the arm,
51 the bin floor, 1 the table); both learned policies are the shipped models of ``pretrained/``.
"""

from __future__ import annotations

import dataclasses
import math
import re

import cv2
import numpy as np
import pytest
import trimesh

from dataset_gen.camera import depth_to_points, project
from dataset_gen.config import ConfigError, from_dict
from dataset_gen.gripper import GripperSpec
from dataset_gen.observe.render import CameraConfig, render_depth, sphere_view
from models.planning.planner import GraspPlanner, PlannerConfig, PlanningError
from models.planning.scene_model import (
    SceneClass,
    SceneModelConfig,
    build_scene_model,
    cloud_image,
    fill_unknown,
    fit_support_plane,
    inpaint_holes,
)
from models.planning.segmentation import segment_objects
from models.planning.table import SegmentationConfig
from models.sixdof.collision import CollisionCheckConfig

WALL, FLOOR, OBJECT = 50, 51, 2
PLAIN = PlannerConfig(scene=SceneModelConfig(enabled=False))


def box(size, centre, yaw=0.0):
    T = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = centre
    return trimesh.creation.box(extents=size, transform=T)


def bar(thick, start, end):
    """A bar of square section from 3-D point ``start`` to ``end`` (an arm), world frame, m."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    x = (end - start) / np.linalg.norm(end - start)
    z = np.array([0.0, 0.0, 1.0]) - x[2] * x
    z /= np.linalg.norm(z)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, (start + end) / 2
    return trimesh.creation.box(extents=(np.linalg.norm(end - start), thick, thick), transform=T)


def bin_meshes(inner=(0.36, 0.28), height=0.12, wall=0.01, floor=0.01):
    """A bin on the table: a 1 cm floor (id 51) and four 12 cm walls (id 50)."""
    ix, iy = inner
    ox, oy = ix + 2 * wall, iy + 2 * wall
    walls = [box((wall, oy, height), (sx * (ix + wall) / 2, 0, height / 2)) for sx in (-1, 1)]
    walls += [box((ix, wall, height), (0, sy * (iy + wall) / 2, height / 2)) for sy in (-1, 1)]
    return [(box((ox, oy, floor), (0, 0, floor / 2)), FLOOR)] + [(w, WALL) for w in walls]


def render(objects, structure=(), *, radius=0.8, elevation=0.0, fx=262.5, fy=262.5):
    """320 x 240 depth of ``objects`` (id 2, 3, ...) and ``structure`` ((mesh, id) pairs): depth, K, seg."""
    cfg = CameraConfig(width=320, height=240, fx=fx, fy=fy)
    meshes = [(m, OBJECT + i) for i, m in enumerate(objects)] + list(structure)
    depth, seg = render_depth(meshes, cfg.camera(sphere_view(radius, elevation, 0.0, 0.0, target=(0.0, 0.0, 0.0))))
    return depth, cfg.K, seg


IN_BIN = box((0.04, 0.06, 0.05), (0.05, 0.02, 0.035), 0.4)  # standing on the bin floor


@pytest.fixture(scope="module")
def bin_scene():
    return render([IN_BIN], bin_meshes())


@pytest.fixture(scope="module")
def skewed_bin():
    """The bin seen 11 degrees off vertical by a camera with fx != fy."""
    return render([IN_BIN], bin_meshes(), elevation=0.2, fx=300.0, fy=240.0)


@pytest.fixture(scope="module")
def arm_scene():
    """A box on the table and an arm-like bar entering from the image border, 4-25 cm above the table."""
    return render([box((0.04, 0.06, 0.05), (0.0, 0.03, 0.025))], [(bar(0.07, (0.7, -0.05, 0.3), (0.055, 0.03, 0.1)),
                                                                    WALL)])


@pytest.fixture(scope="module")
def planners():
    return {mode: GraspPlanner.pretrained(mode) for mode in ("planar", "6dof")}


def centre_ids(g, seg):
    """(N,) segment id under each grasp centre pixel."""
    h, w = seg.shape
    return seg[np.clip(np.rint(g.v).astype(int), 0, h - 1), np.clip(np.rint(g.u).astype(int), 0, w - 1)]


def distance_to(points, g):
    """(N,) distance of each grasp pose's centre to the nearest of ``points``, m (a planar grasp's centre lies up
    to 35 mm below the top it was sampled on: ``ImageSamplerConfig.max_depth_offset``)."""
    return np.min(np.linalg.norm(points[None] - g.pose[:, None, :3, 3], axis=2), axis=1)


# ------------------------------------------------------------------------------------------------ pure parts
def test_support_plane_follows_the_gravity_prior(rng):
    """A wall facing the camera with twice the points of the floor: the prior picks the floor, no prior the wall."""
    wall = np.stack([rng.uniform(-0.5, 0.5, 2000), rng.uniform(-0.3, 0.3, 2000), np.full(2000, 1.0)], 1)
    floor = np.stack([rng.uniform(-0.5, 0.5, 1000), np.full(1000, 0.3), rng.uniform(0.4, 1.0, 1000)], 1)
    pts = np.concatenate([wall, floor])
    seg = SegmentationConfig(min_plane_inliers=0.2)
    p = fit_support_plane(pts, rng, seg, SceneModelConfig(up=(0.0, -1.0, 0.0), max_tilt_deg=30.0))
    assert np.allclose(p.normal, [0, -1, 0], atol=1e-3) and p.offset == pytest.approx(0.3, abs=1e-3)
    p = fit_support_plane(pts, rng, seg, SceneModelConfig(up=(0.0, 0.0, -1.0), max_tilt_deg=30.0))
    assert np.allclose(p.normal, [0, 0, -1], atol=1e-3) and p.offset == pytest.approx(1.0, abs=1e-3)
    assert fit_support_plane(wall, rng, seg, SceneModelConfig(up=(0.0, -1.0, 0.0), max_tilt_deg=30.0)) is None


def test_holes_are_filled_at_their_highest_boundary_and_out_of_range_stays_free():
    d = np.full((40, 60), 0.8, np.float32)
    d[10:30, 10:25] = 0.7  # a block 10 cm high
    d[10:30, 25:32] = 0.0  # a hole beside it (a shadow)
    d[:, 50:] = 0.0  # out of range at the border
    f = fill_unknown(d)
    assert np.all(f[10:30, 25:32] == np.float32(0.7))  # the block's height: not free
    assert np.all(f[:, 50:] == 0) and np.array_equal(f[d > 0], d[d > 0])
    s = inpaint_holes(d)
    assert np.all((s[10:30, 25:32] >= 0.7) & (s[10:30, 25:32] <= 0.8)) and np.all(s[:, 50:] == 0)
    assert s[20, 26] < s[20, 31]  # the surface continues from the block down to the table


def test_cloud_image_round_trips_a_depth_image(skewed_bin):
    d, K, _ = skewed_bin
    pts = depth_to_points(d, K)
    back, K2 = cloud_image(pts, K, d.shape)
    assert np.array_equal(K2, K) and np.allclose(back[d > 0], d[d > 0], atol=1e-6)
    virtual, Kv = cloud_image(pts)
    assert Kv[0, 0] == Kv[1, 1] and 240 / 1.2 < Kv[0, 0] < 300  # one pixel per ~1.1 point spacings
    assert (virtual > 0).mean() > 0.95 * (d > 0).mean()


def test_scene_config_is_typed_and_checked():
    cfg = from_dict(PlannerConfig, {"scene": {"up": [0.0, 0.0, -1.0], "table": [0, 0, -1, 0.7]}})
    assert cfg.scene.up == (0.0, 0.0, -1.0) and cfg.scene.table_plane().offset == pytest.approx(0.7)
    with pytest.raises(ConfigError):
        from_dict(PlannerConfig, {"scene": {"upp": [0, 0, -1]}})
    with pytest.raises(PlanningError, match="scene.up"):
        SceneModelConfig(up=(0.0, 0.0, 0.0))


# ------------------------------------------------------------------------------------------------ a bin
def test_bin_walls_are_a_container_and_the_box_an_object(bin_scene, rng):
    d, K, seg = bin_scene
    m = build_scene_model(d, K, rng)
    assert m.containers == 1 and len(m.areas) == 1
    assert m.support.offset == pytest.approx(0.79, abs=0.003)  # refitted to the bin floor, 1 cm above the table
    walls = seg == WALL
    assert (m.classes[walls] == SceneClass.CONTAINER).mean() > 0.97 and not (m.labels[walls] > 0).any()
    assert (m.labels[seg == OBJECT] > 0).mean() > 0.9
    assert np.all(np.isin(m.classes[seg == 1], [SceneClass.BELOW]))  # the table outside the bin


@pytest.mark.parametrize("mode", ["planar", "6dof"])
def test_bin_grasps_are_never_on_the_rim(bin_scene, planners, mode):
    d, K, seg = bin_scene
    g = planners[mode].plan(d, K, top_k=5)
    obj, walls = depth_to_points(d, K, seg == OBJECT), depth_to_points(d, K, seg == WALL)
    assert len(g) >= 3 and not np.any(centre_ids(g, seg) == WALL)
    assert np.all(distance_to(obj, g) < 0.035) and np.all(distance_to(walls, g) > 0.05)


def test_without_the_scene_model_the_bin_is_taken_for_an_object(bin_scene, rng):
    """The failure issue 31 reports, on the same scene: the plain table segmentation takes the bin (its walls, floor
    and the box inside) for one object. Until the jaw check asked for the grasp centre between the contacts
    (2026-12-24), the planar planner's grasps landed on its rim here; the segmentation still holds the walls."""
    d, K, seg = bin_scene
    s = segment_objects(d, K, rng, cfg=PLAIN.segmentation, scene=PLAIN.scene)
    assert len(s.areas) == 1 and (s.labels[seg == WALL] > 0).mean() > 0.9 and (s.labels[seg == OBJECT] > 0).all()


def test_a_tray_with_sloped_walls_is_a_container(rng):
    """pybullet_data's tray (59 x 61 cm, 13 cm, sloped walls) with a box on its floor: only the box is an object."""
    from dataset_gen.objects import pybullet_data_path

    tray = trimesh.load(pybullet_data_path() / "tray" / "tray_textured4.obj", force="mesh")
    tray.apply_scale(0.5)  # as tray.urdf scales it
    tray.apply_translation((0.0, -0.0127, -tray.bounds[0, 2]))
    d, K, seg = render([box((0.04, 0.06, 0.05), (0.05, 0.02, 0.035))], [(tray, WALL)], radius=1.1, elevation=0.2)
    m = build_scene_model(d, K, rng)
    assert m.containers == 1 and len(m.areas) == 1 and not (m.labels[seg == WALL] > 0).any()
    assert (m.labels[seg == OBJECT] > 0).mean() > 0.9


def test_a_bin_broken_apart_by_missing_pixels_is_still_a_container(rng):
    """A PhoXi-like sensor drops pixels at depth edges (in the bench's bins, most of a thin wall's top edge, which
    alone joined the walls to the floor): here every wall pixel touching another part goes missing, a gap of 1-2 px,
    so each wall and the floor are components of their own and none encloses the bin. Containers are looked for
    across missing pixels (before: none was found, and the walls were taken for objects)."""
    walls = [(m, WALL + 3 + k) for k, (m, _) in enumerate(bin_meshes()[1:])]  # ids 53-56, one per wall
    d, K, seg = render([IN_BIN], bin_meshes()[:1] + walls, elevation=0.2)
    d, k3 = d.copy(), np.ones((3, 3), np.uint8)
    for part in [FLOOR, OBJECT] + [i for _, i in walls]:  # every wall pixel next to another part goes missing
        near = cv2.dilate((seg == part).astype(np.uint8), k3).astype(bool)
        d[near & (seg >= WALL + 3) & (seg != part)] = 0.0
    m = build_scene_model(d, K, rng)
    wall = seg >= WALL + 3
    assert m.containers == 1
    assert not (m.labels[wall | (seg == FLOOR)] > 0).any()
    assert (m.labels[seg == OBJECT] > 0).mean() > 0.9


def test_a_ring_of_boxes_with_dropouts_on_a_table_is_no_container(rng):
    """The container search joins components across missing pixels: eight boxes in a ring on a table (30 x 30 cm), a
    PhoXi-like share of their edge pixels missing, stay eight objects and no container (their tops are not a rim
    round a low inside)."""
    from dataset_gen.observe.noise import NoiseConfig, apply_depth_noise

    ring = [box((0.05, 0.05, 0.06), (0.13 * math.cos(a), 0.13 * math.sin(a), 0.03), a)
            for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)]
    d, K, seg = render(ring, elevation=0.2)
    d = apply_depth_noise(d, NoiseConfig(dropout_prob=0.02, edge_dropout_prob=0.6), np.random.default_rng(3))
    m = build_scene_model(d, K, rng)
    assert m.containers == 0 and len(m.areas) == 8
    assert all((m.labels[(seg == OBJECT + i) & (d > 0)] > 0).mean() > 0.7 for i in range(8))  # 76-93 % of readings


@pytest.mark.parametrize("x0", [0.2, 0.205])
def test_an_object_level_with_the_trays_slope_is_not_taken_for_slope(rng, x0):
    """A 3.5 cm box at the foot of the tray's slope (which rises 1.54 m per m from x = 0.205 m), reaching into it:
    its top meets the slope level, so the wall growth runs onto it; its level top sets it apart (before: no object)."""
    from dataset_gen.objects import pybullet_data_path

    tray = trimesh.load(pybullet_data_path() / "tray" / "tray_textured4.obj", force="mesh")
    tray.apply_scale(0.5)
    tray.apply_translation((0.0, -0.0127, -tray.bounds[0, 2]))
    d, K, seg = render([box((0.065, 0.06, 0.035), (x0, 0.02, 0.0099 + 0.0175))], [(tray, WALL)], radius=1.1)
    m = build_scene_model(d, K, rng)
    assert m.containers == 1 and len(m.areas) == 1
    blob = m.labels > 0
    assert (blob[seg == OBJECT]).mean() > 0.9  # the box is found whole
    assert (seg[blob] == WALL).mean() < 0.25  # with a strip of the slope beside it (2 cm reach): 17-18 % here
    slope = (seg == WALL) & (m.heights > 0.015) & ~blob  # the tray above its floor, away from the box
    assert (m.classes[slope] == SceneClass.CONTAINER).mean() > 0.9


# ------------------------------------------------------------------------------------------------ a robot arm
def test_border_arm_is_robot(arm_scene, rng):
    d, K, seg = arm_scene
    m = build_scene_model(d, K, rng)
    arm = seg == WALL
    assert m.dropped_border == 1 and (m.classes[arm] == SceneClass.ROBOT).mean() > 0.97
    assert not (m.labels[arm] > 0).any() and (m.labels[seg == OBJECT] > 0).mean() > 0.9


@pytest.mark.parametrize("mode", ["planar", "6dof"])
def test_table_grasps_are_never_on_the_arm(arm_scene, planners, mode):
    d, K, seg = arm_scene
    g = planners[mode].plan(d, K, top_k=5)
    assert len(g) >= 2 and np.all(centre_ids(g, seg) == OBJECT)
    assert np.all(distance_to(depth_to_points(d, K, seg == OBJECT), g) < 0.035)


def test_an_arm_over_the_object_is_cut_off_at_the_depth_jump(rng):
    """The arm's end hangs 3.5 cm over the box: one component in the image, which the plain segmentation drops
    whole at the border; the scene model cuts it at the depth jump and keeps the box."""
    d, K, seg = render([box((0.04, 0.06, 0.05), (0.0, 0.03, 0.025))],
                       [(bar(0.07, (0.7, -0.05, 0.3), (0.03, 0.03, 0.12)), WALL)])
    with pytest.raises(PlanningError, match="nothing rises above"):
        GraspPlanner.random(config=PLAIN).plan(d, K)
    m = build_scene_model(d, K, rng)
    assert len(m.areas) == 1 and (m.labels[seg == OBJECT] > 0).mean() > 0.7 and not (m.labels[seg == WALL] > 0).any()


# ------------------------------------------------------------------------------------------------ a hole
def finger_pixels(g, K, gripper, open_margin=0.01):
    """(2 * 9, N, 2) pixels of both fingers' footprints (3 x 3 samples each) at the opening ``width + margin``."""
    out = []
    for side in (-1, 1):
        for a in np.linspace(-0.5, 0.5, 3) * gripper.finger_thickness:
            for b in np.linspace(-0.5, 0.5, 3) * gripper.finger_width:
                off = side * ((g.width + open_margin) / 2 + gripper.finger_thickness / 2) + a
                du = (off * np.cos(g.angle) - b * np.sin(g.angle)) * K[0, 0] / g.depth
                dv = (off * np.sin(g.angle) + b * np.cos(g.angle)) * K[1, 1] / g.depth
                out.append(np.stack([g.u + du, g.v + dv], axis=1))
    return np.asarray(out)


def test_no_finger_is_placed_in_a_hole_beside_the_object():
    d, K, seg = render([box((0.04, 0.06, 0.05), (0.0, 0.0, 0.025))], radius=0.6)
    vv, uu = np.nonzero(seg == OBJECT)
    hole = np.zeros(d.shape, bool)
    hole[vv.max() + 1: vv.max() + 1 + int(0.03 * K[1, 1] / 0.6), uu.min() - 3: uu.max() + 4] = True  # a 3 cm shadow
    d = np.where(hole, 0.0, d).astype(np.float32)

    def in_hole(planner):
        g = planner.plan(d, K)
        px = np.rint(finger_pixels(g, K, GripperSpec())).astype(int)
        return g, hole[np.clip(px[..., 1], 0, d.shape[0] - 1), np.clip(px[..., 0], 0, d.shape[1] - 1)].any(axis=0)

    const = lambda crops, depths: np.full(len(depths), 0.5)  # noqa: E731 - geometry alone decides
    g, hit = in_hole(GraspPlanner("planar", scorer=const, config=PlannerConfig(top_k=50)))
    assert len(g) >= 3 and not hit.any()
    _, hit = in_hole(GraspPlanner("planar", scorer=const, config=PlannerConfig(top_k=50, scene=PLAIN.scene)))
    assert hit.sum() >= 3  # missing pixels read as free space: fingers go into the shadow


# ------------------------------------------------------------------------------------------------ fx != fy, clouds
@pytest.mark.parametrize("mode", ["planar", "6dof"])
def test_fx_unlike_fy(skewed_bin, planners, mode):
    d, K, seg = skewed_bin
    g = planners[mode].plan(d, K, top_k=3)
    assert np.all(centre_ids(g, seg) == OBJECT) and np.all(distance_to(depth_to_points(d, K, seg == OBJECT), g) < 0.035)
    u, v = project(g.pose[:, :3, 3], K)
    assert np.allclose(u, g.u) and np.allclose(v, g.v)


def test_plan_cloud_grasps_the_object(skewed_bin, planners, rng):
    d, K, seg = skewed_bin
    pts = depth_to_points(d, K).astype(np.float64)
    cloud = np.concatenate([pts, np.full((50, 3), np.nan), np.zeros((50, 3))])[rng.permutation(len(pts) + 100)]
    obj, walls = depth_to_points(d, K, seg == OBJECT), depth_to_points(d, K, seg == WALL)
    g = planners["6dof"].plan_cloud(cloud, top_k=3)
    assert len(g) >= 1 and g.mode == "6dof" and np.all(np.diff(g.quality) <= 0)
    assert np.all(distance_to(obj, g) < 0.035) and np.all(distance_to(walls, g) > 0.05)
    with_k = planners["6dof"].plan_cloud(cloud, top_k=3, K=K, image_size=d.shape)
    assert np.all(distance_to(obj, with_k) < 0.02)
    assert np.allclose(project(with_k.pose[:, :3, 3], K)[0], with_k.u)


@pytest.mark.parametrize("points, match", [
    (np.zeros((100, 2)), r"expected an \(N, 3\) array"),
    (np.array([[0.0, 0.0, -0.5]] * 100), "behind the camera"),
    (np.array([[0.0, 0.0, 0.5]] * 10), "only 10 valid points"),
    (np.array([[0.0, 0.0, 700.0]] * 100), "millimetres"),
])
def test_plan_cloud_bad_input(planners, points, match):
    with pytest.raises(PlanningError, match=match):
        planners["6dof"].plan_cloud(points)


def test_plan_cloud_needs_the_6dof_policy(planners):
    with pytest.raises(PlanningError, match="needs the 6-DoF policy"):
        planners["planar"].plan_cloud(np.ones((100, 3)))


class _BehindFirst:
    """A stand-in 6-DoF sampler whose first call's grasps all lie behind the camera; later calls' on the points."""

    def __init__(self):
        self.calls = 0

    def sample(self, points, num_samples=200, rng=None, refine_steps=None):
        self.calls += 1
        T = np.repeat(np.eye(4)[None], num_samples, axis=0)
        T[:, :3, 3] = points[np.random.default_rng(rng).integers(0, len(points), num_samples)]
        if self.calls == 1:
            T[:, 2, 3] = -1.0
        return T, np.full(num_samples, 0.04), np.full(num_samples, 0.5)


def test_6dof_decodes_again_when_every_grasp_is_rejected(arm_scene):
    d, K, seg = arm_scene
    cfg = PlannerConfig(cloud_collision=False, table_clearance=-1.0)
    sampler = _BehindFirst()
    g = GraspPlanner("6dof", cloud_sampler=sampler, cloud_points=128, config=cfg).plan(d, K, top_k=2)
    assert sampler.calls == 2 and np.all(g.pose[:, 2, 3] > 0)
    with pytest.raises(PlanningError, match=r"none of 200 6-DoF grasp samples is clear .*: 200 lie behind the camera"):
        GraspPlanner("6dof", cloud_sampler=_BehindFirst(), cloud_points=128,
                     config=dataclasses.replace(cfg, retries_6dof=0)).plan(d, K, top_k=2)


class _WallOrBox:
    """A stand-in 6-DoF sampler proposing two top-down grasps: 6 cm down into a bin wall's rim (score 0.9: its palm
    meets the wall) and on the box's top (score 0.5)."""

    def __init__(self, rim, top):
        self.rim, self.top = rim, top

    def sample(self, points, num_samples=200, rng=None, refine_steps=None):
        T = np.repeat(np.eye(4)[None], 2, axis=0)
        T[0, :3, 3] = self.rim + [0.0, 0.0, 0.06]
        T[1, :3, 3] = self.top + [0.0, 0.0, 0.02]
        return T, np.full(2, 0.04), np.array([0.9, 0.5])


def test_6dof_grasps_are_checked_against_the_walls(bin_scene):
    d, K, seg = bin_scene
    walls, obj = depth_to_points(d, K, seg == WALL), depth_to_points(d, K, seg == OBJECT)
    sampler = _WallOrBox(walls[np.argmin(walls[:, 2])].astype(float), obj[np.argmin(obj[:, 2])].astype(float))
    cfg = PlannerConfig(top_k=1, collision_6dof=CollisionCheckConfig(shadow_margin=None))  # the points test alone
    planner = GraspPlanner("6dof", cloud_sampler=sampler, cloud_points=128, config=cfg)
    g = planner.plan(d, K)
    assert g.pose[0, 2, 3] == pytest.approx(sampler.top[2] + 0.02)  # the wall grasp collides with the wall points
    masked = planner.plan(d, K, seg == OBJECT)  # with a mask only the object's points are checked (as before)
    assert masked.pose[0, 2, 3] == pytest.approx(sampler.rim[2] + 0.06)


class _Counting(_WallOrBox):
    def __init__(self, rim, top):
        super().__init__(rim, top)
        self.calls = 0

    def sample(self, points, num_samples=200, rng=None, refine_steps=None):
        self.calls += 1
        return super().sample(points, num_samples, rng, refine_steps)


def test_6dof_walls_are_structure_with_their_own_margin(bin_scene):
    """The scene model's walls reach the 6-DoF check as structure, grown by ``structure_margin`` (the object's own
    points are not): a margin as wide as the bin rejects every grasp, and the error says the structure did; with a
    mask there is no structure."""
    d, K, seg = bin_scene
    walls, obj = depth_to_points(d, K, seg == WALL), depth_to_points(d, K, seg == OBJECT)
    sampler = _WallOrBox(walls[np.argmin(walls[:, 2])].astype(float), obj[np.argmin(obj[:, 2])].astype(float))
    wide = CollisionCheckConfig(shadow_margin=None, structure_margin=0.5)
    planner = GraspPlanner("6dof", cloud_sampler=sampler, cloud_points=128,
                           config=PlannerConfig(top_k=1, collision_6dof=wide, retries_6dof=0,
                                                structure_fallback_6dof=None))
    with pytest.raises(PlanningError, match=r"none of (\d+) 6-DoF grasp samples is clear") as err:
        planner.plan(d, K)
    n = int(re.search(r"none of (\d+)", str(err.value)).group(1))
    assert f"{n} go into the walls, the robot or other structure" in str(err.value)
    assert len(planner.plan(d, K, seg == OBJECT)) == 1


def test_6dof_structure_fallback_lowers_the_walls_margin_only_when_nothing_is_clear(bin_scene):
    """When the structure margin leaves no clear grasp, one more try at ``structure_fallback_6dof`` plans the box's
    top (the rim grasp still meets the wall's own points); where the first try finds a grasp, no fallback is tried;
    a fallback no lower than the margin is not tried either."""
    d, K, seg = bin_scene
    walls, obj = depth_to_points(d, K, seg == WALL), depth_to_points(d, K, seg == OBJECT)
    rim, top = walls[np.argmin(walls[:, 2])].astype(float), obj[np.argmin(obj[:, 2])].astype(float)
    wide = CollisionCheckConfig(shadow_margin=None, structure_margin=0.5)
    sampler = _Counting(rim, top)
    g = GraspPlanner("6dof", cloud_sampler=sampler, cloud_points=128,
                     config=PlannerConfig(top_k=1, collision_6dof=wide, retries_6dof=0)).plan(d, K)
    assert sampler.calls == 2 and g.pose[0, 2, 3] == pytest.approx(top[2] + 0.02)
    sampler = _Counting(rim, top)  # the default margin: the box's top is clear at once
    g = GraspPlanner("6dof", cloud_sampler=sampler, cloud_points=128,
                     config=PlannerConfig(top_k=1, collision_6dof=CollisionCheckConfig(shadow_margin=None),
                                          retries_6dof=0)).plan(d, K)
    assert sampler.calls == 1 and g.pose[0, 2, 3] == pytest.approx(top[2] + 0.02)
    sampler = _Counting(rim, top)
    g = GraspPlanner("6dof", cloud_sampler=sampler, cloud_points=128,
                     config=PlannerConfig(top_k=1, collision_6dof=wide, retries_6dof=1)).plan(d, K)
    assert sampler.calls == 3 and g.pose[0, 2, 3] == pytest.approx(top[2] + 0.02)  # the retry, then the fallback
    sampler = _Counting(rim, top)
    with pytest.raises(PlanningError, match="go into the walls") as err:
        GraspPlanner("6dof", cloud_sampler=sampler, cloud_points=128,
                     config=PlannerConfig(top_k=1, collision_6dof=wide, retries_6dof=1,
                                          structure_fallback_6dof=0.5)).plan(d, K)
    assert sampler.calls == 2 and "last try" not in str(err.value)  # a fallback equal to the margin: no try
    for bad in (-0.001, 0.6):
        with pytest.raises(ValueError, match="structure_fallback_6dof"):
            PlannerConfig(collision_6dof=wide, structure_fallback_6dof=bad)


def test_6dof_structure_fallback_only_when_the_structure_blocked_a_grasp(arm_scene):
    """Grasps that fail other tests alone (here: all behind the camera) get the retries, not the fallback."""
    d, K, seg = arm_scene

    class _Behind(_BehindFirst):
        def sample(self, points, num_samples=200, rng=None, refine_steps=None):
            self.calls += 1
            T = np.repeat(np.eye(4)[None], num_samples, axis=0)
            T[:, 2, 3] = -1.0
            return T, np.full(num_samples, 0.04), np.full(num_samples, 0.5)

    sampler = _Behind()
    with pytest.raises(PlanningError, match="lie behind the camera") as err:
        GraspPlanner("6dof", cloud_sampler=sampler, cloud_points=128, config=PlannerConfig()).plan(d, K)
    assert sampler.calls == 2 and "last try" not in str(err.value)


def test_6dof_structure_fallback_on_the_shipped_collision_aware_planner(bin_scene):
    """The shipped planner (VAE + evaluator, the collision-aware order): a structure margin as wide as the bin
    leaves nothing clear (its error says the last try was at the fallback's margin when that fails too); the
    fallback at 0 plans on the box."""
    d, K, seg = bin_scene
    wide = CollisionCheckConfig(structure_margin=0.3)
    none = GraspPlanner.pretrained("6dof", config=PlannerConfig(top_k=1, collision_6dof=wide,
                                                                 structure_fallback_6dof=None))
    with pytest.raises(PlanningError, match="go into the walls") as err:
        none.plan(d, K, rng=np.random.default_rng(0))
    assert "last try" not in str(err.value)
    fell = GraspPlanner.pretrained("6dof", config=PlannerConfig(top_k=1, collision_6dof=wide))
    g = fell.plan(d, K, rng=np.random.default_rng(0))
    assert centre_ids(g, seg)[0] == OBJECT or distance_to(depth_to_points(d, K, seg == OBJECT), g)[0] < 0.015
    tight = GraspPlanner.pretrained("6dof", config=PlannerConfig(top_k=1, collision_6dof=wide,
                                                                  structure_fallback_6dof=0.25))
    with pytest.raises(PlanningError, match=r"last try with the structure margin at 250 mm instead of 300"):
        tight.plan(d, K, rng=np.random.default_rng(0))


# ------------------------------------------------------------------------------------------------ precedence
def test_a_mask_or_roi_plans_as_before(bin_scene, arm_scene):
    """With a mask or an ROI the scene model is not used: the grasps are the plain planner's, byte for byte."""
    scene, plain = GraspPlanner.random(), GraspPlanner.random(config=PLAIN)
    d, K, seg = bin_scene
    a, b = scene.plan(d, K, seg == OBJECT, top_k=5), plain.plan(d, K, seg == OBJECT, top_k=5)
    assert len(a) == 5 and a.to_dicts() == b.to_dicts()
    d, K, seg = arm_scene
    vv, uu = np.nonzero(seg == OBJECT)
    roi = (uu.min() - 10, vv.min() - 10, uu.max() + 10, vv.max() + 10)
    a, b = scene.plan(d, K, top_k=5, roi=roi), plain.plan(d, K, top_k=5, roi=roi)
    assert len(a) >= 1 and a.to_dicts() == b.to_dicts()


def test_blocked_message_lists_the_tests_that_blocked_any_grasp_in_order():
    from models.planning.plan6dof import blocked_message

    assert blocked_message({"shadow": 3, "table": 2, "points": 0, "unscored": 1}) == (
        "2 reach below the table plane, 3 go into space the depth image hides (behind a surface, or a hole, which "
        "counts as occupied), 1 have no score (NaN from the sampler)")
    assert blocked_message({}) == "none is blocked by a collision test"
