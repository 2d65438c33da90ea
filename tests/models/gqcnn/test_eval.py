"""Metrics against scikit-learn / scipy, and the learned-vs-analytic evaluation report."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from scipy.stats import spearmanr
from sklearn import metrics as skm
from sklearn.calibration import calibration_curve

import eval as eval_cli
from dataset_gen.config import from_dict
from dataset_gen.job.storage import open_dataset
from models import metrics
from models.checkpoint import CheckpointError
from models.gqcnn import eval as gqcnn_eval
from models.gqcnn.net import GQCNN, GQCNNConfig, GQCNNInputError, NormStats
from tests.models.synth_image import write_gqcnn_checkpoint, write_synthetic_image_dataset

PNGS = ("roc.png", "pr.png", "reliability.png", "confusion.png", "crops_confident.png")


# ----------------------------------------------------------------------------------------------- metrics
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_metrics_match_sklearn_on_random_data(seed):
    rng = np.random.default_rng(seed)
    n = 300
    y = rng.random(n) < 0.3
    score = np.clip(0.3 * y + rng.normal(0.35, 0.25, n), 0, 1)
    score[:60] = np.round(score[:60], 1)  # ties
    rep = metrics.binary_report(y, score, threshold=0.5)
    pred = score >= 0.5
    assert rep.accuracy == pytest.approx(skm.accuracy_score(y, pred))
    assert rep.precision == pytest.approx(skm.precision_score(y, pred))
    assert rep.recall == pytest.approx(skm.recall_score(y, pred))
    assert rep.f1 == pytest.approx(skm.f1_score(y, pred))
    assert rep.roc_auc == pytest.approx(skm.roc_auc_score(y, score), abs=1e-12)
    assert rep.average_precision == pytest.approx(skm.average_precision_score(y, score), abs=1e-12)
    assert [rep.tn, rep.fp, rep.fn, rep.tp] == skm.confusion_matrix(y, pred).ravel().tolist()
    fpr, tpr, thr = metrics.roc_curve(y, score)
    sk_fpr, sk_tpr, sk_thr = skm.roc_curve(y, score, drop_intermediate=False)
    np.testing.assert_allclose(fpr, sk_fpr)
    np.testing.assert_allclose(tpr, sk_tpr)
    np.testing.assert_allclose(thr[1:], sk_thr[1:])
    p, r, t = metrics.precision_recall_curve(y, score)
    sk_p, sk_r, sk_t = skm.precision_recall_curve(y, score)
    np.testing.assert_allclose(p, sk_p)
    np.testing.assert_allclose(r, sk_r)
    np.testing.assert_allclose(t, sk_t)
    rel = metrics.reliability_bins(y, score, 10)
    prob_true, prob_pred = calibration_curve(y, score, n_bins=10)
    ok = rel.count > 0
    np.testing.assert_allclose(rel.frac_pos[ok], prob_true)
    np.testing.assert_allclose(rel.mean_pred[ok], prob_pred)
    ece = np.sum(rel.count[ok] / n * np.abs(prob_true - prob_pred))
    assert rep.ece == pytest.approx(ece)
    other = rng.normal(size=n)
    other[::7] = 0.0  # ties
    assert metrics.spearman(score, other) == pytest.approx(spearmanr(score, other).statistic, abs=1e-12)


def test_metrics_known_answers_and_undefined_cases():
    y = np.array([0, 0, 1, 1])
    assert metrics.roc_auc(y, np.array([0.1, 0.2, 0.8, 0.9])) == 1.0
    assert metrics.roc_auc(y, np.array([0.9, 0.8, 0.2, 0.1])) == 0.0
    assert metrics.roc_auc(y, np.full(4, 0.5)) == 0.5
    assert metrics.average_precision(y, np.array([0.1, 0.2, 0.8, 0.9])) == 1.0
    assert np.isnan(metrics.roc_auc(np.ones(4), np.arange(4.0)))  # one class: undefined, not 0
    assert np.isnan(metrics.average_precision(np.zeros(4), np.arange(4.0)))
    c = metrics.confusion(y, np.zeros(4), threshold=0.5)
    assert np.isnan(c.precision) and c.recall == 0.0 and c.accuracy == 0.5  # no predicted positive
    assert np.isnan(metrics.spearman(np.ones(5), np.arange(5.0)))
    assert metrics.expected_calibration_error(np.array([1, 0]), np.array([1.0, 0.0])) == 0.0
    assert metrics.expected_calibration_error(np.array([0, 0]), np.array([1.0, 1.0])) == 1.0
    empty = metrics.binary_report(np.zeros(0, bool), np.zeros(0))
    assert empty.n == 0 and np.isnan(empty.accuracy) and np.isnan(empty.roc_auc)
    with pytest.raises(metrics.MetricsError, match="binary"):
        metrics.roc_auc(np.array([0, 2]), np.array([0.1, 0.2]))
    with pytest.raises(metrics.MetricsError, match="finite"):
        metrics.roc_auc(np.array([0, 1]), np.array([0.1, np.nan]))
    with pytest.raises(metrics.MetricsError, match="probabilities"):
        metrics.reliability_bins(np.array([0, 1]), np.array([0.1, 1.2]))


# ----------------------------------------------------------------------------------------------- evaluation
@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("eval")
    root = write_synthetic_image_dataset(tmp / "data", splits=("train", "val", "test", "test"), seed=4)
    torch.manual_seed(0)
    model = GQCNN(GQCNNConfig(conv_channels=(4, 4, 8, 8), image_fc=16, pose_fc=4, merge_fc=16))
    model.set_stats(NormStats(crop_mean=0.02, crop_std=0.017, depth_mean=0.65, depth_std=0.09, n_crops=1))
    label = {"rules": {"analytic/robust_epsilon": {">": 0.00025}}, "combine": "all", "nan_policy": "strict"}
    ckpt = write_gqcnn_checkpoint(model, tmp / "m.ckpt", config={"data": {"root": str(root), "label": label}},
                                  root=root)
    return tmp, root, model, ckpt


def _test_rows(root):
    ds = open_dataset(root)
    parts = [ds.read(s) for s in ds.shards("image", "test")]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def test_eval_report_values_and_files(setup):
    tmp, root, model, ckpt = setup
    # the synthetic set is on the robust-epsilon scale of old: score it with robust epsilon as the analytic baseline
    cfg = from_dict(gqcnn_eval.Config, {
        "checkpoint": str(ckpt), "out": str(tmp / "rep"), "threads": 1,
        "labels": {"analytic": {"rules": {"analytic/robust_epsilon": {">": 0.00025}}},
                   "physics": {"rules": {"physics/success_rate": {">=": 0.5}}}},
        "analytic_score": "analytic/robust_epsilon", "analytic_threshold": 0.00025,
        "spearman_keys": ["analytic/robust_epsilon", "physics/success_rate"]})
    path = gqcnn_eval.evaluate(cfg)
    rep = json.loads(open(path).read())
    for name in PNGS + ("report.md",):
        f = tmp / "rep" / name
        assert f.is_file() and f.stat().st_size > 1000, name
    rows = _test_rows(root)
    eps, sr = rows["label/analytic/robust_epsilon"], rows["label/physics/success_rate"]
    assert rep["dataset"] == str(root) and rep["n_crops"] == 128 and rep["n_objects"] == 2
    assert rep["trained_label"] == "analytic/robust_epsilon > 0.00025"
    lab = rep["labels"]["analytic"]
    assert lab["available"] and lab["defined"] == np.isfinite(eps).sum() and lab["dropped_nan"] == np.isnan(eps).sum()
    assert lab["positives"] == (eps > 0.00025).sum()
    # the learned score against the analytic label equals a direct computation
    p = model.predict(rows["crop"], rows["grasp_depth"]).astype(np.float64)
    ok = np.isfinite(eps)
    direct = metrics.binary_report(eps[ok] > 0.00025, p[ok]).to_dict()
    got = rep["predictors"]["gqcnn"]["analytic"]
    for k, v in direct.items():
        assert got[k] == pytest.approx(v), k
    per = [skm.roc_auc_score(eps[ok & (rows["object_index"] == o)] > 0.00025, p[ok & (rows["object_index"] == o)])
           for o in np.unique(rows["object_index"])
           if 0 < (eps[ok & (rows["object_index"] == o)] > 0.00025).sum() < (ok & (rows["object_index"] == o)).sum()]
    assert got["n_objects_auc"] == len(per) > 0 and got["roc_auc_per_object"] == pytest.approx(np.mean(per))
    # the analytic score against physics: robust epsilon as a score, thresholded at analytic_threshold, no ECE
    ok = np.isfinite(eps) & np.isfinite(sr)
    direct = metrics.binary_report(sr[ok] >= 0.5, eps[ok], threshold=0.00025, is_probability=False)
    got = rep["predictors"]["robust_epsilon"]["physics"]
    assert got["roc_auc"] == pytest.approx(direct.roc_auc) and got["accuracy"] == pytest.approx(direct.accuracy)
    assert got["n"] == ok.sum() and got["ece"] is None
    assert rep["predictors"]["robust_epsilon"]["analytic"] == {
        "available": False, "reason": "label is defined by this score (circular)"}
    rho = {(e["score"], e["against"]): e for e in rep["spearman"]}
    ok = np.isfinite(eps)
    assert rho[("gqcnn", "analytic/robust_epsilon")]["rho"] == pytest.approx(metrics.spearman(p[ok], eps[ok]))
    assert rho[("robust_epsilon", "physics/success_rate")]["available"]
    assert set(rep["reliability"]) == {"gqcnn vs analytic", "gqcnn vs physics"}
    md = (tmp / "rep" / "report.md").read_text()
    assert "| gqcnn | analytic | 1" in md and "Dex-Net 2.0" in md and "unavailable" in md


@pytest.mark.parametrize("variant", ["absent", "all_nan"])
def test_missing_physics_is_unavailable_not_zero(setup, variant):
    tmp, _, model, ckpt = setup
    root = write_synthetic_image_dataset(tmp / f"nophys_{variant}", splits=("train", "test"), physics=False
                                         if variant == "absent" else True, physics_all_nan=variant == "all_nan")
    cfg = from_dict(gqcnn_eval.Config, {"checkpoint": str(ckpt), "data": {"root": str(root)}, "threads": 1,
                                        "out": str(tmp / f"rep_{variant}")})
    rep = json.loads(open(gqcnn_eval.evaluate(cfg)).read())
    phys = rep["labels"]["physics"]
    assert phys["available"] is False
    assert ("not in the dataset" if variant == "absent" else "all 64 rows are NaN") in phys["reason"]
    assert rep["predictors"]["gqcnn"]["physics"]["available"] is False
    assert rep["predictors"]["gqcnn"]["analytic"]["available"] is True
    for name in PNGS:
        assert (tmp / f"rep_{variant}" / name).is_file()


def test_eval_cli_and_errors(setup, tmp_path, capsys):
    tmp, root, model, ckpt = setup
    out = tmp_path / "cli"
    assert eval_cli.main(["--config", "configs/eval/gqcnn_tiny.yaml", f"checkpoint={ckpt}", f"out={out}",
                          "threads=1"]) == 0
    printed = capsys.readouterr().out
    assert "held-out ROC-AUC vs analytic label" in printed and "eval.py: done:" in printed
    assert (out / "report.json").is_file()
    (machine,) = json.loads((out / "environment.json").read_text())["environments"]  # where it was made
    assert machine["versions"]["torch"] and machine["torch_cpu_capability"]
    # a checkpoint of another kind
    other = {"state_dict": {}}
    other["graspq"] = {"kind": "vae", "config": {}, "model_args": {}}
    torch.save(other, tmp_path / "vae.ckpt")
    with pytest.raises(CheckpointError, match="expected one of \\['gqcnn'\\]"):
        gqcnn_eval.evaluate(from_dict(gqcnn_eval.Config, {"checkpoint": str(tmp_path / "vae.ckpt")}))
    assert eval_cli.main(["--config", "configs/eval/gqcnn_tiny.yaml", f"checkpoint={tmp_path / 'vae.ckpt'}"]) == 2
    assert "'vae' model" in capsys.readouterr().err
    # crops of another size than the model's
    small = write_synthetic_image_dataset(tmp_path / "small", splits=("train", "test"), im_size=28)
    cfg = from_dict(gqcnn_eval.Config, {"checkpoint": str(ckpt), "data": {"root": str(small)},
                                        "out": str(tmp_path / "s")})
    with pytest.raises(GQCNNInputError, match=r"obj_00001_000.npz: crop: expected shape \(N, 32, 32\)"):
        gqcnn_eval.evaluate(cfg)


def test_per_object_auc_known_answers():
    y = np.array([0, 1, 0, 1, 1, 1, 0, 0], bool)
    s = np.array([0.1, 0.9, 0.8, 0.2, 0.5, 0.6, 0.3, 0.4])
    g = np.array([0, 0, 1, 1, 2, 2, 3, 3])  # object 0 perfect (1), 1 inverted (0); 2 and 3 single-class: skipped
    assert metrics.per_object_auc(y, s, g) == (0.5, 2)
    auc, n = metrics.per_object_auc(y[4:], s[4:], g[4:])
    assert np.isnan(auc) and n == 0
