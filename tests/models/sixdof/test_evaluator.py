import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dataset_gen.config import from_dict, to_dict
from dataset_gen.gripper import GripperSpec
from models.sixdof.data import (
    CloudDataConfig,
    EvaluatorGraspDataset,
    HardNegativeConfig,
    control_point_distance,
    hard_negatives,
    load_views,
    perturb_grasps,
)
from models.sixdof.evaluator import (
    EvaluatorModelConfig,
    GraspEvaluator,
    build_evaluator,
    cache_cat,
    cache_rows,
    gripper_points,
    load_evaluator,
)
from models.sixdof.grasp_frame import GraspFrameConfig
from models.sixdof.pointnet import PointNetConfig
from tests.models.synth_cloud import make_synthetic_dataset, one_thread  # noqa: F401 (autouse fixture)
from tests.models.synth_image import SYNTH_DATASET_INFO

TINY = EvaluatorModelConfig(backbone=PointNetConfig(npoints=(32, 8), radii=(0.02, 0.04), nsamples=(8, 8),
                                                    mlps=((16, 32), (32, 64))), global_mlp=(64, 64), head=(32,))


def _grasps(n, seed=0):
    R = torch.tensor(Rotation.random(n, random_state=seed).as_matrix(), dtype=torch.float32)
    t = torch.tensor(np.random.default_rng(seed).normal(0, 0.03, (n, 3)), dtype=torch.float32)
    return R, t


def test_gripper_points_geometry(gripper):
    pts = gripper_points(gripper, 3)
    assert pts.shape == (9, 3)
    assert np.allclose(pts[:3, 0], -gripper.max_opening / 2) and np.allclose(pts[3:6, 0], gripper.max_opening / 2)
    assert np.isclose(pts[0, 2], gripper.palm_z) and np.isclose(pts[2, 2], gripper.tip_z)
    assert np.allclose(pts[-1], 0.0)  # grasp centre
    flipped = pts * np.array([-1, -1, 1])
    assert {tuple(np.round(p, 9)) for p in flipped} == {tuple(np.round(p, 9)) for p in pts}  # flip-symmetric set


def test_cached_cloud_matches_forward_and_batches_are_independent():
    torch.manual_seed(0)
    model = GraspEvaluator(TINY).eval()
    pts = torch.rand(2, 128, 3) * 0.1 - 0.05
    R, t = _grasps(10)
    R, t = R.reshape(2, 5, 3, 3), t.reshape(2, 5, 3)
    with torch.no_grad():
        full = model(pts, R, t)
        cloud = model.encode_cloud(pts)
        one = torch.stack([model.logits(cloud, R[:, i:i + 1], t[:, i:i + 1])[:, 0] for i in range(5)], dim=1)
    assert full.shape == (2, 5)
    assert torch.allclose(full, one, atol=1e-5)  # a grasp's score does not depend on the other grasps


@pytest.mark.parametrize("arch", ["pointnet2", "grasp_frame"])
def test_a_flat_batch_of_cached_rows_scores_each_grasp_on_its_own_cloud(arch):
    """cache_rows / cache_cat: grasp i on row i of a flat (G, 1) batch scores as it does in its cloud's (1, S)."""
    cfg = TINY if arch == "pointnet2" else EvaluatorModelConfig(
        arch="grasp_frame", head=(32,), grasp_frame=GraspFrameConfig(num_points=32, point_mlp=(16, 32),
                                                                     normal_neighbours=8, coarse_points=16,
                                                                     coarse_mlp=(16,)))
    torch.manual_seed(0)
    model = build_evaluator(cfg).eval()
    pts = torch.rand(3, 128, 3) * 0.1 - 0.05
    R, t = _grasps(12, seed=1)
    counts = [5, 0, 7]
    with torch.no_grad():
        cloud = model.encode_cloud(pts)
        rows = [cache_rows(cloud, torch.tensor([i])) for i in range(3)]
        owner = torch.repeat_interleave(torch.arange(3), torch.tensor(counts))
        flat = cache_cat([cache_rows(r, torch.zeros(c, dtype=torch.long)) for r, c in zip(rows, counts)])
        assert torch.equal(cache_rows(cloud, owner).points if arch == "grasp_frame" else
                           cache_rows(cloud, owner).xyz, flat.points if arch == "grasp_frame" else flat.xyz)
        got = model.logits(flat, R[:, None], t[:, None])[:, 0]
        want = torch.cat([model.logits(rows[0], R[None, :5], t[None, :5])[0],
                          model.logits(rows[2], R[None, 5:], t[None, 5:])[0]])
    assert got.shape == (12,)
    assert torch.allclose(got, want, atol=1e-5)


def test_score_is_flip_invariant_with_full_neighbourhoods():
    torch.manual_seed(1)
    cfg = EvaluatorModelConfig(backbone=TINY.backbone, global_mlp=(64, 64), head=(32,), gripper_nsample=64)
    model = GraspEvaluator(cfg).eval()
    pts = torch.rand(1, 128, 3) * 0.1 - 0.05
    R, t = _grasps(6, seed=2)
    flip = torch.diag(torch.tensor([-1.0, -1.0, 1.0]))
    with torch.no_grad():
        a = model(pts, R[None], t[None])
        b = model(pts, (R @ flip)[None], t[None])
    assert torch.allclose(a, b, atol=1e-5)


def test_score_depends_on_the_grasp_pose():
    torch.manual_seed(2)
    model = GraspEvaluator(TINY).eval()
    pts = torch.rand(1, 128, 3) * 0.1 - 0.05
    R, t = _grasps(8, seed=3)
    with torch.no_grad():
        s = model(pts, R[None], t[None])
    assert s.std() > 0


@pytest.mark.parametrize("arch", ["pointnet2", "grasp_frame"])
def test_checkpoint_round_trip(tmp_path, arch):
    from models.sixdof.train_evaluator import Config, EvaluatorModule
    from tests.models.sixdof.test_grasp_frame import TINY as TINY_GRASP_FRAME

    cfg = TINY if arch == "pointnet2" else TINY_GRASP_FRAME
    torch.manual_seed(4)
    module = EvaluatorModule(Config(model=cfg), cfg)
    module.dataset_info = SYNTH_DATASET_INFO
    ckpt = {"state_dict": module.state_dict()}
    module.on_save_checkpoint(ckpt)
    torch.save(ckpt, tmp_path / "ev.ckpt")
    loaded, meta = load_evaluator(str(tmp_path / "ev.ckpt"))
    assert meta["kind"] == "evaluator" and from_dict(EvaluatorModelConfig, meta["model_args"]) == cfg
    assert type(loaded).__name__ == ("GraspEvaluator" if arch == "pointnet2" else "GraspFrameEvaluator")
    assert to_dict(loaded.cfg.gripper) == to_dict(GripperSpec())
    pts = torch.rand(1, 128, 3) * 0.1 - 0.05
    R, t = _grasps(4)
    module.model.eval()
    with torch.no_grad():
        assert torch.equal(module.model(pts, R[None], t[None]), loaded(pts, R[None], t[None]))


def test_hard_negatives_are_far_from_every_positive(gripper, rng):
    from tests.models.synth_cloud import object_grasps

    T_pos, _ = object_grasps("box", (0.04, 0.06, 0.1), gripper, rng, 40)
    cfg = HardNegativeConfig(translation=(0.015, 0.03), rotation_deg=(20, 45), min_distance=0.012)
    hard = hard_negatives(T_pos, 30, cfg, gripper, rng)
    assert 0 < len(hard) <= 30
    assert np.all(control_point_distance(hard, T_pos, gripper).min(axis=1) > 0.012)
    assert np.allclose(np.linalg.det(hard[:, :3, :3]), 1.0)
    # perturbation magnitudes stay within the configured ranges
    p = perturb_grasps(T_pos, cfg, np.random.default_rng(0))
    shift = np.linalg.norm(p[:, :3, 3] - T_pos[:, :3, 3], axis=1)
    assert np.all((shift == 0) | ((shift >= 0.015 - 1e-9) & (shift <= 0.03 + 1e-9)))
    ang = Rotation.from_matrix(p[:, :3, :3] @ T_pos[:, :3, :3].transpose(0, 2, 1)).magnitude()
    assert np.all((ang < 1e-6) | ((ang >= np.deg2rad(20) - 1e-6) & (ang <= np.deg2rad(45) + 1e-6)))
    # the flip of a positive is the same grasp: distance zero
    flipped = T_pos.copy()
    flipped[:, :3, :3] = T_pos[:, :3, :3] @ np.diag([-1.0, -1.0, 1.0])
    assert np.allclose(np.diag(control_point_distance(flipped, T_pos, gripper)), 0.0, atol=1e-12)


def test_evaluator_items_mix_positives_hard_and_plain_negatives(tmp_path):
    from dataset_gen.job.storage import open_dataset

    root = make_synthetic_dataset(tmp_path / "d", splits=("train",), num_points=128, views_per_pose=1)
    cfg = CloudDataConfig(root=str(root), num_points=64, grasps_per_cloud=20, positive_fraction=0.4,
                          hard_negative_fraction=0.3)
    views = load_views(open_dataset(root), "train", cfg.label)
    ds = EvaluatorGraspDataset(views, cfg, GripperSpec(), seed=0, train=True)
    item = ds[0]
    kinds = item["kind"].numpy()
    assert (kinds == 1).sum() == 8 and (kinds == 2).sum() == 6 and (kinds == 0).sum() == 6
    assert torch.equal(item["label"], (item["kind"] == 1).float())
    assert item["points"].shape == (64, 3) and torch.allclose(item["points"].mean(0), torch.zeros(3), atol=1e-6)
    again = EvaluatorGraspDataset(views, cfg, GripperSpec(), seed=0, train=True)[0]
    assert torch.equal(again["t"], item["t"])  # seeded
    ds.epoch = 1
    assert not torch.equal(ds[0]["t"], item["t"])  # fresh draws each epoch
    with pytest.raises(ValueError, match="positive_fraction"):
        CloudDataConfig(positive_fraction=0.8, hard_negative_fraction=0.5)


def test_near_perturbations_are_hard_negatives_only_when_they_collide(gripper, rng):
    from tests.models.synth_cloud import object_grasps

    T_pos, _ = object_grasps("box", (0.04, 0.06, 0.1), gripper, rng, 40)
    cfg = HardNegativeConfig(translation=(0.002, 0.01), rotation_deg=(2, 8), min_distance=0.012)
    always = hard_negatives(T_pos, 20, cfg, gripper, np.random.default_rng(1), collides=lambda T: np.ones(len(T), bool))
    never = hard_negatives(T_pos, 20, cfg, gripper, np.random.default_rng(1), collides=lambda T: np.zeros(len(T), bool))
    assert len(always) == 20 and np.all(control_point_distance(always, T_pos, gripper).min(1) <= 0.012)
    assert len(never) == 0  # every perturbation is near a positive and collision-free: ambiguous, dropped


def test_collision_checked_hard_negatives_collide_or_are_far(tmp_path):
    from dataset_gen.job.storage import open_dataset
    from models.sixdof.data import load_collision_checkers

    root = make_synthetic_dataset(tmp_path / "d", splits=("train",), num_points=128, views_per_pose=1)
    # num_points = the cloud size: no resampling, so the item is centred on the view's own mean
    cfg = CloudDataConfig(root=str(root), num_points=128, grasps_per_cloud=20, augment="none")
    reader = open_dataset(root)
    views = load_views(reader, "train", cfg.label)
    checkers = load_collision_checkers(reader, [0], GripperSpec())
    ds = EvaluatorGraspDataset(views, cfg, GripperSpec(), seed=0, train=False, checkers=checkers)
    view, item = ds.views[0], ds[0]
    hard = item["kind"].numpy() == 2
    assert hard.sum() == 6
    T = np.tile(np.eye(4), (int(hard.sum()), 1, 1))
    T[:, :3, :3] = item["R"].numpy()[hard]
    T[:, :3, 3] = item["t"].numpy()[hard] + view.points.astype(np.float64).mean(0)  # back to the camera frame
    far = control_point_distance(T, view.T_cam_grasp[view.positives], GripperSpec()).min(1) > 0.012
    checker, poses = checkers[0]
    hit = checker(np.linalg.inv(view.T_cam_obj)[None] @ T, poses[view.pose_index])
    assert np.all(far | hit)
    assert (~far).any() or hit.any()  # with 0.5 cm perturbations allowed, some are near-but-colliding
