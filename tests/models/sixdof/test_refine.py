import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from models.sixdof.evaluator import EvaluatorModelConfig, GraspEvaluator
from models.sixdof.pointnet import PointNetConfig
from models.sixdof.refine import RefineConfig, hat, refine_grasps, so3_exp
from tests.models.synth_cloud import one_thread  # noqa: F401 (autouse fixture)


class _Bowl:
    """Fake evaluator: logit = 4 - |t - t*|^2 / s^2 - 2 angle(R, R*)^2 (maximum at (R*, t*))."""

    def __init__(self, R_star: torch.Tensor, t_star: torch.Tensor, s: float = 0.01) -> None:
        self.R_star, self.t_star, self.s = R_star, t_star, s

    def logits(self, cloud, R, t):
        d = ((t - self.t_star) ** 2).sum(-1) / self.s**2
        cos = ((self.R_star.transpose(-1, -2) @ R).diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
        return 4.0 - d - 2.0 * (1 - cos) * 4  # 1 - cos ~ angle^2 / 2


def test_so3_exp_matches_scipy_and_hat_is_cross_product():
    w = torch.tensor(np.random.default_rng(0).normal(0, 1, (20, 3)))
    w[0] = 0.0
    assert torch.allclose(so3_exp(w), torch.tensor(Rotation.from_rotvec(w.numpy()).as_matrix()), atol=1e-12)
    v = torch.randn(20, 3, dtype=torch.float64)
    assert torch.allclose((hat(w) @ v[..., None])[..., 0], torch.cross(w, v, dim=-1))


def test_gradient_refinement_climbs_to_a_known_optimum():
    R_star = torch.tensor(Rotation.from_rotvec([0.2, -0.1, 0.3]).as_matrix(), dtype=torch.float32)[None, None]
    t_star = torch.tensor([0.01, -0.02, 0.03])
    R0 = torch.tensor(Rotation.from_rotvec(np.random.default_rng(1).normal(0, 0.15, (8, 3))).as_matrix(),
                      dtype=torch.float32)[None] @ R_star[0]
    t0 = t_star + torch.tensor(np.random.default_rng(2).normal(0, 0.006, (1, 8, 3)), dtype=torch.float32)
    bowl = _Bowl(R_star, t_star)
    cfg = RefineConfig(method="gradient", steps=25, step_translation=0.003, step_rotation_deg=3.0, decay=0.9)
    res = refine_grasps(bowl, None, R0, t0, cfg)
    d0 = (t0 - t_star).norm(dim=-1)
    d1 = (res.t - t_star).norm(dim=-1)
    assert torch.all(d1 < d0) and d1.max() < 0.003
    ang0 = Rotation.from_matrix((R_star[0, 0].T @ R0[0]).numpy()).magnitude()
    ang1 = Rotation.from_matrix((R_star[0, 0].T @ res.R[0]).numpy()).magnitude()
    assert np.all(ang1 < ang0) and ang1.max() < np.deg2rad(4)
    assert res.history.shape == (26, 1, 8) and torch.all(res.logit >= res.history[0])


def _random_evaluator(seed=0):
    torch.manual_seed(seed)
    cfg = EvaluatorModelConfig(backbone=PointNetConfig(npoints=(32, 8), radii=(0.02, 0.04), nsamples=(8, 8),
                                                       mlps=((16, 32), (32, 64))), global_mlp=(64, 64), head=(32,))
    return GraspEvaluator(cfg).eval()


@pytest.mark.parametrize("method", ["gradient", "metropolis"])
def test_refinement_increases_the_evaluator_score(method):
    model = _random_evaluator()
    pts = torch.rand(1, 128, 3) * 0.1 - 0.05
    R = torch.tensor(Rotation.random(32, random_state=0).as_matrix(), dtype=torch.float32)[None]
    t = torch.tensor(np.random.default_rng(0).normal(0, 0.02, (1, 32, 3)), dtype=torch.float32)
    with torch.no_grad():
        cloud = model.encode_cloud(pts)
        before = model.logits(cloud, R, t)
    cfg = RefineConfig(method=method, steps=10)
    res = refine_grasps(model, cloud, R, t, cfg, torch.Generator().manual_seed(0))
    assert torch.all(res.logit >= before - 1e-6)
    assert res.logit.mean() > before.mean() + 1e-3
    with torch.no_grad():
        assert torch.allclose(model.logits(cloud, res.R, res.t), res.logit, atol=1e-5)  # logits match the poses
    eye = torch.eye(3).expand(1, 32, 3, 3)
    assert torch.allclose(res.R.transpose(-1, -2) @ res.R, eye, atol=1e-5)
    assert all(p.grad is None for p in model.parameters())  # weights untouched


def test_zero_steps_or_none_only_score():
    model = _random_evaluator(1)
    pts = torch.rand(1, 64, 3) * 0.1
    R = torch.eye(3).expand(1, 4, 3, 3).clone()
    t = torch.zeros(1, 4, 3)
    with torch.no_grad():
        cloud = model.encode_cloud(pts)
    for cfg in (RefineConfig(steps=0), RefineConfig(method="none")):
        res = refine_grasps(model, cloud, R, t, cfg)
        assert torch.equal(res.R, R) and torch.equal(res.t, t) and res.history.shape == (1, 1, 4)
    with pytest.raises(ValueError, match="refine"):
        RefineConfig(decay=0.0)


def test_top_k_refines_only_the_best_scored_grasps():
    model = _random_evaluator(2)
    pts = torch.rand(1, 128, 3) * 0.1 - 0.05
    R = torch.tensor(Rotation.random(16, random_state=3).as_matrix(), dtype=torch.float32)[None]
    t = torch.tensor(np.random.default_rng(3).normal(0, 0.02, (1, 16, 3)), dtype=torch.float32)
    with torch.no_grad():
        cloud = model.encode_cloud(pts)
        before = model.logits(cloud, R, t)
    res = refine_grasps(model, cloud, R, t, RefineConfig(steps=5, top_k=4))
    top = set(before[0].topk(4).indices.tolist())
    moved = {i for i in range(16) if not torch.equal(res.t[0, i], t[0, i])}
    assert moved <= top and len(moved) >= 1
    rest = [i for i in range(16) if i not in top]
    assert torch.equal(res.logit[0, rest], before[0, rest]) and res.history.shape == (6, 1, 16)
    assert torch.all(res.logit >= before - 1e-6)
