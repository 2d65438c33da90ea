from dataclasses import replace

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dataset_gen.config import from_dict
from models.sixdof.evaluator import EvaluatorModelConfig, build_evaluator
from models.sixdof.grasp_frame import GraspFrameConfig, GraspFrameEvaluator, grasp_box, local_normals
from tests.models.synth_cloud import one_thread  # noqa: F401 (autouse fixture)

TINY = EvaluatorModelConfig(arch="grasp_frame", head=(32,),
                            grasp_frame=GraspFrameConfig(num_points=32, point_mlp=(16, 32), normal_neighbours=8,
                                                         coarse_points=16, coarse_mlp=(16,)))


def _grasps(n, seed=0, scale=0.03):
    R = torch.tensor(Rotation.random(n, random_state=seed).as_matrix(), dtype=torch.float32)
    t = torch.tensor(np.random.default_rng(seed).normal(0, scale, (n, 3)), dtype=torch.float32)
    return R, t


def _cloud(n=256, seed=0):
    """A centred noisy box surface (B=1, n, 3), m."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1, 1, (n, 3)) * np.array([0.03, 0.02, 0.05])
    face = rng.integers(3, size=n)
    p[np.arange(n), face] = np.sign(p[np.arange(n), face]) * np.array([0.03, 0.02, 0.05])[face]
    p -= p.mean(0)
    return torch.tensor(p, dtype=torch.float32)[None]


def test_arch_registry_builds_the_grasp_frame_model_and_defaults_to_pointnet2():
    from models.sixdof.evaluator import GraspEvaluator

    assert isinstance(build_evaluator(TINY), GraspFrameEvaluator)
    assert isinstance(build_evaluator(EvaluatorModelConfig()), GraspEvaluator)
    assert from_dict(EvaluatorModelConfig, {}).arch == "pointnet2"  # checkpoints written before the key existed
    with pytest.raises(ValueError, match="num_points"):
        GraspFrameConfig(num_points=0)
    with pytest.raises(ValueError, match="normal_neighbours"):
        GraspFrameConfig(normal_neighbours=1)
    with pytest.raises(ValueError, match="coarse_mlp"):
        GraspFrameConfig(coarse_mlp=())


def test_box_spans_jaws_fingers_and_palm_face(gripper):
    centre, half = grasp_box(gripper, 0.0)
    assert np.isclose(half[0], gripper.max_opening / 2 + gripper.finger_thickness)
    assert np.isclose(centre[2] - half[2], gripper.palm_z) and np.isclose(centre[2] + half[2], gripper.tip_z)
    assert np.isclose(half[1], gripper.finger_width / 2)


def test_normals_of_a_plane_are_its_axis_with_zero_variation():
    rng = np.random.default_rng(0)
    p = np.c_[rng.uniform(-0.05, 0.05, (200, 2)), np.zeros(200)]
    R = Rotation.random(random_state=1).as_matrix()
    pts = torch.tensor(p @ R.T, dtype=torch.float32)[None]
    n, v = local_normals(pts, 12)
    assert n.shape == (1, 200, 3) and v.shape == (1, 200)
    assert np.allclose(np.abs(n[0].numpy() @ R[:, 2]), 1.0, atol=1e-4)  # +-the plane's normal
    assert float(v.max()) < 1e-6


@pytest.mark.parametrize("view_axis", [True, False])
def test_score_is_invariant_under_rotation_of_cloud_and_grasp_and_under_the_jaw_flip(view_axis):
    torch.manual_seed(0)
    cfg = replace(TINY, grasp_frame=replace(TINY.grasp_frame, use_view_axis=view_axis))
    model = build_evaluator(cfg).eval()
    pts = _cloud()
    R, t = _grasps(12, seed=2, scale=0.02)
    about_z = torch.tensor(Rotation.from_euler("z", 0.7).as_matrix(), dtype=torch.float32)
    anyhow = torch.tensor(Rotation.random(random_state=5).as_matrix(), dtype=torch.float32)
    flip = torch.diag(torch.tensor([-1.0, -1.0, 1.0]))

    def moved(Q):
        return model(pts @ Q.T, (Q @ R)[None], (t @ Q.T)[None])

    with torch.no_grad():
        a = model(pts, R[None], t[None])
        flipped = model(pts, (R @ flip)[None], t[None])
        assert a.shape == (1, 12) and a.std() > 0
        assert torch.allclose(a, flipped, atol=1e-5)  # flip_average: exactly symmetric
        # everything the MLPs see is in the gripper frame; the optical axis (~gravity) is the one fixed direction
        assert torch.allclose(a, moved(about_z), atol=1e-4)
        assert torch.allclose(a, moved(anyhow), atol=1e-4) != view_axis


def test_kept_points_are_the_ones_in_the_box_and_far_grasps_see_nothing_inside(gripper):
    model = build_evaluator(TINY).eval()
    pts = _cloud()
    cloud = model.encode_cloud(pts)
    eye = torch.eye(3)[None, None]
    near = torch.zeros(1, 1, 3)
    far = torch.tensor([[[0.0, 0.0, -0.5]]])  # 50 cm back along the approach
    uk, nf, inside, centroid = model._select(cloud, eye, near)
    assert uk.shape == (1, 1, 32, 3) and nf.shape == (1, 1, 32, 7) and inside.all()
    assert float(uk.abs().max()) <= 1.0
    assert torch.allclose(centroid, torch.zeros(1, 1, 3))
    _, _, inside_far, centroid_far = model._select(cloud, eye, far)
    assert not inside_far.any() and torch.allclose(centroid_far, torch.tensor([[[0.0, 0.0, 5.0]]]))


def test_gradients_reach_the_pose_for_refinement():
    torch.manual_seed(1)
    model = build_evaluator(TINY).eval()
    cloud = model.encode_cloud(_cloud())
    R, t = _grasps(5, seed=3, scale=0.01)
    t = t[None].clone().requires_grad_(True)
    model.logits(cloud, R[None], t).sum().backward()
    assert t.grad is not None and float(t.grad.abs().sum()) > 0


def test_sampler_plans_with_a_grasp_frame_evaluator():
    from models.sixdof.sampler import GraspSampler6DoF
    from models.sixdof.vae import GraspVAE
    from tests.models.sixdof.test_vae import TINY as TINY_VAE

    torch.manual_seed(2)
    sampler = GraspSampler6DoF(GraspVAE(TINY_VAE), build_evaluator(TINY), vae_points=64, evaluator_points=64)
    pts = _cloud(300)[0].numpy() + np.array([0.0, 0.0, 0.5])
    out = sampler.sample(pts, num_samples=16, rng=0)
    assert out.T_cam_grasp.shape == (16, 4, 4) and np.all((out.score >= 0) & (out.score <= 1))
    T = out.T_cam_grasp[:3]
    moved = T.copy()
    moved[:, :3, 3] += 0.1
    # translating cloud and grasps together changes nothing (the cloud is centred first)
    assert np.allclose(sampler.score(pts, T, 0), sampler.score(pts + 0.1, moved, 0), atol=1e-5)


def test_the_head_alone_ties_where_every_hidden_unit_is_off_and_the_read_out_ranks_there():
    torch.manual_seed(0)
    pts = torch.randn(1, 64, 3) * 0.03
    R = torch.eye(3).expand(1, 6, 3, 3).contiguous()
    t = torch.randn(1, 6, 3) * 0.01
    for skip in (False, True):
        net = build_evaluator(replace(TINY, head_skip=skip))
        with torch.no_grad():
            net.head[0].weight.zero_()
            net.head[0].bias.fill_(-1.0)  # every hidden unit off: the logit is the output bias
            net.head[2].bias.fill_(1.3)
            if skip:
                net.skip.weight.normal_()
        logits = net(pts, R, t)[0]
        if skip:
            assert logits.std() > 1e-3  # the read-out still tells the grasps apart
        else:
            assert torch.allclose(logits, torch.full_like(logits, 1.3))  # sigmoid(1.3) for all: a tie
    with pytest.raises(ValueError, match="head_skip needs arch: grasp_frame"):
        EvaluatorModelConfig(head_skip=True)


def test_relu_after_the_max_pool_gives_the_same_values_and_gradients():
    """The MLPs' last ReLU runs after the max pool (monotone: max relu = relu max), and the pool's cheaper backward
    (one scatter) gives amax's gradients, bit for bit, when maxima are unique: at the shipped widths and wider."""
    import pytest

    from models.sixdof.pointnet import SplitMLP, mlp_max_pool
    from models.sixdof.vae import mlp

    torch.manual_seed(0)
    for widths in ([11, 16, 32], [11, 64, 128, 256], [8, 320, 64]):
        net = mlp(widths, last_relu=True)
        x = torch.randn(2, 5, 40, widths[0], requires_grad=True)
        a, b = mlp_max_pool(net, x), net(x).amax(dim=2)
        assert torch.equal(a, b) and (a > 0).any()
        ga, = torch.autograd.grad(a.square().sum(), [x])
        gb, = torch.autograd.grad(b.square().sum(), [x])
        assert torch.equal(ga, gb)
        for p in net.parameters():  # the weights' gradients too
            wa, = torch.autograd.grad(mlp_max_pool(net, x).square().sum(), [p])
            wb, = torch.autograd.grad(net(x).amax(dim=2).square().sum(), [p])
            assert torch.equal(wa, wb)
    plain = mlp([11, 16, 32])  # no last ReLU: a plain max pool
    y = torch.randn(2, 5, 40, 11)
    assert (mlp_max_pool(mlp([11, 16, 32], last_relu=True), y) == 0).any()  # some channels all negative
    assert torch.equal(mlp_max_pool(plain, y), plain(y).amax(dim=2))
    split = SplitMLP(4, [16, 32])
    xyz, pre = torch.randn(2, 7, 9, 3), torch.randn(2, 7, 9, 16)
    for dim in (1, 2):
        assert torch.equal(split(xyz, pre, pool_dim=dim), split(xyz, pre).amax(dim=dim))
    with pytest.raises(ValueError, match="channel dimension"):
        mlp_max_pool(plain, y, dim=-1)


def test_max_pool_on_a_repeated_point_gives_the_weights_amaxs_gradient():
    """A repeated point ties in every channel: amax shares its gradient among the copies, max_pool gives it to one
    of them; the input gradients differ, the sum over the copies and so the weights' gradient do not."""
    from models.sixdof.pointnet import max_pool
    from models.sixdof.vae import mlp

    torch.manual_seed(1)
    net = mlp([3, 8, 16])
    pts = torch.randn(1, 6, 3)
    pts = torch.cat([pts, pts[:, :2]], dim=1).requires_grad_(True)  # points 0 and 1 repeated as 6 and 7
    ga = torch.autograd.grad(max_pool(net(pts), 1).sum(), [pts])[0]
    gb = torch.autograd.grad(net(pts).amax(dim=1).sum(), [pts])[0]
    assert torch.allclose(ga[:, :2] + ga[:, 6:], gb[:, :2] + gb[:, 6:], atol=1e-6)
    assert torch.equal(ga[:, 2:6], gb[:, 2:6])
    for p in net.parameters():
        wa, = torch.autograd.grad(max_pool(net(pts), 1).sum(), [p])
        wb, = torch.autograd.grad(net(pts).amax(dim=1).sum(), [p])
        assert torch.allclose(wa, wb, atol=1e-6)


def test_max_pool_without_a_gradient_is_amax_and_with_one_is_max(monkeypatch):
    """Planning runs the pools without gradients: there max_pool is amax (max's forward also finds the indices,
    several times slower); with a gradient to compute it is max. The values are the same bits either way."""
    from models.sixdof import pointnet

    calls = []
    real_amax, real_max = torch.Tensor.amax, torch.Tensor.max
    monkeypatch.setattr(torch.Tensor, "amax", lambda self, *a, **k: calls.append("amax") or real_amax(self, *a, **k))
    monkeypatch.setattr(torch.Tensor, "max", lambda self, *a, **k: calls.append("max") or real_max(self, *a, **k))
    torch.manual_seed(2)
    x = torch.randn(3, 50, 8)
    with torch.no_grad():
        a = pointnet.max_pool(x.clone().requires_grad_(True), 1)  # grad mode off: amax
    b = pointnet.max_pool(x, 1)  # no input needs a gradient: amax
    c = pointnet.max_pool(x.clone().requires_grad_(True), 1)
    with torch.inference_mode():
        d = pointnet.max_pool(x, 1)
    net = torch.nn.Linear(8, 8)  # training: the input needs no gradient, the weights do, so the MLP's output does
    e = pointnet.mlp_max_pool(net, x, 1)
    assert calls == ["amax", "amax", "max", "amax", "max"] and e.requires_grad
    assert torch.equal(a, b) and torch.equal(b, c.detach()) and torch.equal(c.detach(), d)
    assert c.requires_grad and not a.requires_grad
