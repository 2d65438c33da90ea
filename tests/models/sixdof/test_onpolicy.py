"""On-policy mining (models.sixdof.onpolicy) and the evaluator data that reads its grasps."""

import json

import numpy as np
import pytest
import yaml

import train as train_cli
from dataset_gen.job.storage import atomic_write_json, open_dataset, read_shard, write_shard
from models.label_rules import LabelConfig
from models.sixdof import onpolicy
from models.sixdof.data import CloudDataConfig, CloudDataModule, load_views
from models.sixdof.onpolicy import FORMAT, INDEX, OnPolicyError, choose_checked, load_extra_grasps
from tests.models.synth_cloud import make_synthetic_dataset, one_thread  # noqa: F401 (autouse fixture)

PHYSICS_LABEL = LabelConfig(rules={"physics/success_rate": {">=": 0.5}})


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Synthetic dataset (with a physics protocol in its config.yaml) + the tiny VAE and evaluator."""
    tmp = tmp_path_factory.mktemp("onpolicy")
    root = make_synthetic_dataset(tmp / "data", num_points=256)
    (root / "config.yaml").write_text(yaml.safe_dump({"physics": {"num_trials": 1}}))
    ckpts = {}
    for kind in ("vae", "evaluator"):
        rc = train_cli.main(["--config", f"configs/train/{kind}_tiny.yaml", f"data.root={root}", f"out={tmp / kind}"])
        assert rc == 0
        ckpts[kind] = tmp / kind / "checkpoints" / "best.ckpt"
    return root, ckpts, tmp


def _args(root, ckpts, out, *extra):
    return ["--config", "configs/dataset/onpolicy_pretrained.yaml", f"data.root={root}", f"out={out}",
            f"vae_checkpoint={ckpts['vae']}", f"evaluator_checkpoint={ckpts['evaluator']}", "splits=[val]",
            "view_stride=2", "num_top=2", "num_random=2", "workers=1", *extra]


def test_choose_checked_takes_the_top_then_distinct_others():
    rng = np.random.default_rng(0)
    pick = choose_checked(10, 3, 4, rng)
    assert list(pick[:3]) == [0, 1, 2] and len(pick) == 7 and len(set(pick)) == 7
    assert np.all(pick[3:] >= 3) and np.all(np.diff(pick) > 0)
    assert list(choose_checked(5, 3, 4, rng)) == [0, 1, 2, 3, 4]  # fewer clear grasps than asked: all of them
    assert list(choose_checked(2, 3, 4, rng)) == [0, 1]
    assert len(choose_checked(0, 3, 4, rng)) == 0


def test_shard_seed_names_object_and_shard_number():
    rec = onpolicy.ShardRecord("cloud/obj_00012_003.npz", "cloud", 12, 5, "x")
    assert onpolicy.shard_seed(7, rec) == [7, 12, 3]


def test_mine_writes_labelled_plans_deterministically_and_resumes(trained, capsys):
    root, ckpts, tmp = trained
    out = tmp / "mined"
    assert onpolicy.main(_args(root, ckpts, out)) == 0
    index = json.loads((out / INDEX).read_text())
    assert index["format"] == FORMAT and len(index["shards"]) == 1  # one val object in the synthetic dataset
    (src, rec), = index["shards"].items()
    data = read_shard(out / rec["path"], rec["sha256"])
    n = rec["count"]
    assert n > 0 and data["grasp_pose"].shape == (n, 4, 4) and rec["split"] == "val"
    source = open_dataset(root)
    shard = next(s for s in source.shards("cloud") if s.path == src)
    assert rec["source_sha256"] == shard.sha256
    views = data["grasp_view"]
    assert set(views) <= set(range(0, 4, 2))  # view_stride 2 of the 4 views
    for v in set(views):  # each plan: its two best clear grasps first, then two others
        ranks = data["grasp_rank"][views == v]
        assert list(ranks[:2]) == list(range(min(2, len(ranks)))) and len(ranks) <= 4 and np.all(ranks[2:] >= 2)
        assert np.all(np.diff(data["grasp_score"][views == v][:2]) <= 0)  # best first
    R = data["grasp_pose"][:, :3, :3].astype(np.float64)
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-5)
    rate = data["label/physics/success_rate"]
    assert rate.shape == (n,) and np.all((rate[np.isfinite(rate)] >= 0) & (rate[np.isfinite(rate)] <= 1))
    assert set(np.unique(data["label/physics/approach_collision"][np.isfinite(
        data["label/physics/approach_collision"])])) <= {0.0, 1.0}

    capsys.readouterr()
    assert onpolicy.main(_args(root, ckpts, out)) == 0  # resume: nothing left to do, nothing rewritten
    assert json.loads((out / INDEX).read_text())["shards"] == index["shards"] | {}
    out2 = tmp / "mined_again"
    assert onpolicy.main(_args(root, ckpts, out2)) == 0
    assert json.loads((out2 / INDEX).read_text())["shards"][src]["sha256"] == rec["sha256"]  # bit-identical

    assert onpolicy.main(_args(root, ckpts, out, "num_random=3")) == 2  # another config into the same folder
    assert "another config" in capsys.readouterr().err


def test_mine_refuses_bad_inputs_with_named_fields(trained, capsys):
    root, ckpts, tmp = trained
    assert onpolicy.main(_args(root, ckpts, tmp / "x", "vae_checkpoint=nope.ckpt")) == 2
    assert "vae_checkpoint: no file 'nope.ckpt'" in capsys.readouterr().err
    assert onpolicy.main(_args(root, ckpts, tmp / "x", "splits=[holdout]")) == 2
    assert "no object in split 'holdout'" in capsys.readouterr().err
    assert onpolicy.main(_args(root, ckpts, tmp / "x", "num_top=0", "num_random=0")) == 2
    assert onpolicy.main(_args(root, ckpts, tmp / "x", "bogus=1")) == 2


def _handmade_extra(root, folder, *, sha=None, drop=()):
    """An on-policy folder with three grasps on view 0 of the first val shard: a success, a failure, and an
    approach collision whose quality rates are NaN (its execution rate 0)."""
    reader = open_dataset(root)
    shard = reader.shards("cloud", "val")[0]
    src = reader.read(shard)
    T = np.repeat(src["grasp_pose"][:1], 3, axis=0)
    arrays = {"grasp_view": np.zeros(3, np.int32), "grasp_pose": T, "grasp_width": np.full(3, 0.05, np.float32),
              "label/physics/success_rate": np.array([1.0, 0.0, np.nan], np.float32),
              "label/physics/execution_rate": np.array([0.5, 0.0, 0.0], np.float32),
              "label/physics/approach_collision": np.array([0.0, 0.0, 1.0], np.float32)}
    arrays = {k: v for k, v in arrays.items() if k not in drop}
    digest = write_shard(folder / shard.path, arrays)
    atomic_write_json(folder / INDEX, {"format": FORMAT, "shards": {shard.path: {
        "path": shard.path, "sha256": digest, "count": 3, "source_sha256": sha or shard.sha256}}})
    return reader, shard, src


def test_extra_grasps_join_their_view_and_collisions_are_negatives(trained, tmp_path):
    root, _, _ = trained
    reader, shard, src = _handmade_extra(root, tmp_path / "extra")
    base = load_views(reader, "val", PHYSICS_LABEL)
    more = load_views(reader, "val", PHYSICS_LABEL, extra=[str(tmp_path / "extra")])
    plain = load_views(reader, "val", PHYSICS_LABEL, extra=[str(tmp_path / "extra")], extra_collision_negative=False)
    v0 = [i for i, v in enumerate(base) if v.shard == shard.path and v.row == 0][0]
    assert len(more) == len(base)
    assert len(more[v0].T_cam_grasp) == len(base[v0].T_cam_grasp) + 3
    assert list(more[v0].label[-3:]) == [True, False, False] and list(more[v0].defined[-3:]) == [True, True, True]
    assert list(plain[v0].defined[-3:]) == [True, True, False]  # the NaN rate stays undefined without the rule
    for i, v in enumerate(base):  # the other views are untouched
        if i != v0:
            assert np.array_equal(more[i].T_cam_grasp, v.T_cam_grasp) and np.array_equal(more[i].label, v.label)


def test_extra_label_labels_the_extra_grasps_only(trained, tmp_path):
    root, _, _ = trained
    reader, shard, _ = _handmade_extra(root, tmp_path / "extra")
    strict = LabelConfig(rules={"physics/execution_rate": {">=": 0.75}})
    base = load_views(reader, "val", PHYSICS_LABEL)
    more = load_views(reader, "val", PHYSICS_LABEL, extra=[str(tmp_path / "extra")], extra_label=strict)
    v0 = [i for i, v in enumerate(base) if v.shard == shard.path and v.row == 0][0]
    # The success (rate 1.0) failed half its noisy executions: a negative under the strict extra label.
    assert list(more[v0].label[-3:]) == [False, False, False] and more[v0].defined[-3:].all()
    n = len(base[v0].label)
    assert np.array_equal(more[v0].label[:n], base[v0].label)  # the stored grasps keep the dataset's label
    assert np.array_equal(more[v0].defined[:n], base[v0].defined)


def test_extra_grasps_mined_from_another_shard_version_are_refused(trained, tmp_path):
    root, _, _ = trained
    reader, shard, _ = _handmade_extra(root, tmp_path / "stale", sha="0" * 64)
    with pytest.raises(OnPolicyError, match="another version"):
        load_extra_grasps(tmp_path / "stale", shard)
    with pytest.raises(OnPolicyError, match="has no index.json"):
        load_extra_grasps(tmp_path / "missing", shard)
    index = json.loads((tmp_path / "stale" / INDEX).read_text())
    for bad in ("../outside.npz", "/etc/passwd"):  # a record may not point outside its folder
        index["shards"][shard.path] |= {"path": bad, "source_sha256": shard.sha256}
        atomic_write_json(tmp_path / "stale" / INDEX, index)
        with pytest.raises(OnPolicyError, match="must name a file inside"):
            load_extra_grasps(tmp_path / "stale", shard)


def test_evaluator_data_module_reads_extra_grasps(trained, tmp_path):
    root, _, _ = trained
    _handmade_extra(root, tmp_path / "extra")
    cfg = CloudDataConfig(root=str(root), label=PHYSICS_LABEL, num_points=64, grasps_per_cloud=8,
                          extra_grasps=(str(tmp_path / "extra"),))
    from dataset_gen.gripper import GripperSpec

    dm = CloudDataModule(cfg, "evaluator", GripperSpec(), seed=0, batch_size=2)
    base = CloudDataModule(CloudDataConfig(root=str(root), label=PHYSICS_LABEL, num_points=64, grasps_per_cloud=8),
                           "evaluator", GripperSpec(), seed=0, batch_size=2)
    assert sum(len(v.T_cam_grasp) for v in dm.val_set.views) == sum(len(v.T_cam_grasp) for v in base.val_set.views) + 3
    item = dm.val_set[0]
    assert item["points"].shape == (64, 3) and item["label"].shape == (8,)


def test_extra_fraction_draws_that_share_of_an_item_from_the_extra_grasps(trained, tmp_path):
    root, _, _ = trained
    reader, shard, src = _handmade_extra(root, tmp_path / "extra")
    from dataset_gen.gripper import GripperSpec
    from models.sixdof.data import KIND_HARD_NEGATIVE, KIND_NEGATIVE, KIND_POSITIVE

    cfg = CloudDataConfig(root=str(root), label=PHYSICS_LABEL, num_points=64, grasps_per_cloud=8, augment="none",
                          extra_grasps=(str(tmp_path / "extra"),), extra_fraction=0.5)
    dm = CloudDataModule(cfg, "evaluator", GripperSpec(), seed=0, batch_size=2)
    i = next(k for k, v in enumerate(dm.val_set.views) if v.shard == shard.path and v.row == 0)
    item = dm.val_set[i]
    R0 = src["grasp_pose"][0, :3, :3]
    assert np.allclose(item["R"][-4:].numpy(), R0, atol=1e-6)  # the last 4 of 8: the extra grasps (one rotation)
    kinds = item["kind"][-4:].numpy()
    assert set(kinds) <= {KIND_POSITIVE, KIND_NEGATIVE} and KIND_HARD_NEGATIVE not in kinds
    assert np.array_equal(item["label"][-4:].numpy(), (kinds == KIND_POSITIVE).astype(np.float32))
    other = next(k for k, v in enumerate(dm.val_set.views) if v.extra is None or not v.extra.any())
    assert len(dm.val_set[other]["kind"]) == 8  # a view without extra grasps keeps the stored mix
    with pytest.raises(ValueError, match="extra_fraction"):
        CloudDataConfig(extra_fraction=1.5)


def test_evaluator_fine_tunes_on_mined_grasps_through_train_main(trained):
    root, ckpts, tmp = trained
    mined = tmp / "mined_for_training"
    assert onpolicy.main(_args(root, ckpts, mined)) == 0
    out = tmp / "evaluator_onpolicy"
    rc = train_cli.main(["--config", "configs/train/evaluator_tiny.yaml", f"data.root={root}", f"out={out}",
                         f"data.extra_grasps=[{mined}]", "data.extra_fraction=0.5", "trainer.max_epochs=1",
                         "data.label={rules: {physics/success_rate: {'>=': 0.5}}}",
                         f"trainer.init_from={ckpts['evaluator']}"])
    assert rc == 0
    saved = yaml.safe_load((out / "config.yaml").read_text())
    assert saved["data"]["extra_grasps"] == [str(mined)] and saved["data"]["extra_fraction"] == 0.5
    assert (out / "checkpoints" / "best.ckpt").is_file()
    rc = train_cli.main(["--config", "configs/train/evaluator_tiny.yaml", f"data.root={root}", f"out={tmp / 'x'}",
                         f"data.extra_grasps=[{mined}]", "trainer.max_epochs=1"])
    assert rc == 2  # the tiny config's label reads an analytic column the mined grasps do not have


def test_resuming_with_other_checkpoint_bytes_is_refused(trained, tmp_path, capsys):
    import shutil

    root, ckpts, _ = trained
    own = {k: tmp_path / f"{k}.ckpt" for k in ckpts}
    for k in ckpts:
        shutil.copy(ckpts[k], own[k])
    out = tmp_path / "mined"
    assert onpolicy.main(_args(root, own, out)) == 0
    shutil.copy(ckpts["vae"], own["evaluator"])  # same path, other bytes (a retrained model)
    capsys.readouterr()
    assert onpolicy.main(_args(root, own, out)) == 2
    assert "other checkpoint files" in capsys.readouterr().err


def test_ranking_summary_known_answer():
    from models.benchmark.onpolicy_ranking import ranking_summary

    scores = [np.array([0.9, 0.1, 0.5]), np.array([0.2, 0.8])]
    success = [np.array([True, False, False]), np.array([True, False])]
    groups = [np.zeros(3), np.ones(2)]
    ranks = [np.array([0, 1, 2]), np.array([1, 0])]
    r = ranking_summary(scores, success, groups, ranks, (0.5, 0.95))
    assert r["n"] == 5 and r["views"] == 2 and r["positives"] == 2
    assert r["auc"] == pytest.approx(4 / 6)  # positives 0.9 and 0.2 beat 3 and 1 of the 3 negatives
    assert r["top1_success"] == 0.5  # view 1 picks 0.9 (a success), view 2 picks 0.8 (a failure)
    assert r["mean_candidate_success"] == pytest.approx((1 / 3 + 1 / 2) / 2)
    assert r["mined_top1_success"] == 0.5  # the mining plans' first grasps: a success, then a failure
    assert r["kept"][0] == {"threshold": 0.5, "share": pytest.approx(0.6), "success": pytest.approx(1 / 3)}
    assert r["kept"][1]["success"] is None and r["kept"][1]["share"] == 0.0


def test_onpolicy_ranking_report_compares_evaluators_on_mined_candidates(trained, tmp_path):
    import eval as eval_cli

    root, ckpts, tmp = trained
    mined = tmp / "mined_for_ranking"
    assert onpolicy.main(_args(root, ckpts, mined)) == 0
    out = tmp_path / "ranking"
    rc = eval_cli.main(["--config", "configs/eval/onpolicy_ranking.yaml", f"data.root={root}", f"mined={mined}",
                        "split=val", f"vae_checkpoint={ckpts['vae']}", f"out={out}",
                        f"evaluators={{a: {ckpts['evaluator']}, b: {ckpts['evaluator']}}}"])
    assert rc == 0
    report = json.loads((out / "report.json").read_text())
    a, b = report["evaluators"]["a"], report["evaluators"]["b"]
    index = json.loads((mined / INDEX).read_text())
    assert a["n"] == sum(r["count"] for r in index["shards"].values())
    assert {k: v for k, v in a.items() if k != "checkpoint"} == {k: v for k, v in b.items() if k != "checkpoint"}
    assert "| a |" in (out / "report.md").read_text()
    assert "physics successes: `physics/success_rate >= 0.5`" in (out / "report.md").read_text()
    # success judged by the execution rate (a perturbed approach collision fails): never more successes
    base = ["--config", "configs/eval/onpolicy_ranking.yaml", f"data.root={root}", "split=val",
            f"vae_checkpoint={ckpts['vae']}", f"evaluators={{a: {ckpts['evaluator']}}}"]
    exec_run = [*base, f"mined={mined}", f"out={tmp_path / 'exec'}", "success_key=physics/execution_rate"]
    assert eval_cli.main(exec_run) == 0
    ex = json.loads((tmp_path / "exec" / "report.json").read_text())["evaluators"]["a"]
    assert ex["n"] == a["n"] and ex["positives"] <= a["positives"]
    assert eval_cli.main(["--config", "configs/eval/onpolicy_ranking.yaml", f"data.root={root}",
                          f"mined={tmp_path / 'none'}", "split=val", f"out={out}"]) == 2


def test_onpolicy_ranking_names_a_missing_success_column(trained, tmp_path, capsys):
    import eval as eval_cli

    root, ckpts, _ = trained
    _handmade_extra(root, tmp_path / "old", drop=("label/physics/execution_rate",))  # mined before it existed
    rc = eval_cli.main(["--config", "configs/eval/onpolicy_ranking.yaml", f"data.root={root}", "split=val",
                        f"mined={tmp_path / 'old'}", f"vae_checkpoint={ckpts['vae']}", f"out={tmp_path / 'r'}",
                        f"evaluators={{a: {ckpts['evaluator']}}}", "success_key=physics/execution_rate"])
    assert rc == 2
    assert "no 'label/physics/execution_rate' column" in capsys.readouterr().err


def test_dataset_gen_points_an_onpolicy_config_to_its_own_entry_point(tmp_path, capsys):
    from dataset_gen.__main__ import main as dataset_main

    assert dataset_main(["--config", "configs/dataset/onpolicy_pretrained.yaml", "--out", str(tmp_path / "x")]) == 2
    assert "run it with python -m models.sixdof.onpolicy" in capsys.readouterr().err


def test_a_dataset_labelled_before_the_shape_fidelity_test_keeps_its_shapes(tmp_path):
    from dataset_gen.config import from_dict
    from dataset_gen.sim.physics import PhysicsConfig

    (tmp_path / "config.yaml").write_text(yaml.safe_dump({"physics": {"mode": "floating", "decomposition": {
        "resolution": 100000}}}))
    old = from_dict(PhysicsConfig, onpolicy._physics_of(tmp_path), where="x")
    assert old.decomposition.max_outside is None  # the legacy rule that labelled it
    (tmp_path / "config.yaml").write_text(yaml.safe_dump({"physics": {"decomposition": {"max_outside": 0.003}}}))
    assert from_dict(PhysicsConfig, onpolicy._physics_of(tmp_path), where="x").decomposition.max_outside == 0.003


def test_mining_physics_changes_the_dataset_protocol_key_by_key(tmp_path):
    from dataset_gen.config import ConfigError

    (tmp_path / "config.yaml").write_text(yaml.safe_dump({"physics": {"mode": "floating", "num_trials": 2,
                                                                      "decomposition": {"resolution": 50000}}}))
    raw = onpolicy.mining_physics(tmp_path, {"mode": "table", "decomposition": {"max_outside": 0.002}})
    assert raw["mode"] == "table" and raw["num_trials"] == 2
    assert raw["decomposition"] == {"resolution": 50000, "max_outside": 0.002}
    assert onpolicy.mining_physics(tmp_path, {})["decomposition"]["max_outside"] is None
    with pytest.raises(ConfigError, match="nonsense"):
        onpolicy.mining_physics(tmp_path, {"nonsense": 1})


def test_a_folder_mined_before_structure_margin_resumes(tmp_path):
    """An index hashed before ``CollisionCheckConfig.structure_margin`` existed (the field absent) is this config's
    at the field's default; at another margin it is another config's."""
    from dataclasses import replace

    from dataset_gen.config import config_hash, to_dict

    cfg = onpolicy.Config()
    old = to_dict(cfg) | {"workers": 0, "out": ""}
    del old["plan"]["collision"]["structure_margin"]  # the config as it was before the field existed
    assert "structure_margin" not in json.dumps(old)
    atomic_write_json(tmp_path / INDEX, {"format": FORMAT, "config_hash": config_hash(old), "data": cfg.data.root,
                                         "checkpoints": {}, "shards": {}})
    assert onpolicy._load_index(tmp_path, cfg, {})["config_hash"] == config_hash(old)
    wider = replace(cfg, plan=replace(cfg.plan, collision=replace(cfg.plan.collision, structure_margin=0.01)))
    with pytest.raises(OnPolicyError, match="another config"):
        onpolicy._load_index(tmp_path, wider, {})


def test_a_folder_mined_at_another_decomposition_format_is_refused(tmp_path, caplog):
    """Its shards' physics ran on other convex shapes of the same objects: resuming would mix them. An empty
    folder takes today's format; one from before the field resumes with a warning."""
    import logging

    from dataset_gen.config import config_hash, to_dict
    from dataset_gen.sim.decompose import DECOMPOSITION_FORMAT

    cfg = onpolicy.Config()
    base = {"format": FORMAT, "config_hash": config_hash(to_dict(cfg) | {"workers": 0, "out": ""}),
            "data": cfg.data.root, "checkpoints": {}}
    assert onpolicy._load_index(tmp_path, cfg, {})["decomposition_format"] == DECOMPOSITION_FORMAT  # a new folder
    mined = {"shards": {"a.npz": {"count": 1}}}
    atomic_write_json(tmp_path / INDEX, base | mined | {"decomposition_format": DECOMPOSITION_FORMAT - 1})
    with pytest.raises(OnPolicyError, match=rf"convex decompositions of format {DECOMPOSITION_FORMAT - 1}, and this "
                                            rf"code makes format {DECOMPOSITION_FORMAT}"):
        onpolicy._load_index(tmp_path, cfg, {})
    atomic_write_json(tmp_path / INDEX, base | {"decomposition_format": DECOMPOSITION_FORMAT - 1, "shards": {}})
    assert onpolicy._load_index(tmp_path, cfg, {})["decomposition_format"] == DECOMPOSITION_FORMAT  # nothing mined
    atomic_write_json(tmp_path / INDEX, base | mined)
    with caplog.at_level(logging.WARNING, logger="models.sixdof.onpolicy"):
        index = onpolicy._load_index(tmp_path, cfg, {})
    assert "before on-policy folders recorded" in caplog.text and "decomposition_format" not in index
