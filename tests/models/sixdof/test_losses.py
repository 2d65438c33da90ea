import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dataset_gen.gripper import GripperSpec
from models.sixdof.losses import (
    KLSchedule,
    control_point_l1,
    grasp_control_point_l1,
    gripper_control_points,
    kl_divergence,
    kl_weight,
)

FLIP = torch.diag(torch.tensor([-1.0, -1.0, 1.0]))  # rotation by pi about the approach axis


def _poses(n, seed=0):
    R = torch.tensor(Rotation.random(n, random_state=seed).as_matrix(), dtype=torch.float32)
    t = torch.tensor(np.random.default_rng(seed).normal(0, 0.05, (n, 3)), dtype=torch.float32)
    return R, t


def test_control_points_match_gripper_spec(gripper):
    w = torch.tensor([0.03, 0.08])
    cp = gripper_control_points(gripper, w)
    assert np.allclose(cp[0].numpy(), gripper.control_points(0.03), atol=1e-7)
    assert np.allclose(cp[1].numpy(), gripper.control_points(0.08), atol=1e-7)
    assert np.allclose(gripper_control_points(gripper, shape=(4,))[2].numpy(), gripper.control_points())


def test_zero_for_identical_and_flipped_grasps(gripper):
    R, t = _poses(16)
    w = torch.full((16,), 0.05)
    assert torch.all(grasp_control_point_l1(R, t, R, t, gripper, w, w) == 0)
    flipped = grasp_control_point_l1(R @ FLIP, t, R, t, gripper, w, w)
    assert torch.all(flipped < 1e-7)
    # without the min over the flip the flipped grasp would be far away
    cp = gripper_control_points(gripper, w)
    a = cp @ (R @ FLIP).transpose(-1, -2) + t[:, None]
    b = cp @ R.transpose(-1, -2) + t[:, None]
    assert torch.all((a - b).abs().mean(dim=(-1, -2)) > 0.005)
    assert torch.all(control_point_l1(a, b) < 1e-7)


def test_positive_otherwise_with_known_value(gripper):
    R, t = _poses(8)
    shift = torch.tensor([0.01, 0.0, 0.0])
    d = grasp_control_point_l1(R, t + shift, R, t, gripper)  # every point moves 1 cm along x
    assert torch.allclose(d, torch.full((8,), 0.01 / 3), atol=1e-6)  # mean |dx| over 3 coords
    assert torch.allclose(grasp_control_point_l1(R, t + shift, R, t, gripper, scale=0.1), d / 0.1, atol=1e-5)
    R2 = torch.tensor(Rotation.from_rotvec([0.0, 0.3, 0.0]).as_matrix(), dtype=torch.float32)
    assert torch.all(grasp_control_point_l1(R @ R2, t, R, t, gripper) > 1e-3)
    w = torch.full((8,), 0.04)
    assert torch.all(grasp_control_point_l1(R, t, R, t, gripper, w, w + 0.01) > 1e-3)  # width differs


def test_loss_is_differentiable_in_pose_and_width(gripper):
    R, t = _poses(4)
    t_pred = (t + 0.01).requires_grad_(True)
    grasp_control_point_l1(R, t_pred, R, t, gripper).sum().backward()
    assert torch.all(torch.isfinite(t_pred.grad)) and t_pred.grad.abs().sum() > 0
    w = torch.full((4,), 0.03, requires_grad=True)
    grasp_control_point_l1(R, t, R, t, gripper, w, torch.full((4,), 0.05)).sum().backward()
    assert torch.all(w.grad < 0)  # opening wider reduces the loss


def test_kl_divergence_known_values():
    mu, logvar = torch.zeros(3, 2), torch.zeros(3, 2)
    assert torch.all(kl_divergence(mu, logvar) == 0)
    mu = torch.tensor([[1.0, 2.0]])
    assert kl_divergence(mu, torch.zeros(1, 2)).item() == pytest.approx(0.5 * (1 + 4))
    lv = torch.tensor([[np.log(2.0), 0.0]], dtype=torch.float32)
    assert kl_divergence(torch.zeros(1, 2), lv).item() == pytest.approx(0.5 * (2 - 1 - np.log(2)), rel=1e-5)


def test_kl_weight_schedules():
    lin = KLSchedule(weight=0.1, schedule="linear", warmup_steps=100, start=0.0)
    assert [kl_weight(s, lin) for s in (0, 50, 100, 1000)] == pytest.approx([0.0, 0.05, 0.1, 0.1])
    cos = KLSchedule(weight=0.1, schedule="cosine", warmup_steps=100)
    assert kl_weight(50, cos) == pytest.approx(0.05) and kl_weight(0, cos) == 0.0
    assert kl_weight(0, KLSchedule(weight=0.3, schedule="constant")) == 0.3
    with pytest.raises(ValueError, match="kl"):
        KLSchedule(weight=-1.0)


def test_flip_order_matches_gripper_spec():
    g = GripperSpec()
    assert np.allclose(g.control_points() @ FLIP.numpy().T, g.flipped_control_points())
