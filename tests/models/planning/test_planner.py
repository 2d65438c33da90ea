"""Grasp planner: CEM on a known function, planar planning with stand-in and real GQ-CNNs, the bad-input contract,
6-DoF helpers (pose projection, table clearance) with a stand-in sampler."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from dataset_gen.observe.views import crop_grasps, planar_grasp_pose
from models.planning.cem import CEMConfig, cem_maximize, fit_gmm, sample_gmm
from models.planning.image_sampler import ImageSamplerConfig, Plane
from models.planning.planner import (
    CropSpec,
    GraspPlanner,
    PlannerConfig,
    PlanningError,
    boxes_clear_of_plane,
    boxes_clear_of_points,
    gqcnn_scorer,
    project_poses,
    select_top_k,
)
from tests.models.planning.test_image_sampler import angle_diff, box_scene, image_angle
from tests.models.synth_image import SYNTH_DATASET_INFO, gqcnn_rebuild


def _save_module_checkpoint(module, path) -> None:
    """What Lightning writes: the module's state_dict plus the graspq metadata of its on_save_checkpoint (a cloud
    module not trained on a dataset records a synthetic one)."""
    if getattr(module, "dataset_info", "n/a") is None:
        module.dataset_info = SYNTH_DATASET_INFO
    ckpt = {"state_dict": module.state_dict()}
    module.on_save_checkpoint(ckpt)
    torch.save(ckpt, path)


def write_gqcnn_checkpoint(path, seed: int = 0):
    """A randomly initialised GQ-CNN (default layers, narrow heads) saved by the real training module."""
    from dataset_gen.config import to_dict
    from models.gqcnn.net import GQCNN, GQCNNConfig
    from models.gqcnn.train import Config, GQCNNLitModule

    torch.manual_seed(seed)
    model = GQCNN(dataclasses.replace(GQCNNConfig(), image_fc=32, merge_fc=32))
    model.set_stats({"crop_mean": 0.0, "crop_std": 0.01, "depth_mean": 0.6, "depth_std": 0.05, "n_crops": 1})
    _save_module_checkpoint(GQCNNLitModule(model, rebuild=gqcnn_rebuild(), config=to_dict(Config(model=model.cfg))),
                            path)
    return model.eval()


def write_6dof_checkpoints(root, num_points: int = 128, seed: int = 0):
    """Randomly initialised tiny VAE and evaluator saved by their real training modules; returns the paths."""
    from models.sixdof.data import CloudDataConfig
    from models.sixdof.evaluator import EvaluatorModelConfig
    from models.sixdof.pointnet import PointNetConfig
    from models.sixdof.train_evaluator import Config as EvaluatorConfig
    from models.sixdof.train_evaluator import EvaluatorModule
    from models.sixdof.train_vae import Config as VAEConfig
    from models.sixdof.train_vae import VAEModule
    from models.sixdof.vae import VAEModelConfig

    torch.manual_seed(seed)
    bb = PointNetConfig(npoints=(32, 8), radii=(0.02, 0.04), nsamples=(8, 8), mlps=((16, 32), (32, 64)))
    data = CloudDataConfig(num_points=num_points)
    vae_cfg = VAEModelConfig(backbone=bb, global_mlp=(32, 32), head=(32,))
    ev_cfg = EvaluatorModelConfig(backbone=bb, global_mlp=(32, 32), head=(32,))
    vae, ev = root / "vae.ckpt", root / "evaluator.ckpt"
    _save_module_checkpoint(VAEModule(VAEConfig(data=data, model=vae_cfg), vae_cfg), vae)
    _save_module_checkpoint(EvaluatorModule(EvaluatorConfig(data=data, model=ev_cfg), ev_cfg), ev)
    return vae, ev


def write_fake_checkpoint(path, kind: str):
    from dataset_gen import __version__

    torch.save({"state_dict": {}, "graspq": {"kind": kind, "config": {}, "model_args": {}, "stats": {},
                                             "version": __version__}}, path)


def depth_scorer(target: float):
    """Stand-in GQ-CNN: prefers grasps whose depth is ``target`` (a known optimum for CEM)."""
    return lambda crops, depths: np.exp(-((np.asarray(depths, float) - target) / 0.004) ** 2)


def centre_scorer(crops, depths):
    """Stand-in GQ-CNN that likes the object under the crop centre and free space where the jaws go."""
    c = crops.shape[1] // 2
    centre = crops[:, c - 2:c + 2, c - 2:c + 2].mean(axis=(1, 2))
    return 1.0 / (1.0 + np.exp(-(np.asarray(depths) - centre) / 0.003))


@pytest.fixture(scope="module")
def scene():
    return box_scene(yaw=0.5, elevation=math.radians(15), azimuth=2.0)


# ------------------------------------------------------------------------------------------------ CEM


def test_cem_improves_a_known_function(rng):
    target = np.array([3.0, -2.0, 0.5])
    f = lambda x: -np.sum((x - target) ** 2, axis=1)
    seeds = rng.uniform(-5, 5, (100, 3))
    res = cem_maximize(f, seeds, rng, CEMConfig(num_iters=5, num_samples=60))
    assert np.all(np.diff(res.best_per_iter) >= 0)
    assert res.best_per_iter[-1] > res.best_per_iter[0] + 0.5  # seeds' best is ~ -1.9 on this seed
    last = res.samples[res.iteration == 5]
    assert np.linalg.norm(last.mean(axis=0) - target) < 0.5
    assert len(res.samples) == 100 + 5 * 60 and np.allclose(res.scores, f(res.samples))


def test_cem_ignores_infeasible_samples(rng):
    f = lambda x: np.where(x[:, 0] > 1.0, np.nan, -np.abs(x[:, 0] - 1.0))  # optimum on the feasibility boundary
    res = cem_maximize(f, rng.uniform(-3, 3, (80, 1)), rng, CEMConfig(num_iters=4))
    finite = np.isfinite(res.scores)
    assert np.all(res.samples[finite, 0] <= 1.0)
    assert res.best_per_iter[-1] > -0.05


def test_gmm_recovers_two_clusters(rng):
    x = np.concatenate([rng.normal(-3, 0.1, (200, 2)), rng.normal(3, 0.1, (100, 2))])
    gmm = fit_gmm(x, 2, rng, reg_covar=1e-4)
    order = np.argsort(gmm.means[:, 0])
    assert np.allclose(gmm.means[order], [[-3, -3], [3, 3]], atol=0.05)
    assert np.allclose(gmm.weights[order], [2 / 3, 1 / 3], atol=0.02)
    s = sample_gmm(gmm, 3000, rng)
    assert np.mean(s[:, 0] > 0) == pytest.approx(1 / 3, abs=0.03)


def test_planner_cem_refines_towards_the_scorers_optimum(scene):
    depth, K, seg, _, _ = scene
    top = float(depth[seg == 2].min())
    target = top + 0.02
    cfg = PlannerConfig(sampler=ImageSamplerConfig(depth_samples_per_pair=1, num_pairs=20))
    no_cem = GraspPlanner("planar", scorer=depth_scorer(target), config=dataclasses.replace(cfg, use_cem=False))
    cem = GraspPlanner("planar", scorer=depth_scorer(target), config=cfg)
    a, b = no_cem.plan(depth, K, top_k=1), cem.plan(depth, K, top_k=1)
    assert b.quality[0] >= a.quality[0]
    assert b.quality[0] > 0.97 and abs(b.depth[0] - target) < 0.001


# ------------------------------------------------------------------------------------------------ planar planning


def test_planar_plan_on_a_box(scene, gripper):
    depth, K, seg, T_world_cam, T_world_box = scene
    planner = GraspPlanner("planar", scorer=centre_scorer, gripper=gripper)
    g = planner.plan(depth, K, top_k=5)
    assert len(g) == 5 and g.mode == "planar"
    assert np.all(np.diff(g.quality) <= 0)  # best first
    # every grasp spans the 3 cm side (the 12 cm side does not fit), and fits the gripper
    expected = image_angle(T_world_box[:3, 0], T_world_cam)
    assert np.all(angle_diff(g.angle, expected) < math.radians(25))
    assert np.all((g.width > 0.02) & (g.width < gripper.max_opening))
    # pose: approach along camera z, closing axis at the image angle, centre back-projects the pixel
    assert np.allclose(g.pose[:, :3, 2], [0, 0, 1])
    assert np.allclose(g.pose[:, :2, 0], np.stack([np.cos(g.angle), np.sin(g.angle)], 1))
    uvw = np.einsum("ij,nj->ni", K, g.pose[:, :3, 3])
    assert np.allclose(uvw[:, :2] / uvw[:, 2:], g.centers, atol=1e-6)
    assert np.allclose(g.pose[:, 2, 3], g.depth)
    # the object lies under each grasp centre (between the jaws)
    ui, vi = np.rint(g.u).astype(int), np.rint(g.v).astype(int)
    assert np.all(seg[vi, ui] == 2)
    # no two returned grasps are near-duplicates
    for i in range(5):
        for j in range(i):
            near = np.hypot(g.u[i] - g.u[j], g.v[i] - g.v[j]) < planner.config.nms_px
            assert not (near and angle_diff(g.angle[i], g.angle[j]) < planner.config.nms_angle)


def test_plans_are_repeatable_and_a_mask_gives_the_same_object(scene):
    depth, K, seg, _, _ = scene
    planner = GraspPlanner("planar", scorer=centre_scorer)
    a, b = planner.plan(depth, K), planner.plan(depth, K)
    assert np.array_equal(a.pose, b.pose) and np.array_equal(a.quality, b.quality)
    c = planner.plan(depth, K, mask=(seg == 2).astype(np.uint8))
    assert np.all(seg[np.rint(c.v).astype(int), np.rint(c.u).astype(int)] == 2)


def test_real_gqcnn_checkpoint_scores_match_the_model(tmp_path, scene):
    depth, K, _, _, _ = scene
    model = write_gqcnn_checkpoint(tmp_path / "g.ckpt")
    planner = GraspPlanner.from_checkpoint(tmp_path / "g.ckpt", config=PlannerConfig(jit=False))
    assert planner.mode == "planar" and planner.crop.out_size == 32 and planner.crop.crop_size == 96
    g = planner.plan(depth, K, top_k=3)
    crops = crop_grasps(depth, g.centers, g.angle, crop_size=96, out_size=32)
    assert np.allclose(g.quality, model.predict(crops, g.depth.astype(np.float32)), atol=1e-5)
    assert np.all(np.diff(g.quality) <= 0)


def test_gqcnn_scorer_jit_matches_eager(tmp_path, rng):
    model = write_gqcnn_checkpoint(tmp_path / "g.ckpt", seed=3)
    crops = rng.uniform(0.55, 0.6, (7, 32, 32)).astype(np.float32)
    depths = rng.uniform(0.55, 0.6, 7).astype(np.float32)
    assert np.allclose(gqcnn_scorer(model, jit=True)(crops, depths), model.predict(crops, depths), atol=1e-5)


def test_random_policy(scene):
    depth, K, seg, _, _ = scene
    g = GraspPlanner.random().plan(depth, K, top_k=3)
    assert len(g) == 3 and g.mode == "random" and np.all(np.isnan(g.quality))
    assert g.to_dicts()[0]["quality"] is None


def test_planar_search_widens_once_when_nothing_survives_the_jaw_check(scene, monkeypatch):
    """An unlucky first draw (every pair infeasible, here forced) is followed by one search with 4x the edge pixels
    and pairs; with ``retries_planar=0`` the planner gives up at once."""
    import models.planning.planner as planner_mod

    real, budgets = planner_mod.sample_image_antipodal_grasps, []

    def first_empty(d, K, mask, gripper, rng, cfg, **kw):
        budgets.append((cfg.max_edge_pixels, cfg.num_pairs))
        g = real(d, K, mask, gripper, rng, cfg, **kw)
        return g[:0] if len(budgets) == 1 else g

    monkeypatch.setattr(planner_mod, "sample_image_antipodal_grasps", first_empty)
    depth, K, _, _, _ = scene
    base = ImageSamplerConfig()
    assert len(GraspPlanner.random().plan(depth, K, top_k=1)) == 1
    assert budgets == [(base.max_edge_pixels, base.num_pairs), (4 * base.max_edge_pixels, 4 * base.num_pairs)]
    budgets.clear()
    with pytest.raises(PlanningError, match="no antipodal grasp candidate"):
        GraspPlanner.random(config=PlannerConfig(retries_planar=0)).plan(depth, K, top_k=1)
    assert len(budgets) == 1
    with pytest.raises(ValueError, match="retries_planar must be >= 0"):
        PlannerConfig(retries_planar=-1)


def test_select_top_k_suppresses_duplicates():
    scores = np.array([0.9, 0.8, 0.7, np.nan, 0.6])
    centers = np.array([[0, 0], [1, 0], [20, 0], [0, 0], [0, 0]], float)
    axes = np.array([[1, 0], [-1, 0], [1, 0], [1, 0], [0, 1]], float)  # #1 is #0 flipped: a duplicate
    idx = select_top_k(scores, 4, centers=centers, axes=axes, min_dist=5, max_axis_angle=0.3)
    assert idx.tolist() == [0, 2, 4]


# ------------------------------------------------------------------------------------------------ bad input


def _bad_inputs(depth, K, seg):
    h, w = depth.shape
    nan_img = depth.copy()
    nan_img[:] = np.nan
    inf_img = depth.copy()
    inf_img[3, 3] = np.inf
    neg = depth.copy()
    neg[3, 3] = -0.1
    K_pp = K.copy()
    K_pp[0, 2] = w + 10
    K_f = K.copy()
    K_f[1, 1] = -K_f[1, 1]
    K_nan = K.copy()
    K_nan[0, 0] = np.nan
    return {
        "list": (depth.tolist(), K, None),
        "3d": (np.stack([depth, depth], axis=-1), K, None),
        "int_mm": ((depth * 1000).astype(np.uint16), K, None),
        "tiny": (depth[:4, :4], K, None),
        "all_nan": (nan_img, K, None),
        "all_zero": (np.zeros_like(depth), K, None),
        "inf": (inf_img, K, None),
        "negative": (neg, K, None),
        "mm_as_float": (depth * 1000, K, None),
        "K_shape": (depth, K[:2], None),
        "K_nan": (depth, K_nan, None),
        "K_principal_point": (depth, K_pp, None),
        "K_focal": (depth, K_f, None),
        "K_text": (depth, "fx", None),
        "mask_size": (depth, K, np.ones((h // 2, w), bool)),
        "mask_float": (depth, K, (seg == 2).astype(np.float32)),
        "mask_empty": (depth, K, np.zeros((h, w), bool)),
    }


@pytest.mark.parametrize("case", list(_bad_inputs(np.ones((8, 8), np.float32), np.eye(3), np.zeros((8, 8)))))
def test_bad_input_raises_planning_error(scene, case):
    depth, K, seg, _, _ = scene
    d, k, m = _bad_inputs(depth, K, seg)[case]
    with pytest.raises(PlanningError) as exc:
        GraspPlanner.random().plan(d, k, mask=m)
    assert isinstance(exc.value, ValueError) and "\n" not in str(exc.value)


def test_singleton_channel_accepted_and_stated_size_checked(scene):
    """(H, W, 1) depth and mask plan exactly like (H, W); intrinsics stated for another size are refused."""
    depth, K, seg, _, _ = scene
    planner = GraspPlanner.random()
    a = planner.plan(depth, K, mask=seg == 2)
    b = planner.plan(depth[..., None], K, mask=(seg == 2)[..., None], image_size=depth.shape)
    assert np.array_equal(a.pose, b.pose) and np.array_equal(a.u, b.u)
    with pytest.raises(PlanningError, match=r"K: the intrinsics are for a 100 x 50 image but the depth is"):
        planner.plan(depth, K, image_size=(50, 100))
    for size in ((*depth.shape, 1), "ab", (depth.shape[0] + 0.5, depth.shape[1])):
        with pytest.raises(PlanningError, match=r"image_size: expected \(height, width\) in pixels"):
            planner.plan(depth, K, image_size=size)
    with pytest.raises(PlanningError, match="rng: expected a numpy.random.Generator"):
        planner.plan(depth, K, rng=5)


def test_bad_top_k(scene):
    depth, K, _, _, _ = scene
    for k in (0, -1, 1.5, True):
        with pytest.raises(PlanningError, match="top_k"):
            GraspPlanner.random().plan(depth, K, top_k=k)


def test_scene_without_object_raises(rng):
    depth, K, _, _, _ = box_scene(offset=(5.0, 5.0))
    with pytest.raises(PlanningError, match="no graspable object"):
        GraspPlanner.random().plan(depth, K)
    # a box wider than the gripper in every direction: segmented, but no antipodal candidate
    depth, K, _, _, _ = box_scene(size=(0.1, 0.12, 0.03))
    with pytest.raises(PlanningError, match="no antipodal grasp candidate"):
        GraspPlanner.random().plan(depth, K)


def test_bad_checkpoints_raise_planning_error(tmp_path):
    (tmp_path / "junk.ckpt").write_bytes(b"not a checkpoint")
    torch.save({"state_dict": {}}, tmp_path / "nometa.ckpt")
    write_fake_checkpoint(tmp_path / "vae.ckpt", "vae")
    write_fake_checkpoint(tmp_path / "vae2.ckpt", "vae")
    write_fake_checkpoint(tmp_path / "other.ckpt", "something")
    write_gqcnn_checkpoint(tmp_path / "g.ckpt")
    cases = {
        (tmp_path / "missing.ckpt", None): "not found",
        (None, None): "checkpoint: expected a file path, got NoneType",
        (tmp_path / "junk.ckpt", None): "not a readable checkpoint",
        (tmp_path / "nometa.ckpt", None): "not a graspq checkpoint",
        (tmp_path / "other.ckpt", None): "expected one of",
        (tmp_path / "vae.ckpt", None): "needs its partner",
        (tmp_path / "vae.ckpt", tmp_path / "vae2.ckpt"): "one vae and one evaluator",
        (tmp_path / "g.ckpt", tmp_path / "vae.ckpt"): "plans alone",
    }
    for (a, b), msg in cases.items():
        with pytest.raises(PlanningError, match=msg):
            GraspPlanner.from_checkpoint(a, b)


def test_old_checkpoint_without_rebuild_metadata_is_refused(tmp_path):
    """A checkpoint without gripper / inputs metadata is refused (never a silent 96 px crop and default gripper)."""
    write_gqcnn_checkpoint(tmp_path / "g.ckpt")
    ckpt = torch.load(tmp_path / "g.ckpt", weights_only=True)
    for key in ("inputs", "gripper"):
        old = {**ckpt, "graspq": {k: v for k, v in ckpt["graspq"].items() if k != key}}
        torch.save(old, tmp_path / f"old_{key}.ckpt")
        with pytest.raises(PlanningError, match=f"lacks {key} metadata .*retrain it with train.py"):
            GraspPlanner.from_checkpoint(tmp_path / f"old_{key}.ckpt")


def test_planner_takes_crop_and_gripper_from_the_checkpoint_alone(tmp_path):
    """Crop window, inpainting and gripper come from the checkpoint metadata; no dataset folder is read."""
    from dataset_gen.config import to_dict
    from dataset_gen.gripper import GripperSpec

    write_gqcnn_checkpoint(tmp_path / "g.ckpt")
    ckpt = torch.load(tmp_path / "g.ckpt", weights_only=True)
    narrow = GripperSpec(name="narrow", max_opening=0.05)
    meta = {**ckpt["graspq"], "gripper": to_dict(narrow), "inputs": {"crop_size": 64, "out_size": 32, "inpaint": True},
            "dataset": {"root": str(tmp_path / "moved_away"), "name": "gone", "config_hash": "x"}}
    torch.save({**ckpt, "graspq": meta}, tmp_path / "custom.ckpt")
    planner = GraspPlanner.from_checkpoint(tmp_path / "custom.ckpt")
    assert planner.crop == CropSpec(crop_size=64, out_size=32, inpaint=True)
    assert planner.gripper == narrow
    meta["inputs"] = {"crop_size": 64, "out_size": 48, "inpaint": True}
    torch.save({**ckpt, "graspq": meta}, tmp_path / "wrong_out.ckpt")
    with pytest.raises(PlanningError, match="out_size 48 differs from the model's im_size 32"):
        GraspPlanner.from_checkpoint(tmp_path / "wrong_out.ckpt")


class _RunsCode:
    """Pickles to ``os.system("touch <path>")``: loading it with pickle would run the command."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.path}",))


def write_malicious_checkpoint(path, marker):
    torch.save({"graspq": {"kind": "gqcnn"}, "x": _RunsCode(marker)}, path)


def test_malicious_checkpoint_runs_nothing(tmp_path):
    from models.checkpoint import CheckpointError, read_checkpoint

    write_malicious_checkpoint(tmp_path / "evil.ckpt", tmp_path / "x")
    with pytest.raises(CheckpointError, match="refused: the file holds Python objects") as info:
        read_checkpoint(tmp_path / "evil.ckpt")
    assert len(str(info.value).splitlines()) == 1
    with pytest.raises(PlanningError, match="refused"):
        GraspPlanner.from_checkpoint(tmp_path / "evil.ckpt")
    assert not (tmp_path / "x").exists()


# ------------------------------------------------------------------------------------------------ 6-DoF helpers


def test_project_poses_inverts_planar_grasp_pose(rng):
    K = np.array([[520.0, 0, 318], [0, 530.0, 241], [0, 0, 1]])
    u, v = rng.uniform(50, 600, 6), rng.uniform(50, 400, 6)
    angle, depth = rng.uniform(-np.pi / 2, np.pi / 2, 6), rng.uniform(0.4, 0.9, 6)
    T = planar_grasp_pose(u, v, angle, depth, K)
    pu, pv, pa, pd = project_poses(T, K)
    assert np.allclose(pu, u) and np.allclose(pv, v) and np.allclose(pd, depth)
    # fx != fy: the image angle of the closing axis is atan2(fy sin, fx cos), not the 3-D angle
    assert np.allclose(angle_diff(pa, np.arctan2(530 * np.sin(angle), 520 * np.cos(angle))), 0, atol=1e-9)


def test_boxes_clear_of_plane(gripper):
    plane = Plane(normal=np.array([0.0, 0.0, -1.0]), offset=0.7, inlier_fraction=1.0)  # table at camera z = 0.7
    T = np.repeat(np.eye(4)[None], 3, axis=0)
    T[0, 2, 3] = 0.7 - gripper.tip_z - 0.001  # top-down, tips 1 mm above the table
    T[1, 2, 3] = 0.7 - gripper.tip_z + 0.005  # tips 5 mm into the table
    T[2, :3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # approach parallel to the table, centre 1 cm above it
    T[2, 2, 3] = 0.69
    ok = boxes_clear_of_plane(T, np.full(3, 0.04), gripper, plane)
    assert ok.tolist() == [True, False, False]


def test_boxes_clear_of_points(gripper):
    T = np.repeat(np.eye(4)[None], 2, axis=0)
    T[1, 0, 3] = 0.035  # shifted along the closing axis: the -x finger now stands on the points
    bar = np.stack(np.meshgrid(np.linspace(-0.015, 0.015, 7), np.linspace(-0.005, 0.005, 3),
                               np.linspace(-0.005, 0.02, 6)), -1).reshape(-1, 3)  # 3 cm wide, between the jaws
    ok = boxes_clear_of_points(T, np.full(2, 0.03), gripper, bar, open_margin=0.01)
    assert ok.tolist() == [True, False]
    # too narrow an opening: the fingers close on the bar
    assert not boxes_clear_of_points(T[:1], np.array([0.01]), gripper, bar, open_margin=0.0)[0]


class _StandInCloudSampler:
    """Returns top-down grasps over the cloud's points, scored by height (a known ranking)."""

    num_points = 256

    def sample(self, points, num_samples=200, rng=None, refine_steps=None):
        assert points.shape == (self.num_points, 3) and points.dtype == np.float32
        r = np.random.default_rng(rng)
        pick = points[r.integers(0, len(points), num_samples)].astype(float)
        T = np.repeat(np.eye(4)[None], num_samples, axis=0)
        T[:, :3, 3] = pick + [0, 0, 0.01]
        a = r.uniform(-np.pi, np.pi, num_samples)
        T[:, :3, 0] = np.stack([np.cos(a), np.sin(a), 0 * a], 1)
        T[:, :3, 1] = np.stack([-np.sin(a), np.cos(a), 0 * a], 1)
        score = 1.0 / (1.0 + np.exp((pick[:, 2] - pick[:, 2].mean()) / 0.005))
        return T, np.full(num_samples, 0.04), score


def test_6dof_mode_with_real_checkpoints(tmp_path, scene, gripper):
    depth, K, seg, T_world_cam, _ = scene
    vae, ev = write_6dof_checkpoints(tmp_path)
    cfg = PlannerConfig(num_samples_6dof=64, refine_steps=1, table_clearance=-0.05)  # untrained: allow table contact
    for a, b in ((vae, ev), (ev, vae)):  # either order
        planner = GraspPlanner.from_checkpoint(a, b, config=cfg)
        assert planner.mode == "6dof" and planner.cloud_points == 128
        g = planner.plan(depth, K, top_k=3)
        assert 1 <= len(g) <= 3 and g.mode == "6dof" and np.all(np.diff(g.quality) <= 0)
        assert np.all((g.quality >= 0) & (g.quality <= 1))
        assert np.allclose(np.einsum("nij,nkj->nik", g.pose[:, :3, :3], g.pose[:, :3, :3]), np.eye(3), atol=1e-6)
        u, v, _, d = project_poses(g.pose, K)
        assert np.allclose(g.u, u) and np.allclose(g.v, v) and np.allclose(g.depth, d)
        assert np.all((g.width >= gripper.min_opening) & (g.width <= gripper.max_opening))


def test_6dof_mode_with_a_stand_in_sampler(scene):
    depth, K, seg, _, _ = scene
    planner = GraspPlanner("6dof", cloud_sampler=_StandInCloudSampler(), cloud_points=256)
    g = planner.plan(depth, K, top_k=4)
    assert len(g) == 4 and g.mode == "6dof" and np.all(np.diff(g.quality) <= 0)
    u, v, a, d = project_poses(g.pose, K)
    assert np.allclose(g.u, u) and np.allclose(g.depth, g.pose[:, 2, 3])
    assert np.all(seg[np.rint(g.v).astype(int), np.rint(g.u).astype(int)] == 2)


class _RecordingCloudSampler(_StandInCloudSampler):
    def __init__(self):
        self.calls = []

    def sample(self, points, num_samples=200, rng=None, refine_steps=None):
        self.calls.append((points.copy(), num_samples))
        return super().sample(points, num_samples, rng, refine_steps)


def test_6dof_in_clutter_samples_each_segmented_object_and_shares_the_budget():
    left = box_scene(size=(0.04, 0.04, 0.05), offset=(-0.08, 0.0))
    right = box_scene(size=(0.04, 0.04, 0.05), offset=(0.08, 0.0))
    depth, K = np.minimum(left[0], right[0]), left[1]
    per_object = _RecordingCloudSampler()
    g = GraspPlanner("6dof", cloud_sampler=per_object, cloud_points=256).plan(depth, K, top_k=4)
    assert len(g) == 4 and np.all(np.diff(g.quality) <= 0)
    assert len(per_object.calls) == 2
    (a, _), (b, _) = per_object.calls
    assert np.linalg.norm(a.mean(0) - b.mean(0)) > 0.14  # one box each (16 cm apart) ...
    assert max(np.ptp(a[:, :2], axis=0).max(), np.ptp(b[:, :2], axis=0).max()) < 0.06  # ... and only that box
    assert [n for _, n in per_object.calls] == [100, 100]  # equal areas: half of num_samples_6dof each
    whole = _RecordingCloudSampler()
    GraspPlanner("6dof", cloud_sampler=whole, cloud_points=256,
                 config=PlannerConfig(per_object_6dof=False)).plan(depth, K, top_k=4)
    assert len(whole.calls) == 1 and np.ptp(whole.calls[0][0][:, :2], axis=0).max() > 0.15
    assert whole.calls[0][1] == 200


def test_view_rotation_shows_an_oblique_support_upright():
    """Known answers: a normal 40 degrees from the camera's -z comes out along -z, by the smallest rotation (about
    n x -z: a vector on that axis does not move), and the rotation is proper; within ``min_tilt`` there is none."""
    from models.planning.geometry import view_rotation

    for az in (0.0, 1.0, 2.5, -2.0):
        tilt = np.radians(40.0)
        n = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), -np.cos(tilt)]) * 3.0  # any length
        V = view_rotation(n, np.radians(15.0))
        assert np.allclose(V @ V.T, np.eye(3)) and np.isclose(np.linalg.det(V), 1.0)
        assert np.allclose(V @ n / 3.0, [0.0, 0.0, -1.0])
        axis = np.cross(n, [0.0, 0.0, -1.0])
        assert np.allclose(V @ axis, axis)
        assert np.allclose(view_rotation(n), V)  # min_tilt 0: every tilted view
    assert view_rotation(np.array([0.0, 0.05, -1.0]), np.radians(15.0)) is None  # 2.9 degrees: as it is
    assert view_rotation(np.array([0.0, 0.0, -1.0])) is None
    assert np.allclose(view_rotation(np.array([0.0, 0.0, 1.0])) @ [0.0, 0.0, 1.0], [0.0, 0.0, -1.0])
    for bad in ((np.zeros(3), 0.1), (np.array([0.0, np.nan, -1.0]), 0.1), (np.array([0.0, 0.0, -1.0]), -0.1)):
        with pytest.raises(ValueError, match="view_rotation"):
            view_rotation(*bad)
    with pytest.raises(ValueError, match="upright_view_6dof"):
        PlannerConfig(upright_view_6dof=2.0)
