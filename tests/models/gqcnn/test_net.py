"""GQ-CNN module: shapes, normalisation inside the model, input errors, checkpoint round trip and kind checks."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from models.checkpoint import CheckpointError
from models.gqcnn.net import GQCNN, GQCNNConfig, GQCNNInputError, NormStats
from tests.models.synth_image import synthetic_crops, write_gqcnn_checkpoint

TINY = GQCNNConfig(conv_channels=(4, 4, 8, 8), image_fc=16, pose_fc=4, merge_fc=16)
STATS = NormStats(crop_mean=0.01, crop_std=0.02, depth_mean=0.65, depth_std=0.08, n_crops=10)


@pytest.fixture
def model() -> GQCNN:
    torch.manual_seed(0)
    m = GQCNN(TINY)
    m.set_stats(STATS)
    return m.eval()


@pytest.fixture
def inputs(rng):
    crops, depth, _ = synthetic_crops(rng, 20)
    return crops, depth


def test_predict_shapes_and_range(model, inputs):
    crops, depth = inputs
    p = model.predict(crops, depth, batch_size=7)
    assert p.shape == (20,) and p.dtype == np.float32
    assert np.all((p > 0) & (p < 1))
    # batching does not change the answer; logits agree with the probabilities
    np.testing.assert_allclose(p, model.predict(crops, depth, batch_size=1000), rtol=0, atol=1e-6)
    with torch.no_grad():
        logits = model(torch.from_numpy(crops), torch.from_numpy(depth)).numpy()
    np.testing.assert_allclose(p, 1 / (1 + np.exp(-logits)), atol=1e-6)
    assert model.predict(crops[:0], depth[:0]).shape == (0,)


def test_normalisation_matches_hand_computation(model, inputs):
    crops, depth = inputs
    crops = crops.copy()
    crops[0, :3, :3] = 0.0  # missing readings -> grasp depth
    crops[1, 5, 5] = np.nan
    filled = np.where(crops > 0, crops, depth[:, None, None])
    x = ((filled - depth[:, None, None]) - STATS.crop_mean) / STATS.crop_std
    z = (depth - STATS.depth_mean) / STATS.depth_std
    with torch.no_grad():
        h = torch.cat([model.image_fc(model.image(torch.from_numpy(x[:, None].astype(np.float32)))),
                       model.pose_fc(torch.from_numpy(z[:, None].astype(np.float32)))], 1)
        manual = torch.sigmoid(model.merge(h).squeeze(1)).numpy()
    np.testing.assert_allclose(model.predict(crops, depth), manual, atol=1e-6)


def test_grasp_depth_normalisation_is_shift_invariant_without_pose_stream(model, inputs):
    """With the pose stream silenced, moving the whole scene and the grasp 5 cm away changes nothing."""
    crops, depth = inputs
    with torch.no_grad():
        model.merge[0].weight[:, TINY.image_fc:] = 0.0
    far = np.where(crops > 0, crops + 0.05, 0.0)  # missing readings stay missing
    p0 = model.predict(crops, depth)
    p1 = model.predict(far, depth + 0.05)
    np.testing.assert_allclose(p0, p1, atol=2e-6)
    # mean_std normalisation does see the absolute depth
    torch.manual_seed(0)
    m2 = GQCNN(GQCNNConfig(**{**TINY.__dict__, "normalisation": "mean_std"}))
    m2.set_stats(STATS)
    with torch.no_grad():
        m2.merge[0].weight[:, TINY.image_fc:] = 0.0
    assert np.abs(m2.predict(crops, depth) - m2.predict(far, depth + 0.05)).max() > 1e-4


def test_wrong_inputs_raise_clear_errors(model, inputs):
    crops, depth = inputs
    with pytest.raises(GQCNNInputError, match=r"crop: expected shape \(N, 32, 32\).*\(20, 28, 28\)"):
        model.predict(crops[:, :28, :28], depth)
    with pytest.raises(GQCNNInputError, match=r"depth: the grasp depth \(N,\) in metres is required"):
        model.predict(crops, None)
    with pytest.raises(GQCNNInputError, match=r"depth: expected shape \(20,\)"):
        model.predict(crops, depth[:5])
    with pytest.raises(GQCNNInputError, match="crop: expected shape"):
        model.predict(crops[0], depth[:1])
    with pytest.raises(GQCNNInputError, match="numeric"):
        model.predict(np.array([["a"]]), depth)
    assert issubclass(GQCNNInputError, ValueError)


def test_config_validation():
    with pytest.raises(ValueError, match="one entry per conv layer"):
        GQCNNConfig(conv_channels=(8, 8), conv_kernels=(3,), conv_strides=(1, 1), pool=(1, 1))
    with pytest.raises(ValueError, match="divide im_size"):
        GQCNNConfig(im_size=30, pool=(1, 2, 1, 2))
    with pytest.raises(ValueError, match="odd"):
        GQCNNConfig(conv_kernels=(4, 3, 3, 3))
    with pytest.raises(ValueError, match="positive standard deviations"):
        GQCNN(TINY).set_stats(NormStats(crop_std=0.0))


def test_checkpoint_round_trip_is_bitwise(model, inputs, tmp_path):
    crops, depth = inputs
    path = write_gqcnn_checkpoint(model, tmp_path / "m.ckpt", config={"seed": 3})
    back = GQCNN.from_checkpoint(path)
    assert not back.training
    assert back.cfg == TINY
    assert back.stats() == STATS
    assert np.array_equal(back.predict(crops, depth), model.predict(crops, depth))
    for (k, a), (_, b) in zip(model.state_dict().items(), back.state_dict().items()):
        assert torch.equal(a, b), k


def test_default_model_is_small():
    m = GQCNN()
    buf = io.BytesIO()
    torch.save(m.state_dict(), buf)
    assert buf.tell() < 20e6 / 10  # well under the 20 MB budget (optimiser state at most triples it)
    assert m.cfg.feature_side == 4


def test_wrong_kind_and_bad_checkpoints(tmp_path, model):
    ckpt = {"state_dict": {}}
    ckpt["graspq"] = {"kind": "vae", "config": {}, "model_args": {}}
    torch.save(ckpt, tmp_path / "vae.ckpt")
    with pytest.raises(CheckpointError, match=r"vae.ckpt: checkpoint is a 'vae' model, expected one of \['gqcnn'\]"):
        GQCNN.from_checkpoint(tmp_path / "vae.ckpt")
    with pytest.raises(CheckpointError, match="expected 'gqcnn'"):
        GQCNN.from_loaded(ckpt, where="x")
    torch.save({"state_dict": {}}, tmp_path / "plain.ckpt")
    with pytest.raises(CheckpointError, match="not a graspq checkpoint"):
        GQCNN.from_checkpoint(tmp_path / "plain.ckpt")
    (tmp_path / "junk.ckpt").write_bytes(b"junk")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        GQCNN.from_checkpoint(tmp_path / "junk.ckpt")
    with pytest.raises(CheckpointError, match="not found"):
        GQCNN.from_checkpoint(tmp_path / "missing.ckpt")
    assert issubclass(CheckpointError, ValueError)


def test_damaged_diverged_and_incomplete_checkpoints_are_refused(tmp_path, model):
    """torch.load reads a damaged tensor or a NaN weight without complaint: the loader must not."""
    path = write_gqcnn_checkpoint(model, tmp_path / "m.ckpt", config={})
    raw = bytearray(path.read_bytes())
    mid = len(raw) // 2
    raw[mid:mid + 64] = bytes(64)  # zero 64 bytes inside the archive (a tensor's data)
    (tmp_path / "damaged.ckpt").write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match=r"damaged.ckpt: damaged checkpoint: the bytes of .* checksum"):
        GQCNN.from_checkpoint(tmp_path / "damaged.ckpt")
    ckpt = torch.load(path, weights_only=True)
    name = next(k for k, v in ckpt["state_dict"].items() if v.is_floating_point() and v.numel() > 1)
    ckpt["state_dict"][name][0] = float("nan")
    torch.save(ckpt, tmp_path / "nan.ckpt")
    with pytest.raises(CheckpointError, match=rf"nan.ckpt: weight '{name[len('model.'):]}' holds NaN or inf"):
        GQCNN.from_checkpoint(tmp_path / "nan.ckpt")
    ckpt = torch.load(path, weights_only=True)
    ckpt["state_dict"].pop(name)
    torch.save(ckpt, tmp_path / "missing_weight.ckpt")
    with pytest.raises(CheckpointError, match=r"weights do not match the stored model_args \(Missing key"):
        GQCNN.from_checkpoint(tmp_path / "missing_weight.ckpt")
    ckpt = torch.load(path, weights_only=True)
    del ckpt["graspq"]["model_args"]
    torch.save(ckpt, tmp_path / "no_args.ckpt")
    with pytest.raises(CheckpointError, match="no_args.ckpt: checkpoint lacks its model_args"):
        GQCNN.from_checkpoint(tmp_path / "no_args.ckpt")


def test_a_checkpoint_written_without_crc32_still_loads(tmp_path, model):
    """torch.serialization.set_crc32_options(False) stores CRC 0: nothing to check, not a damaged file."""
    path = write_gqcnn_checkpoint(model, tmp_path / "m.ckpt", config={})
    ckpt = torch.load(path, weights_only=True)
    torch.serialization.set_crc32_options(False)
    try:
        torch.save(ckpt, tmp_path / "nocrc.ckpt")
    finally:
        torch.serialization.set_crc32_options(True)
    back = GQCNN.from_checkpoint(tmp_path / "nocrc.ckpt")
    for (k, a), (_, b) in zip(model.state_dict().items(), back.state_dict().items()):
        assert torch.equal(a, b), k
