"""A trained tiny 6-DoF sampler plans collision-free grasps on a synthetic box scene (GraspSampler6DoF.plan)."""

import numpy as np
import pytest

import train as train_cli
from dataset_gen.gripper import GripperSpec
from dataset_gen.job.storage import open_dataset
from models.planning.planner import boxes_clear_of_points
from models.sixdof.collision import CollisionCheckConfig, collision_free
from models.sixdof.sampler import GraspSampler6DoF, PlanConfig, Scene
from tests.models.synth_cloud import make_synthetic_dataset, one_thread  # noqa: F401 (autouse fixture)

TRAIN = ["trainer.max_epochs=30", "trainer.batch_size=8"]  # ~20 s per model on one core


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """The tiny VAE and evaluator configs trained (seconds) on the synthetic box/cylinder dataset."""
    tmp = tmp_path_factory.mktemp("plan")
    root = make_synthetic_dataset(tmp / "data", num_points=256)
    ckpt = {}
    for kind in ("vae", "evaluator"):
        rc = train_cli.main(["--config", f"configs/train/{kind}_tiny.yaml", f"data.root={root}", f"out={tmp / kind}",
                             *TRAIN])
        assert rc == 0
        ckpt[kind] = tmp / kind / "checkpoints" / "best.ckpt"
    return GraspSampler6DoF.from_checkpoints(ckpt["vae"], ckpt["evaluator"]), root


def _scene(root, index, row):
    """A synthetic view (object ``index`` on a table, world z = 0): cloud (P, 3), table normal and offset (camera)."""
    ds = open_dataset(root)
    d = ds.read(next(s for s in ds.shards("cloud") if s.object_index == index))
    T_cam_world = np.linalg.inv(d["T_world_cam"][row])
    normal = T_cam_world[:3, :3] @ np.array([0.0, 0.0, 1.0])
    return d["points"][row].astype(np.float64), normal, -float(normal @ T_cam_world[:3, 3])


def _table_corners_clear(T, gripper, normal, offset, sweep):
    """Independent check: every corner of the fully open boxes, at the grasp and at the pregrasp, above the table."""
    ext, cen = gripper.collision_boxes(gripper.max_opening)
    signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], dtype=float)
    corners = (cen[:, None] + 0.5 * ext[:, None] * signs[None]).reshape(-1, 3)
    out = []
    for Ti in T:
        for back in (0.0, sweep):
            p = (corners - [0, 0, back]) @ Ti[:3, :3].T + Ti[:3, 3]
            out.append(np.all(p @ normal + offset >= -1e-9))
    return np.array(out).reshape(len(T), 2).all(1)


def test_tiny_sampler_plans_a_collision_free_grasp_on_a_box_scene(trained):
    sampler, root = trained
    pts, normal, offset = _scene(root, 0, 2)  # the 4 x 6 x 10 cm box standing on the table
    assert np.all(pts @ normal + offset > -0.002)  # the scene is consistent: the box stands on the plane
    gripper = GripperSpec()
    cfg = PlanConfig(num_decode=400, refine_top_k=10, refine_steps=10)
    res = sampler.plan(pts, cfg, rng=0, scene=Scene(points=pts, plane_normal=normal, plane_offset=offset),
                       gripper=gripper)
    assert len(res.T_cam_grasp) >= 1 and res.num_clear_decoded == len(res.T_cam_grasp)
    assert res.num_decoded == 400 and res.num_refined == min(10, res.num_clear_decoded)
    assert res.num_clear_refined == res.num_refined  # refinement kept every refined grasp clear
    assert np.all(np.diff(res.score) <= 0) and np.all((res.score >= 0) & (res.score <= 1))
    best = res.T_cam_grasp[:1]
    # independent checks of the best grasp: no observed point in its fully open boxes (old planner helper) nor on
    # the approach, and no box corner below the table
    assert boxes_clear_of_points(best, np.zeros(1), gripper, pts, open_margin=1.0)[0]
    assert collision_free(best, res.width[:1], gripper, CollisionCheckConfig(), points=pts)[0]
    assert _table_corners_clear(res.T_cam_grasp, gripper, normal, offset, 0.05).all()
    assert np.linalg.norm(best[0, :3, 3] - pts.mean(0)) < 0.15  # it is a grasp on the box, not far away
    again = sampler.plan(pts, cfg, rng=0, scene=Scene(points=pts, plane_normal=normal, plane_offset=offset),
                         gripper=gripper)
    assert np.array_equal(again.T_cam_grasp, res.T_cam_grasp)  # seeded


def test_refinement_in_the_plan_never_adds_a_collision(trained):
    """Refining every clear sample (top_k = all) on a fixed seed: the count of colliding grasps does not grow."""
    sampler, root = trained
    pts, normal, offset = _scene(root, 5, 0)  # a cylinder on the table
    scene = Scene(points=pts, plane_normal=normal, plane_offset=offset)
    plain = sampler.plan(pts, PlanConfig(num_decode=120, refine_top_k=120, refine_steps=0), rng=3, scene=scene)
    refined = sampler.plan(pts, PlanConfig(num_decode=120, refine_top_k=120, refine_steps=10), rng=3, scene=scene)
    assert refined.num_clear_decoded == plain.num_clear_decoded > 10  # same decoded samples, many clear
    assert refined.num_clear_refined == refined.num_refined == plain.num_clear_decoded
    ok = collision_free(refined.T_cam_grasp, refined.width, GripperSpec(), CollisionCheckConfig(), points=pts,
                        plane_normal=normal, plane_offset=offset)
    assert ok.all()
    assert np.sort(refined.score_before).sum() <= np.sort(refined.score).sum() + 1e-6  # keep_best: scores rise


def test_batched_proposals_and_refinement_equal_one_cloud_at_a_time(trained):
    """propose_many / finish_many (the planner's clutter path) give each cloud what propose / finish give it."""
    sampler, root = trained
    scenes = [_scene(root, i, r) for i, r in ((0, 2), (5, 0))]
    clouds = [s[0] for s in scenes]
    sc = [Scene(points=np.concatenate(clouds) if i == 0 else None, plane_normal=n, plane_offset=o)
          for i, (_, n, o) in enumerate(scenes)]
    cfgs = [PlanConfig(num_decode=n) for n in (150, 90)]
    many = sampler.propose_many(clouds, cfgs, [4, 9], sc)
    one = [sampler.propose(c, f, r, scene=s) for c, f, r, s in zip(clouds, cfgs, [4, 9], sc)]
    for a, b in zip(many, one):
        assert len(a.T) == len(b.T) > 3 and a.num_decoded == b.num_decoded
        assert np.allclose(a.T, b.T) and np.allclose(a.score, b.score, atol=1e-5)
    shares = [3, 4]
    done = sampler.finish_many(many, shares)
    alone = [sampler.finish(p, k) for p, k in zip(one, shares)]
    for a, b, k in zip(done, alone, shares):
        assert a.num_refined == b.num_refined == k and a.num_clear_refined == b.num_clear_refined == k
        assert np.allclose(a.T_cam_grasp, b.T_cam_grasp, atol=1e-4) and np.allclose(a.score, b.score, atol=1e-4)
        assert a.refined.sum() == k
    with pytest.raises(ValueError, match="one cfg, rng and scene per cloud"):
        sampler.propose_many(clouds, cfgs[:1], [4, 9], sc)


def test_plan_config_rejects_bad_counts():
    with pytest.raises(ValueError, match="num_decode"):
        PlanConfig(num_decode=0)


def test_scene_on_table_puts_the_plane_under_the_resting_object():
    from scipy.spatial.transform import Rotation

    from models.sixdof.sampler import Scene

    T_table_obj = np.eye(4)
    T_table_obj[:3, :3] = Rotation.from_euler("x", 90, degrees=True).as_matrix()
    T_table_obj[2, 3] = 0.05  # object origin 5 cm above the table
    T_cam_obj = np.eye(4)
    T_cam_obj[:3, :3] = Rotation.from_euler("zyx", [30, -20, 140], degrees=True).as_matrix()
    T_cam_obj[:3, 3] = [0.02, -0.01, 0.7]
    sc = Scene.on_table(np.zeros((5, 3)), T_cam_obj, T_table_obj)
    T_cam_table = T_cam_obj @ np.linalg.inv(T_table_obj)
    on_table = (T_cam_table @ np.array([[0.1, -0.2, 0, 1], [-0.3, 0.05, 0, 1]]).T).T[:, :3]
    assert np.allclose(on_table @ sc.plane_normal + sc.plane_offset, 0, atol=1e-12)
    assert np.isclose(T_cam_obj[:3, 3] @ sc.plane_normal + sc.plane_offset, 0.05)  # the object is above it
    assert np.isclose(np.linalg.norm(sc.plane_normal), 1.0) and sc.points.shape == (5, 3)


def test_a_proposal_with_no_clear_grasp_counts_what_blocked_them(trained):
    """The collision-aware order keeps only clear grasps; when none is, the proposal says which tests blocked the
    decoded ones (the planner's error reads them). A table plane 1 m towards the camera blocks all of them."""
    sampler, root = trained
    pts, normal, offset = _scene(root, 0, 2)
    cfg = PlanConfig(num_decode=50, refine_top_k=5, refine_steps=0)
    fine = sampler.propose(pts, cfg, rng=0, scene=Scene(points=pts, plane_normal=normal, plane_offset=offset),
                           gripper=GripperSpec())
    assert len(fine.T) > 0 and fine.blocked == {}
    high = sampler.propose(pts, cfg, rng=0, scene=Scene(points=pts, plane_normal=normal, plane_offset=offset - 1.0),
                           gripper=GripperSpec())
    assert len(high.T) == 0 and high.blocked["table"] == 50 and set(high.blocked) == {"table", "points"}


def test_a_view_rotation_is_the_rotated_cloud_planned_and_rotated_back(trained):
    """``views``: the networks see the cloud rotated by V, the grasps come back in the camera frame and the
    collision tests run there. That is exactly planning on the cloud rotated by V (about the camera origin), with
    the scene rotated with it (the table plane (n, o) becomes (V n, o)), and rotating the grasps back by V^T: the
    same latents, clear sets, scores and refinements. Also with fewer evaluator than VAE points (the two centroids
    then differ, and their offset is rotated too)."""
    from scipy.spatial.transform import Rotation

    base, root = trained
    pts, normal, offset = _scene(root, 0, 2)
    V = Rotation.from_euler("xyz", [30.0, -20.0, 50.0], degrees=True).as_matrix()
    back = np.eye(4)
    back[:3, :3] = V.T
    cfg = PlanConfig(num_decode=60, refine_top_k=5, refine_steps=5)
    fewer = GraspSampler6DoF(base.vae, base.evaluator, vae_points=base.vae_points,
                             evaluator_points=base.vae_points // 2, min_points=base.min_points, refine=base.refine,
                             min_width=base.min_width, max_width=base.max_width)
    for sampler in (base, fewer):
        here = Scene(points=pts, plane_normal=normal, plane_offset=offset)
        there = Scene(points=pts @ V.T, plane_normal=V @ normal, plane_offset=offset)
        a = sampler.propose_many([pts], [cfg], [0], [here], gripper=GripperSpec(), views=[V])[0]
        b = sampler.propose_many([pts @ V.T], [cfg], [0], [there], gripper=GripperSpec())[0]
        assert 5 <= len(a.T) < 60 and len(a.T) == len(b.T)  # the table blocks some: the clear sets are compared
        assert np.allclose(a.score, b.score, atol=1e-5)
        assert np.allclose(a.T, back @ b.T, atol=1e-5)
        ra, rb = sampler.finish(a, 5), sampler.finish(b, 5)
        assert ra.num_refined == 5 and ra.num_clear_refined == rb.num_clear_refined
        assert np.allclose(ra.score, rb.score, atol=1e-5)
        assert np.allclose(ra.T_cam_grasp, back @ rb.T_cam_grasp, atol=1e-4)
        plain = sampler.propose_many([pts], [cfg], [0], [here], gripper=GripperSpec())[0]
        assert len(plain.T) != len(a.T) or not np.allclose(plain.T, a.T, atol=1e-3)  # the view changes proposals
    with pytest.raises(ValueError, match="one view per cloud"):
        base.propose_many([pts], [cfg], [0], [here], views=[V, V])


class _Spy:
    """The trained sampler, recording the views each ``propose_many`` call hands it."""

    def __init__(self, sampler):
        self.sampler, self.views = sampler, []

    def __getattr__(self, name):
        return getattr(self.sampler, name)

    def propose_many(self, *args, views=None, **kw):
        self.views.append(views)
        return self.sampler.propose_many(*args, views=views, **kw)


def test_the_planner_shows_an_oblique_table_upright_and_an_upright_one_as_it_is(trained):
    """A box on a table seen 40 degrees off vertical: the planner hands the networks the rotation that takes the
    table's normal (towards the camera) to the camera's -z; seen 5 degrees off vertical, or with
    ``upright_view_6dof: null``, none. When every grasp is blocked, the error counts the test that blocked them."""
    import math

    import trimesh

    from dataset_gen.observe.render import CameraConfig, render_depth, sphere_view
    from models.planning.planner import GraspPlanner, PlannerConfig, PlanningError

    sampler, _ = trained
    box = trimesh.creation.box(extents=(0.04, 0.06, 0.10), transform=trimesh.transformations.translation_matrix(
        (0.0, 0.0, 0.05)))
    table = trimesh.creation.box(extents=(1.5, 1.5, 0.01), transform=trimesh.transformations.translation_matrix(
        (0.0, 0.0, -0.005)))
    cam = CameraConfig(width=320, height=240, fx=262.5, fy=262.5)
    for elevation, setting, rotated in ((40.0, 0.2618, True), (5.0, 0.2618, False), (40.0, None, False)):
        T_world_cam = sphere_view(0.8, math.radians(elevation), 0.3, 0.0, target=(0.0, 0.0, 0.05))
        depth, _ = render_depth([(box, 2), (table, 50)], cam.camera(T_world_cam))
        spy = _Spy(sampler)
        planner = GraspPlanner("6dof", cloud_sampler=spy, cloud_points=sampler.vae_points,
                               config=PlannerConfig(upright_view_6dof=setting))
        try:  # the tiny models may find no clear grasp here; the views are handed over first
            planner.plan(depth, cam.K, top_k=1, rng=np.random.default_rng(0))
        except PlanningError:
            pass
        views = spy.views[0]
        if not rotated:
            assert all(v is None for v in views)
            continue
        up_cam = np.linalg.inv(T_world_cam)[:3, :3] @ [0.0, 0.0, 1.0]  # the table's normal, camera frame
        assert views and all(v is not None and np.degrees(np.arccos(min(1.0, -(v @ up_cam)[2]))) < 2.0
                                 for v in views), views
    blocked = GraspPlanner("6dof", cloud_sampler=sampler, cloud_points=sampler.vae_points,
                           config=PlannerConfig(table_clearance=1.0, num_samples_6dof=50))
    with pytest.raises(PlanningError, match=r"none of 100 6-DoF grasp samples is clear .*: 100 reach below the "
                                            r"table plane"):
        blocked.plan(depth, cam.K, top_k=1, rng=np.random.default_rng(0))
