import csv
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import eval as eval_cli
import train as train_cli
from models.benchmark.sampler_metrics import (
    coverage_matrix,
    curve_area,
    pool_curves,
    rotation_angle,
    success_coverage_curve,
)
from models.checkpoint import read_checkpoint
from models.label_rules import LabelConfig
from models.sixdof.sampler import CloudError, GraspSampler6DoF
from tests.models.synth_cloud import make_synthetic_dataset, one_thread  # noqa: F401 (autouse fixture)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Synthetic dataset + the two tiny configs trained through train.main."""
    tmp = tmp_path_factory.mktemp("sampler")
    root = make_synthetic_dataset(tmp / "data", num_points=256)
    outs = {}
    for kind in ("vae", "evaluator"):
        out = tmp / kind
        rc = train_cli.main(["--config", f"configs/train/{kind}_tiny.yaml", f"data.root={root}", f"out={out}"])
        assert rc == 0
        outs[kind] = out
    return root, outs, tmp


def test_train_main_writes_config_checkpoints_and_logs(trained):
    _, outs, _ = trained
    for kind, out in outs.items():
        assert (out / "config.yaml").is_file() and "kind: " + kind in (out / "config.yaml").read_text()
        for name in ("best.ckpt", "last.ckpt"):
            ckpt = read_checkpoint(out / "checkpoints" / name, (kind,))
            meta = ckpt["graspq"]
            assert meta["config"]["kind"] == kind and meta["stats"]["num_points"] == 256
            assert meta["model_args"]["backbone"]["npoints"] == [64, 16]
        rows = list(csv.DictReader(open(out / "logs" / "metrics.csv")))
        val = [float(r["val/loss"]) for r in rows if r.get("val/loss")]
        assert len(val) == 2 and all(np.isfinite(val))  # one validation per epoch


def test_resume_continues_from_last_checkpoint(trained):
    root, outs, _ = trained
    out = outs["vae"]
    before = read_checkpoint(out / "checkpoints" / "last.ckpt")
    rc = train_cli.main(["--config", "configs/train/vae_tiny.yaml", f"data.root={root}", f"out={out}",
                         "trainer.max_epochs=3"])
    assert rc == 0
    after = read_checkpoint(out / "checkpoints" / "last.ckpt")
    assert after["global_step"] == before["global_step"] * 3 // 2  # one more epoch, not three new ones
    epochs = {int(r["epoch"]) for r in csv.DictReader(open(out / "logs" / "metrics.csv"))}
    assert epochs == {0, 1, 2}  # the first run's rows are kept, the resumed epoch appended


def test_sampler_api_outputs_valid_sorted_seeded_grasps(trained):
    root, outs, _ = trained
    sampler = GraspSampler6DoF.from_checkpoints(outs["vae"] / "checkpoints" / "best.ckpt",
                                                outs["evaluator"] / "checkpoints" / "best.ckpt")
    from dataset_gen.job.storage import open_dataset

    ds = open_dataset(root)
    pts = ds.read(ds.shards("cloud", "test")[0])["points"][0]
    T, w, s = sampler.sample(pts, 16, rng=0, refine_steps=2)
    assert T.shape == (16, 4, 4) and w.shape == (16,) and s.shape == (16,)
    R = T[:, :3, :3]
    assert np.allclose(R.transpose(0, 2, 1) @ R, np.eye(3), atol=1e-6) and np.allclose(np.linalg.det(R), 1.0)
    assert np.all(np.diff(s) <= 0) and np.all((s >= 0) & (s <= 1))
    assert np.all((w >= 0) & (w <= 0.08))
    assert np.all(np.linalg.norm(T[:, :3, 3] - pts.mean(0), axis=1) < 0.3)  # near the cloud (camera frame)
    T2, _, s2 = sampler.sample(pts, 16, rng=0, refine_steps=2)
    assert np.array_equal(T, T2) and np.array_equal(s, s2)
    d = sampler.sample_detailed(pts, 8, rng=1, refine_steps=3)
    assert d.history.shape == (4, 8) and np.all(d.score >= d.score_initial - 1e-6)
    assert np.allclose(sampler.score(pts, d.T_cam_grasp, rng=1), d.score, atol=1e-5)
    assert sampler.num_points == 256


def test_bad_clouds_raise_clear_errors(trained):
    _, outs, _ = trained
    sampler = GraspSampler6DoF.from_checkpoints(outs["vae"] / "checkpoints" / "best.ckpt",
                                                outs["evaluator"] / "checkpoints" / "best.ckpt")
    good = np.random.default_rng(0).normal(0, 0.02, (300, 3)) + [0, 0, 0.5]
    with pytest.raises(CloudError, match="empty"):
        sampler.sample(np.zeros((0, 3)), 4, rng=0)
    nan = good.copy()
    nan[5] = np.nan
    with pytest.raises(CloudError, match="1 of 300 points are NaN"):
        sampler.sample(nan, 4, rng=0)
    with pytest.raises(CloudError, match="only 10 points, need at least 32"):
        sampler.sample(good[:10], 4, rng=0)
    with pytest.raises(CloudError, match=r"shape \(P, 3\)"):
        sampler.sample(good[:, :2], 4, rng=0)
    assert issubclass(CloudError, ValueError)
    from models.checkpoint import CheckpointError

    with pytest.raises(CheckpointError, match="expected one of"):
        GraspSampler6DoF.from_checkpoints(outs["evaluator"] / "checkpoints" / "best.ckpt",
                                          outs["vae"] / "checkpoints" / "best.ckpt")


def test_eval_main_writes_report_with_baselines(trained):
    root, outs, tmp = trained
    out = tmp / "eval"
    rc = eval_cli.main(["--config", "configs/eval/sampler_tiny.yaml", f"data.root={root}", f"out={out}",
                        f"vae_checkpoint={outs['vae'] / 'checkpoints' / 'best.ckpt'}",
                        f"evaluator_checkpoint={outs['evaluator'] / 'checkpoints' / 'best.ckpt'}"])
    assert rc == 0
    report = json.loads((out / "report.json").read_text())
    assert set(report["methods"]) == {"vae", "vae_refined", "random", "antipodal"}
    assert report["num_objects"] == 1 and report["num_views"] == 2
    m = report["methods"]
    for v in m.values():
        assert 0 <= v["success_rate"] <= 1 and v["num_samples"] == 48
        assert len(v["curve"]["thresholds"]) == 4
    # the analytic sampler on the true mesh beats random poses by far
    assert m["antipodal"]["success_rate"] > 0.5 > m["random"]["success_rate"]
    assert m["antipodal"]["coverage"] > m["random"]["coverage"]
    hist = report["refine_history"]
    assert len(hist) == 4
    for name in ("report.md", "success_coverage.png", "refine_history.png", "grasps_3d_0.png", "config.yaml"):
        assert (out / name).is_file(), name
    assert "| antipodal |" in (out / "report.md").read_text()
    for v in m.values():  # areas and planner collisions are reported for every method
        assert v["curve_area"] is None or 0 <= v["curve_area"] <= 1
        assert 0 <= v["plan_collision_fraction"] <= 1
    ps = report["plan_seconds_per_view"]
    assert 0 < ps["p50"] <= ps["p95"] and "Planner order" in (out / "report.md").read_text()
    er = report["evaluator_ranking"]  # the evaluator scored every labelled grasp of the evaluated views
    assert set(er) == {"vs_label", "vs_physics"} and er["vs_label"]["n"] > 0
    assert "Evaluator on the views' labelled grasps" in (out / "report.md").read_text()
    sr = report["split_ranking"]  # and every stored grasp of the split against the stored labels
    assert sr["views"] >= report["num_views"] and sr["vs_label"]["n"] >= er["vs_label"]["n"]
    assert sr["reference_vs_physics"]["auc"] == 1.0
    assert "Every stored grasp of the split" in (out / "report.md").read_text()


def test_evaluator_ranking_pools_and_averages_per_object():
    from models.benchmark.sampler_eval import evaluator_ranking

    scores = [np.array([0.1, 0.9, 0.5]), np.array([0.8, 0.2, 0.7])]
    labels = [np.array([0.0, 1.0, np.nan]), np.array([0.0, 1.0, 1.0])]
    groups = [np.zeros(3), np.ones(3)]
    r = evaluator_ranking(scores, labels, groups)  # object 0: perfect (1.0); object 1: 0.8 > 0.2, 0.7 -> 0.0
    assert r["n"] == 5 and r["positives"] == 3 and r["n_objects"] == 2
    assert r["auc_per_object"] == pytest.approx(0.5)
    assert r["auc"] == pytest.approx(4 / 6)  # pooled: positives 0.9, 0.2, 0.7 vs negatives 0.1, 0.8
    assert evaluator_ranking([np.ones(2)], [np.ones(2)], [np.zeros(2)])["auc"] is None  # one class only


def test_rotation_angle_and_coverage_known_answers():
    R = Rotation.from_rotvec([[0, 0, 0], [0, 0.5, 0], [0, 0, np.pi]]).as_matrix()
    ang = rotation_angle(R, R[:1], flip_symmetric=False)[:, 0]
    assert np.allclose(ang, [0, 0.5, np.pi])
    assert np.allclose(rotation_angle(R, R[:1])[:, 0], [0, 0.5, 0])  # pi about z is the jaw flip
    T_ref = np.tile(np.eye(4), (2, 1, 1))
    T_ref[1, :3, 3] = [0.1, 0, 0]
    T_s = np.tile(np.eye(4), (3, 1, 1))
    T_s[0, :3, 3] = [0.01, 0, 0]  # covers ref 0
    T_s[1, :3, 3] = [0.1, 0.03, 0]  # too far from ref 1
    T_s[2, :3, :3] = Rotation.from_rotvec([0.8, 0, 0]).as_matrix()  # right place, wrong angle
    cov = coverage_matrix(T_ref, T_s, 0.02, np.deg2rad(30))
    assert cov.tolist() == [[True, False, False], [False, False, False]]
    c = success_coverage_curve(np.array([0.9, 0.2, 0.6]), np.array([True, False, True]), cov, [0.0, 0.5, 0.95])
    assert c.kept.tolist() == [3, 2, 0] and np.allclose(c.success[:2], [2 / 3, 1.0]) and np.isnan(c.success[2])
    assert np.allclose(c.coverage, [0.5, 0.5, 0.0])
    empty = success_coverage_curve(np.array([0.1]), np.array([False]), np.zeros((0, 1), bool), [0.0, 0.5, 0.95])
    pooled = pool_curves([c, empty])
    assert pooled.kept.tolist() == [4, 2, 0] and np.isclose(pooled.success[0], 0.5)
    assert np.allclose(pooled.coverage, [0.5, 0.5, 0.0])  # the cloud without references does not count


def test_success_coverage_curve_and_area_on_a_scripted_case():
    """Four samples each covering one of four references; the two best-scored succeed.

    Thresholds 0, 0.6, 0.8 keep 4, 2, 1 samples: (coverage, success) = (1, 0.5), (0.5, 1), (0.25, 1). The area
    over coverage [0, 1], held at success 1 left of 0.25: 0.25 * 1 + 0.25 * 1 + 0.5 * (1 + 0.5) / 2 = 0.875.
    """
    T_ref = np.tile(np.eye(4), (4, 1, 1))
    T_ref[:, 0, 3] = [0.0, 0.1, 0.2, 0.3]
    T_s = T_ref.copy()
    T_s[:, 1, 3] = 0.005  # 5 mm off: within 2 cm
    covers = coverage_matrix(T_ref, T_s, 0.02, np.deg2rad(30))
    assert np.array_equal(covers, np.eye(4, dtype=bool))
    c = success_coverage_curve(np.array([0.9, 0.7, 0.5, 0.3]), np.array([True, True, False, False]), covers,
                               [0.0, 0.6, 0.8])
    assert c.kept.tolist() == [4, 2, 1]
    assert np.allclose(c.coverage, [1.0, 0.5, 0.25]) and np.allclose(c.success, [0.5, 1.0, 1.0])
    assert curve_area(c) == pytest.approx(0.875)
    # a perfect method has area 1, a method that covers nothing area 0, an undefined curve NaN
    perfect = success_coverage_curve(np.ones(4), np.ones(4, bool), covers, [0.0, 0.5])
    assert curve_area(perfect) == pytest.approx(1.0)
    nothing = success_coverage_curve(np.ones(4), np.ones(4, bool), np.zeros((4, 4), bool), [0.0])
    assert curve_area(nothing) == 0.0
    assert np.isnan(curve_area(success_coverage_curve(np.ones(1), np.ones(1, bool), np.zeros((0, 1), bool), [0.0])))
    # thresholds above every score keep nothing (NaN success): those points are left out, the area is unchanged
    more = success_coverage_curve(np.array([0.9, 0.7, 0.5, 0.3]), np.array([True, True, False, False]), covers,
                                  [0.0, 0.6, 0.8, 0.95])
    assert curve_area(more) == pytest.approx(0.875)


def test_split_ranking_scores_every_stored_grasp_against_the_stored_labels(tmp_path):
    from dataset_gen.job.storage import open_dataset
    from models.benchmark.sampler_ranking import SplitRankingConfig, split_ranking

    root = make_synthetic_dataset(tmp_path / "d", splits=("test", "test", "train"), num_points=128, views_per_pose=1)
    reader = open_dataset(root)
    stored, views = {}, 0
    for shard in reader.shards("cloud", "test"):
        data = reader.read(shard)
        views += len(data["points"])
        for T, m in zip(data["grasp_pose"], data["label/analytic/gfo_margin"]):
            stored[np.asarray(T, np.float64).round(6).tobytes()] = float(m)

    class Lookup:  # an "evaluator" that knows the stored label column, or a constant one
        def __init__(self, constant=None):
            self.constant = constant

        def score(self, points, T, seed):
            if self.constant is not None:
                return np.full(len(T), self.constant)
            return np.array([stored[np.asarray(t).round(6).tobytes()] for t in T])

    label, rc = LabelConfig(), SplitRankingConfig()
    perfect = split_ranking(reader, "test", label, rc, Lookup(), np.random.default_rng(0))
    assert perfect["views"] == views and perfect["vs_label"]["n"] == len(stored)
    assert perfect["vs_label"]["auc"] == 1.0 and perfect["vs_physics"]["auc"] == 1.0
    assert perfect["vs_label"]["n_objects"] == 2
    assert perfect["reference_vs_physics"]["auc"] == 1.0  # the synthetic gfo_margin is exact
    flat = split_ranking(reader, "test", label, rc, Lookup(0.5), np.random.default_rng(0))
    assert flat["vs_label"]["auc"] == 0.5 and flat["vs_physics"]["auc_per_object"] == 0.5  # ties: chance
    absent = SplitRankingConfig(physics_label=LabelConfig(rules={"physics/not_there": {">=": 0.5}}), reference=None,
                                max_views=1)
    r = split_ranking(reader, "test", label, absent, Lookup(), np.random.default_rng(0))
    assert r["views"] == 1 and r["vs_physics"]["n"] == 0 and "reference_vs_physics" not in r


def test_eval_with_physics_ranks_each_methods_own_samples(trained):
    """With physics on, each method's scores are ranked against the physics outcome of its own checked samples."""
    root, outs, tmp = trained
    out = tmp / "eval_physics"
    rc = eval_cli.main(["--config", "configs/eval/sampler_tiny.yaml", f"data.root={root}", f"out={out}",
                        f"vae_checkpoint={outs['vae'] / 'checkpoints' / 'best.ckpt'}",
                        f"evaluator_checkpoint={outs['evaluator'] / 'checkpoints' / 'best.ckpt'}",
                        "methods=[vae,antipodal]", "physics.enabled=true", "physics.max_grasps=4",
                        "physics.protocol={num_trials: 1}", "split_ranking.enabled=false", "figures=0"])
    assert rc == 0
    report = json.loads((out / "report.json").read_text())
    for name, m in report["methods"].items():
        sr = m["physics"]["sample_ranking"]
        assert sr["n"] == 4 * report["num_views"], name  # every physics-checked sample, none lost
        assert sr["positives"] == round(m["physics"]["success_rate"] * sr["n"])  # the same outcomes as the curve
        assert sr["auc"] is None or 0.0 <= sr["auc"] <= 1.0
    assert "own physics-checked samples" in (out / "report.md").read_text()
    assert (out / "physics_coverage.png").is_file()
