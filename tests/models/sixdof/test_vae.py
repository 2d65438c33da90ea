import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dataset_gen.config import from_dict, to_dict
from dataset_gen.gripper import GripperSpec
from dataset_gen.job.storage import open_dataset
from models.checkpoint import CheckpointError
from models.sixdof.data import CloudDataConfig, VAEGraspDataset, load_views
from models.sixdof.losses import grasp_control_point_l1, kl_divergence
from models.sixdof.pointnet import PointNetConfig
from models.sixdof.vae import (
    GraspVAE,
    VAEModelConfig,
    decode_grasp,
    encode_grasp,
    load_vae,
    matrix_to_rot6d,
    rot6d_to_matrix,
)
from tests.models.synth_cloud import make_synthetic_dataset, one_thread  # noqa: F401 (autouse fixture)
from tests.models.synth_image import SYNTH_DATASET_INFO

TINY = VAEModelConfig(backbone=PointNetConfig(npoints=(32, 8), radii=(0.02, 0.04), nsamples=(8, 8),
                                              mlps=((16, 32), (32, 64))), global_mlp=(64, 64), head=(64,))


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    return make_synthetic_dataset(tmp_path_factory.mktemp("synth_vae"), num_points=128)


def test_decoded_rotations_are_orthonormal_with_det_one():
    torch.manual_seed(0)
    r6 = torch.randn(1000, 6) * torch.tensor([1.0, 1.0, 1.0, 1e-3, 1e-3, 1e-3])  # includes tiny second vectors
    r6[:10, 3:] = r6[:10, :3] * 2.0 + 1e-4  # nearly parallel inputs
    R = rot6d_to_matrix(r6.double())
    eye = torch.eye(3, dtype=torch.float64)
    assert torch.allclose(R.transpose(-1, -2) @ R, eye.expand_as(R), atol=1e-6)
    assert torch.allclose(torch.linalg.det(R), torch.ones(1000, dtype=torch.float64), atol=1e-6)
    # the network head output decodes to valid rotations too
    Rn, _, w = decode_grasp(torch.randn(7, 5, 10), 0.1, 0.08)
    assert torch.allclose(torch.linalg.det(Rn), torch.ones(7, 5), atol=1e-5)
    assert torch.all((w > 0) & (w < 0.08))


def test_rot6d_round_trip_keeps_approach_and_closing_axes():
    R = torch.tensor(Rotation.random(50, random_state=1).as_matrix())
    assert torch.allclose(rot6d_to_matrix(matrix_to_rot6d(R)), R, atol=1e-10)
    g = encode_grasp(R, torch.full((50, 3), 0.02, dtype=torch.float64), torch.full((50,), 0.04, dtype=torch.float64),
                     0.1, 0.08)
    assert g.shape == (50, 10) and torch.allclose(g[:, :3], torch.full((50, 3), 0.2, dtype=torch.float64))
    assert torch.allclose(g[:, 3:6], R[:, :, 2]) and torch.allclose(g[:, 9], torch.full((50,), 0.5, dtype=g.dtype))


def test_model_config_round_trips_through_dict():
    cfg = from_dict(VAEModelConfig, to_dict(TINY))
    assert cfg == TINY
    with pytest.raises(ValueError, match="latent_size"):
        VAEModelConfig(latent_size=0)


def test_vae_overfits_one_object(synth):
    """Reconstruction (posterior mean) of one cloud's grasps drops by a large factor."""
    torch.manual_seed(0)
    gripper = GripperSpec()
    cfg = CloudDataConfig(root=str(synth), num_points=128, grasps_per_cloud=8, augment="none")
    views = load_views(open_dataset(synth), "train", cfg.label)
    b = {k: v[None] for k, v in VAEGraspDataset(views[:1], cfg, 0, train=False)[0].items()}
    model = GraspVAE(TINY)
    opt = torch.optim.Adam(model.parameters(), lr=5e-3)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, 200)

    def recon() -> float:
        model.eval()
        with torch.no_grad():
            o = model(b["points"], b["R"], b["t"], b["width"])
        model.train()
        return grasp_control_point_l1(o["R"], o["t"], b["R"], b["t"], gripper, o["width"], b["width"],
                                      scale=0.1).mean().item()

    before = recon()
    for _ in range(200):
        o = model(b["points"], b["R"], b["t"], b["width"])
        loss = grasp_control_point_l1(o["R"], o["t"], b["R"], b["t"], gripper, o["width"], b["width"],
                                      scale=0.1).mean() + 1e-3 * kl_divergence(o["mu"], o["logvar"]).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    after = recon()
    assert after < before / 4, (before, after)


def test_checkpoint_round_trip_gives_identical_outputs(tmp_path):
    from models.sixdof.train_vae import Config, VAEModule

    torch.manual_seed(3)
    cfg = Config(model=TINY)
    module = VAEModule(cfg, TINY)
    module.dataset_info = SYNTH_DATASET_INFO
    ckpt = {"state_dict": module.state_dict()}
    module.on_save_checkpoint(ckpt)
    path = tmp_path / "vae.ckpt"
    torch.save(ckpt, path)
    loaded, meta = load_vae(str(path))
    assert meta["kind"] == "vae" and meta["stats"]["centring"] == "cloud_mean"
    assert meta["config"]["model"]["latent_size"] == 2
    pts = torch.rand(2, 128, 3) * 0.1 - 0.05
    z = torch.randn(2, 5, 2)
    module.model.eval()
    with torch.no_grad():
        a = module.model.decode(module.model.prepare_decoder(pts), z)
        b = loaded.decode(loaded.prepare_decoder(pts), z)
    for x, y in zip(a, b):
        assert torch.equal(x, y)
    with pytest.raises(CheckpointError, match="expected one of"):
        from models.sixdof.evaluator import load_evaluator

        load_evaluator(str(path))
    with pytest.raises(CheckpointError, match="not found"):
        load_vae(str(tmp_path / "missing.ckpt"))


def test_prior_samples_differ_and_are_seeded():
    model = GraspVAE(TINY).eval()
    pts = torch.rand(1, 128, 3) * 0.1
    pre = model.prepare_decoder(pts)
    z1 = model.sample_prior(1, 16, torch.Generator().manual_seed(5))
    z2 = model.sample_prior(1, 16, torch.Generator().manual_seed(5))
    assert torch.equal(z1, z2) and z1.shape == (1, 16, 2)
    with torch.no_grad():
        _, t, _ = model.decode(pre, z1)
    assert t.shape == (1, 16, 3) and torch.unique(t[0, :, 0]).numel() == 16
    assert np.isfinite(t.numpy()).all()
