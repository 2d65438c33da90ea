"""Pretrained models: export of inference-only checkpoints, where the files are found, GraspPlanner.pretrained,
predict.py without --checkpoint, and scripts/pretrained.py (make pretrained) with its training commands stubbed."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import predict
from models.checkpoint import CheckpointError, safe_load
from models.planning.planner import GraspPlanner, PlannerConfig, PlanningError
from models.pretrained import (
    ENV_VAR,
    PRETRAINED_DIR,
    PretrainedError,
    check_manifest,
    export_checkpoint,
    pretrained_dir,
    pretrained_paths,
    require_pretrained,
)
from tests.models.gqcnn.test_train import data_root, run  # noqa: F401 (fixtures: a real Lightning GQ-CNN run)
from tests.models.planning.test_planner import (  # noqa: F401 (scene: fixture)
    scene,
    write_6dof_checkpoints,
    write_gqcnn_checkpoint,
    write_malicious_checkpoint,
)
from tests.models.synth_cloud import one_thread  # noqa: F401 (autouse fixture)
from tests.test_predict import files  # noqa: F401 (fixture: a rendered box scene + a GQ-CNN checkpoint)

CFG_6DOF = PlannerConfig(num_samples_6dof=64, refine_steps=1, table_clearance=-0.05)  # untrained: allow the table


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    """Source checkpoints written by the real training modules (gqcnn, vae, evaluator) and their exports."""
    root = tmp_path_factory.mktemp("pretrained_src")
    write_gqcnn_checkpoint(root / "gqcnn.ckpt")
    vae, ev = write_6dof_checkpoints(root)
    out = root / "pretrained"
    out.mkdir()
    src = {"gqcnn": root / "gqcnn.ckpt", "vae": vae, "evaluator": ev}
    for kind, path in src.items():
        export_checkpoint(path, out / f"{kind}.ckpt")
    return src, out


# ------------------------------------------------------------------------------------------------ export
def test_export_drops_training_state_and_predicts_identically(run, tmp_path):  # noqa: F811
    from models.gqcnn.net import GQCNN

    _, best = run
    src = safe_load(best)
    assert {"optimizer_states", "loops", "callbacks", "lr_schedulers"} <= set(src)  # a real Lightning checkpoint
    info = export_checkpoint(best, tmp_path / "gqcnn.ckpt")
    data = (tmp_path / "gqcnn.ckpt").read_bytes()
    assert info == {"size_bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    assert info["size_bytes"] < 0.6 * Path(best).stat().st_size
    out = safe_load(tmp_path / "gqcnn.ckpt")
    assert set(out) == {"state_dict", "graspq"} and out["graspq"] == src["graspq"]
    assert set(out["state_dict"]) == {k for k in src["state_dict"] if k.startswith("model.")}
    rng = np.random.default_rng(0)
    crops = rng.uniform(0.55, 0.65, (16, 32, 32)).astype(np.float32)
    depths = rng.uniform(0.55, 0.65, 16).astype(np.float32)
    assert np.array_equal(GQCNN.from_checkpoint(best).predict(crops, depths),
                          GQCNN.from_checkpoint(tmp_path / "gqcnn.ckpt").predict(crops, depths))
    # the bytes do not depend on the file name; exporting an export changes nothing
    assert export_checkpoint(best, tmp_path / "other.ckpt") == info
    assert export_checkpoint(tmp_path / "gqcnn.ckpt", tmp_path / "gqcnn.ckpt") == info
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary file left


def test_export_6dof_checkpoints_rebuild_the_same_models(sources):
    from models.sixdof.evaluator import load_evaluator
    from models.sixdof.vae import load_vae

    src, out = sources
    for kind, load in (("vae", load_vae), ("evaluator", load_evaluator)):
        a, b = load(str(src[kind]))[0].state_dict(), load(str(out / f"{kind}.ckpt"))[0].state_dict()
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_export_refuses_bad_sources_and_oversized_results(tmp_path, sources):
    src, _ = sources
    with pytest.raises(CheckpointError, match="over the 0.00 MB limit"):
        export_checkpoint(src["gqcnn"], tmp_path / "g.ckpt", max_bytes=1000)
    assert not (tmp_path / "g.ckpt").exists()
    write_malicious_checkpoint(tmp_path / "evil.ckpt", tmp_path / "ran")
    with pytest.raises(CheckpointError, match="refused"):
        export_checkpoint(tmp_path / "evil.ckpt", tmp_path / "e.ckpt")
    assert not (tmp_path / "ran").exists() and not (tmp_path / "e.ckpt").exists()
    with pytest.raises(CheckpointError, match="does not exist"):
        export_checkpoint(src["gqcnn"], tmp_path / "no" / "g.ckpt")


# ------------------------------------------------------------------------------------------------ where they are
def test_paths_follow_the_env_var_and_missing_files_say_what_to_do(tmp_path, monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert PRETRAINED_DIR == Path(__file__).resolve().parents[2] / "pretrained" == pretrained_dir()
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    assert pretrained_paths() == {k: tmp_path / f"{k}.ckpt" for k in ("gqcnn", "vae", "evaluator")}
    assert pretrained_dir(tmp_path / "x") == tmp_path / "x"  # an explicit root wins
    with pytest.raises(PretrainedError, match=r"gqcnn model not found: .*gqcnn.ckpt; run `make pretrained` or pass "
                                              r"--checkpoint") as info:
        require_pretrained("gqcnn")
    assert isinstance(info.value, PlanningError) and isinstance(info.value, ValueError)
    assert str(tmp_path) in str(info.value) and len(str(info.value).splitlines()) == 1
    with pytest.raises(PretrainedError, match="expected one of"):
        require_pretrained("resnet")
    (tmp_path / "vae.ckpt").write_bytes(b"x")
    assert require_pretrained("vae") == tmp_path / "vae.ckpt"


def test_a_file_that_differs_from_its_manifest_is_refused(sources, tmp_path, monkeypatch):
    for path in pretrained_paths(PRETRAINED_DIR).values():  # the committed models match their manifest
        check_manifest(path)
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    _, out = sources
    for kind in ("gqcnn", "vae", "evaluator"):
        shutil.copy(out / f"{kind}.ckpt", tmp_path / f"{kind}.ckpt")
    digest = hashlib.sha256((tmp_path / "vae.ckpt").read_bytes()).hexdigest()
    manifest = tmp_path / "manifest.json"

    def write(entries):
        manifest.write_text(json.dumps({"files": entries}))

    write({"vae.ckpt": {"sha256": digest.upper()}})  # any case
    assert require_pretrained("vae") == tmp_path / "vae.ckpt"
    assert require_pretrained("evaluator") == tmp_path / "evaluator.ckpt"  # not listed: not checked
    wrong = "0" * 64
    write({"vae.ckpt": {"sha256": wrong}, "gqcnn.ckpt": {"sha256": wrong}})
    for kind, call in (("vae", lambda: require_pretrained("vae")), ("vae", lambda: GraspPlanner.pretrained("6dof")),
                       ("gqcnn", lambda: GraspPlanner.pretrained())):
        with pytest.raises(PlanningError, match=rf"{kind}.ckpt: sha256 [0-9a-f]{{64}} is not the 0{{64}} that "
                                                r".*manifest.json records.*Restore them \(the copy it came from\)"
                                                r".*--checkpoint") as info:
            call()
        assert len(str(info.value).splitlines()) == 1
    for text in (json.dumps([1]), json.dumps({"models": {}}), json.dumps({"files": []})):  # not a pretrained manifest
        manifest.write_text(text)  # (e.g. a dataset's): not checked
        assert require_pretrained("vae") == tmp_path / "vae.ckpt"
    for text in ("{not json", "[" * 100_000, json.dumps({"files": {"vae.ckpt": "abc"}}),
                 json.dumps({"files": {"vae.ckpt": {}}}),
                 json.dumps({"files": {"vae.ckpt": {"sha256": ""}}}),
                 json.dumps({"files": {"vae.ckpt": {"sha256": 123}}}),
                 json.dumps({"files": {"vae.ckpt": {"sha256": "g" * 64}}})):
        manifest.write_text(text)
        with pytest.raises(PretrainedError, match="manifest.json: (not a readable JSON manifest|expected "
                                                  '{"files": {"vae.ckpt": {"sha256": "<64 hex digits>", ...}}}, as)'):
            require_pretrained("vae")
    manifest.unlink()
    assert require_pretrained("vae") == tmp_path / "vae.ckpt"  # no manifest: a folder of the user's own models


def test_the_repository_folder_says_git_checkout(tmp_path, monkeypatch):
    import models.pretrained as mp

    (tmp_path / "vae.ckpt").write_bytes(b"weights")
    (tmp_path / "manifest.json").write_text(json.dumps({"files": {"vae.ckpt": {"sha256": "0" * 64}}}))
    monkeypatch.setattr(mp, "PRETRAINED_DIR", tmp_path)
    with pytest.raises(PretrainedError, match=r"Restore them \(`git checkout pretrained/`\)"):
        check_manifest(tmp_path / "vae.ckpt")


# ------------------------------------------------------------------------------------------------ the planner
def test_planner_pretrained_plans_as_from_checkpoint(sources, scene, monkeypatch):  # noqa: F811
    src, out = sources
    depth, K = scene[0], scene[1]
    monkeypatch.setenv(ENV_VAR, str(out))
    planar = GraspPlanner.pretrained()
    assert planar.mode == "planar"
    a, b = planar.plan(depth, K, top_k=3), GraspPlanner.from_checkpoint(src["gqcnn"]).plan(depth, K, top_k=3)
    assert len(a) == 3 and a.to_dicts() == b.to_dicts()
    six = GraspPlanner.pretrained("6dof", config=CFG_6DOF)
    assert six.mode == "6dof" and six.cloud_points == 128
    a = six.plan(depth, K, top_k=3)
    b = GraspPlanner.from_checkpoint(src["vae"], src["evaluator"], config=CFG_6DOF).plan(depth, K, top_k=3)
    assert len(a) >= 1 and a.to_dicts() == b.to_dicts()
    monkeypatch.delenv(ENV_VAR)
    assert GraspPlanner.pretrained("planar", root=out).plan(depth, K, top_k=3).to_dicts() \
        == planar.plan(depth, K, top_k=3).to_dicts()
    assert GraspPlanner.pretrained("random", root=out / "none").mode == "random"  # needs no file


def test_planner_pretrained_errors(sources, tmp_path):
    src, _ = sources
    with pytest.raises(PlanningError, match="vae model not found.*make pretrained"):
        GraspPlanner.pretrained("6dof", root=tmp_path)
    with pytest.raises(PlanningError, match="mode: expected one of"):
        GraspPlanner.pretrained("7dof", root=tmp_path)
    shutil.copy(src["vae"], tmp_path / "gqcnn.ckpt")  # a file of another kind under the gqcnn name
    with pytest.raises(PlanningError, match=r"gqcnn.ckpt: checkpoint is a 'vae' model, expected one of \['gqcnn'\]"):
        GraspPlanner.pretrained(root=tmp_path)
    write_malicious_checkpoint(tmp_path / "gqcnn.ckpt", tmp_path / "ran")
    with pytest.raises(PlanningError, match="refused"):
        GraspPlanner.pretrained(root=tmp_path)
    assert not (tmp_path / "ran").exists()


# ------------------------------------------------------------------------------------------------ predict.py
def _predict(argv, capsys):
    rc = predict.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_predict_without_checkpoint_uses_the_pretrained_models(files, tmp_path, monkeypatch, capsys):  # noqa: F811
    r = files["root"]
    (tmp_path / "pre").mkdir()
    export_checkpoint(r / "g.ckpt", tmp_path / "pre" / "gqcnn.ckpt")
    base = ["--depth", r / "depth.npy", "--intrinsics", r / "K.json", "--top-k", 3]
    rc, _, err = _predict(base + ["--checkpoint", r / "g.ckpt", "--json", tmp_path / "ref.json"], capsys)
    assert rc == 0, err
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "pre"))
    for extra in ([], ["--mode", "planar"]):
        rc, out, err = _predict(base + extra + ["--json", tmp_path / "pre.json"], capsys)
        assert rc == 0 and "3 planar grasp(s)" in out, err
        assert json.loads((tmp_path / "pre.json").read_text()) == json.loads((tmp_path / "ref.json").read_text())
    rc, out, err = _predict(base + ["--mode", "random", "--json", tmp_path / "rnd.json"], capsys)
    assert rc == 0 and "random grasp(s)" in out, err
    for argv, msg in (
            (["--mode", "6dof"], r"^predict.py: error: pretrained vae model not found: .*vae.ckpt; run `make "
                                 r"pretrained` or pass --checkpoint"),
            (["--evaluator-checkpoint", r / "g.ckpt"], "--evaluator-checkpoint needs --checkpoint")):
        rc, _, err = _predict(base + argv, capsys)
        assert rc == 2 and len(err.strip().splitlines()) == 1 and re.search(msg, err), err
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "empty"))
    rc, _, err = _predict(base, capsys)
    assert rc == 2 and err.count("\n") == 1 and "gqcnn model not found" in err and "make pretrained" in err


def test_predict_mode_contradicting_the_checkpoint_is_an_error(files, capsys):  # noqa: F811
    r = files["root"]
    base = ["--depth", r / "depth.npy", "--intrinsics", r / "K.json", "--checkpoint", r / "g.ckpt"]
    for mode in ("6dof", "random"):
        rc, _, err = _predict(base + ["--mode", mode], capsys)
        assert rc == 2 and err.count("\n") == 1, err
        assert f"--mode {mode} contradicts --checkpoint" in err and "a 'gqcnn' checkpoint plans planar" in err
    rc, out, err = _predict(base + ["--mode", "planar", "--top-k", 1], capsys)
    assert rc == 0 and "1 planar grasp(s)" in out, err
    rc, out, _ = _predict(["--help"], capsys)
    assert rc == 0 and "--mode {planar,6dof,random}" in out and "make pretrained" in out


# ------------------------------------------------------------------------------------------------ make pretrained
def test_make_pretrained_runs_the_steps_in_order_resumes_and_exports(sources, tmp_path, monkeypatch, capsys):
    import scripts.pretrained as sp

    src, _ = sources
    fake_root = tmp_path / "repo"  # the train configs of the real repository may not exist yet
    (fake_root / "configs" / "train").mkdir(parents=True)
    for kind in [*src, "evaluator_exec"]:
        (fake_root / "configs" / "train" / f"{kind}_pretrained.yaml").write_text(f"kind: {kind.split('_')[0]}\n")
    monkeypatch.setattr(sp, "ROOT", fake_root)
    data, runs, out = tmp_path / "data", tmp_path / "runs", tmp_path / "pretrained"
    calls = []

    def fake_run(cmd, log=None):
        calls.append(cmd)
        if "dataset_gen" in cmd:  # what the dataset job leaves: a manifest with the config hash
            data.mkdir(exist_ok=True)
            (data / "manifest.json").write_text(json.dumps({"config_hash": "synthetic", "objects": []}))
        elif "models.sixdof.onpolicy" in cmd:  # the mining job: its index
            mined = Path(next(a for a in cmd if a.startswith("out="))[4:])
            mined.mkdir(parents=True, exist_ok=True)
            (mined / "index.json").write_text(json.dumps({"shards": {}}))
        else:
            kind = Path(cmd[cmd.index("--config") + 1]).name.split("_")[0]
            run_out = Path(next(a for a in cmd if a.startswith("out="))[4:])
            (run_out / "checkpoints").mkdir(parents=True)
            shutil.copy(src[kind], run_out / "checkpoints" / "best.ckpt")
        return 0

    monkeypatch.setattr(sp, "run_command", fake_run)
    argv = ["--data", str(data), "--runs", str(runs), "--out", str(out), "--workers", "3", "--sequential",
            "--onpolicy-table", str(tmp_path / "mined_table"), "--steps", "dataset,gqcnn,vae,evaluator,onpolicy,export"]
    assert sp.main(argv) == 0, capsys.readouterr().err
    train_py = [sys.executable, str(fake_root / "train.py"), "--config"]
    mine = [sys.executable, "-m", "models.sixdof.onpolicy"]
    assert [c[:3] for c in calls] == [[sys.executable, "-m", "dataset_gen"]] + [train_py] * 3 + [mine, train_py]
    assert calls[0][-3:] == ["--workers", "3", "--resume"]
    # the one round mines with the first VAE and evaluator, in table mode, on DATA, into --onpolicy-table
    first = {k: runs / k / "checkpoints" / "best.ckpt" for k in ("vae", "evaluator")}
    assert calls[4][3:] == ["--config", str(fake_root / "configs/dataset/onpolicy_table_pretrained.yaml"),
                            f"data.root={data}", f"out={tmp_path / 'mined_table'}", f"vae_checkpoint={first['vae']}",
                            f"evaluator_checkpoint={first['evaluator']}", "workers=3"]
    trains = calls[1:4] + [calls[5]]
    names = ("gqcnn", "vae", "evaluator", "evaluator_exec")
    assert [Path(c[3]).name for c in trains] == [f"{k}_pretrained.yaml" for k in names]
    assert all(c[4:6] == [f"data.root={data}", f"out={runs / Path(c[3]).name.rsplit('_', 1)[0]}"] for c in trains)
    # the round fine-tunes the first evaluator's best weights on its mined grasps; that run is exported
    assert [c[6:] for c in trains] == [[], [], [], [f"trainer.init_from={first['evaluator']}",
                                                    f"data.extra_grasps=[{tmp_path / 'mined_table'}]"]]
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(manifest["files"]) == ["evaluator.ckpt", "gqcnn.ckpt", "vae.ckpt"]
    ev = manifest["files"]["evaluator.ckpt"]
    assert ev["source_run"] == str(runs / "evaluator_exec") and ev["init_from_run"] == str(runs / "evaluator")
    assert ev["stages"] == [str(runs / n) for n in names[2:]]
    assert ev["train_config"] == "configs/train/evaluator_exec_pretrained.yaml"
    walls = [json.loads((runs / r / sp.TRAIN_MARKER).read_text())["wall_s"] for r in names[2:]]
    assert ev["train_wall_s"] == pytest.approx(sum(walls))
    for name, entry in manifest["files"].items():
        body = (out / name).read_bytes()
        assert entry["size_bytes"] == len(body) <= 5_000_000 and entry["sha256"] == hashlib.sha256(body).hexdigest()
        assert entry["dataset_config_hash"] == "synthetic" and entry["train_wall_s"] is not None
        assert entry["source_checkpoint"].endswith("checkpoints/best.ckpt")
        assert set(safe_load(out / name)) == {"state_dict", "graspq"}
    # a second run trains nothing and re-exports nothing
    calls.clear()
    assert sp.main(argv + ["--skip-dataset"]) == 0
    text = capsys.readouterr().out
    assert calls == [] and text.count("is trained: skipped") == 4 and text.count("is up to date") == 3
    assert json.loads((out / "manifest.json").read_text()) == manifest
    assert sp.main(argv + ["--steps", "export,train"]) == 2
    assert "--steps: expected a comma-separated subset" in capsys.readouterr().err
    # side by side (the default): the same three runs, each logging to its own file
    shutil.rmtree(runs)
    calls.clear()
    assert sp.main([a for a in argv if a != "--sequential"][:-2] + ["--steps", "gqcnn,vae,evaluator"]) == 0
    assert sorted(Path(c[3]).name for c in calls) == sorted(f"{k}_pretrained.yaml" for k in names[:3])
    # without the onpolicy step the first-stage evaluator is the one exported
    assert sp.main(argv[:-2] + ["--skip-dataset", "--steps", "export"]) == 0
    ev = json.loads((out / "manifest.json").read_text())["files"]["evaluator.ckpt"]
    assert ev["source_run"] == str(runs / "evaluator") and "init_from_run" not in ev
    assert ev["train_config"] == "configs/train/evaluator_pretrained.yaml"


def test_a_resumed_training_run_records_the_wall_time_of_every_call(sources, tmp_path, monkeypatch):
    import scripts.pretrained as sp

    src, _ = sources
    (tmp_path / "configs" / "train").mkdir(parents=True)
    (tmp_path / "configs" / "train" / "vae_pretrained.yaml").write_text("kind: vae\n")
    monkeypatch.setattr(sp, "ROOT", tmp_path)
    runs, rcs = tmp_path / "runs", [1, 0]  # interrupted once, then resumed to the end
    clock = iter([100.0, 160.0, 200.0, 290.0])
    monkeypatch.setattr(sp.time, "time", lambda: next(clock))

    def fake_run(cmd, log=None):
        (runs / "vae" / "checkpoints").mkdir(parents=True, exist_ok=True)
        shutil.copy(src["vae"], runs / "vae" / "checkpoints" / "best.ckpt")
        return rcs.pop(0)

    monkeypatch.setattr(sp, "run_command", fake_run)
    with pytest.raises(sp.StepError, match="exit code 1"):
        sp.step_train("vae", tmp_path / "data", runs)
    assert not (runs / "vae" / sp.TRAIN_MARKER).exists()
    sp.step_train("vae", tmp_path / "data", runs)
    marker = json.loads((runs / "vae" / sp.TRAIN_MARKER).read_text())
    assert marker["wall_s"] == 150.0 and marker["calls"] == 2
    assert [c["rc"] for c in json.loads((runs / "vae" / sp.TRAIN_CALLS).read_text())["calls"]] == [1, 0]


def test_make_pretrained_evaluate_step_runs_every_held_out_evaluation(tmp_path, monkeypatch, capsys):
    import scripts.pretrained as sp

    calls = []

    class FakeJob:  # the held-out dataset job, started in the background
        def __init__(self, cmd, **kw):
            calls.append(cmd)
            self.returncode = 0

        def wait(self):
            calls.append(["waited"])
            return 0

    monkeypatch.setattr(sp, "run_command", lambda cmd, log=None: calls.append(cmd) or 0)
    monkeypatch.setattr(sp.subprocess, "Popen", FakeJob)
    monkeypatch.setattr(sp, "dataset_finished", lambda data, config=None: False)
    monkeypatch.setattr(sp, "git_state", lambda root=None: {"commit": "c0ffee", "dirty": False})
    runs, out, heldout = tmp_path / "runs", tmp_path / "pretrained", tmp_path / "heldout"
    argv = ["--runs", str(runs), "--out", str(out), "--heldout", str(heldout), "--steps", "evaluate"]

    def name(cmd):
        return Path(next(a for a in cmd if a.startswith("out="))[4:]).name

    # one worker: one lane; what does not read the held-out dataset first, then the rest in EVALUATIONS' order
    assert sp.main(argv + ["--workers", "1"]) == 0, capsys.readouterr().err
    assert "heldout.yaml" in calls[0][calls[0].index("--config") + 1]  # started first, in the background
    assert calls[0][calls[0].index("--workers") + 1] == "1"
    evals = [c for c in calls[1:] if c != ["waited"]]
    names = [name(c) for c in evals]
    assert [e.name for e in sp.EVALUATIONS if e.reads_heldout] == ["sampler", "policy", "gqcnn"]  # longest first
    assert names == ["clutter_packed", "clutter_pile", "sampler", "policy", "gqcnn"]
    assert calls.index(["waited"]) == 1 + names.index("sampler")  # waited for before its first reader
    rec = json.loads((runs / sp.RECIPE_RECORD).read_text())["steps"]
    assert [(r["step"], r["commit"], r["ok"]) for r in rec] == [("evaluate", "c0ffee", True)] and rec[0]["wall_s"] >= 0
    assert (runs / "environment.json").is_file()
    # two workers (the default): two lanes side by side, every evaluation once, the readers after the job
    shutil.rmtree(runs / "eval")
    calls.clear()
    assert sp.main(argv) == 0, capsys.readouterr().err
    names = [name(c) for c in calls[1:] if c != ["waited"]]
    assert sorted(names) == sorted(e.name for e in sp.EVALUATIONS)
    assert names.index("clutter_pile") > names.index("clutter_packed")  # the order, where nothing waits
    readers = [i for i, c in enumerate(calls) if c != ["waited"] and i and name(c) in ("gqcnn", "sampler", "policy")]
    assert calls.count(["waited"]) == 1 and calls.index(["waited"]) < min(readers)
    assert all(any(a.startswith(("checkpoint=", "vae_checkpoint=", "gqcnn_checkpoint=", "checkpoints."))
                   and str(out) in a for a in c) for c in evals)
    calls.clear()  # a second run skips what finished
    assert sp.main(argv) == 0 and [c for c in calls if "eval.py" in c[1]] == []
    # a model exported anew since (e.g. an onpolicy step added to a finished root): every evaluation runs again
    out.mkdir(exist_ok=True)
    (out / "evaluator.ckpt").write_bytes(b"a fine-tuned evaluator")
    calls.clear()
    assert sp.main(argv) == 0
    assert sorted(name(c) for c in calls if len(c) > 1 and "eval.py" in c[1]) == sorted(e.name for e in sp.EVALUATIONS)
    marker = json.loads((runs / "eval" / "sampler" / sp.EVAL_MARKER).read_text())
    assert marker["models"] == {"evaluator": sp.sha256_file(out / "evaluator.ckpt")}
    calls.clear()  # and once more: nothing changed, nothing runs
    assert sp.main(argv) == 0 and [c for c in calls if "eval.py" in c[1]] == []
    # --evaluations picks a subset (two disjoint calls can run side by side); a bad name is a clear error
    for name in ("sampler", "clutter_pile"):
        (runs / "eval" / name / sp.EVAL_MARKER).unlink()
    calls.clear()
    assert sp.main(argv + ["--evaluations", "sampler"]) == 0
    evals = [c for c in calls if len(c) > 1 and "eval.py" in c[1]]
    assert [Path(next(a for a in c if a.startswith("out="))[4:]).name for c in evals] == ["sampler"]
    assert sp.main(argv + ["--evaluations", "sampler,nope"]) == 2
    assert "--evaluations: expected a comma-separated subset of sampler,clutter_packed," in capsys.readouterr().err


def test_demo_plans_with_the_pretrained_models_or_says_they_are_absent(files, sources, tmp_path, monkeypatch,  # noqa: F811
                                                                        capsys):
    from scripts.demo import plan_pretrained

    r = files["root"]
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "none"))
    assert plan_pretrained(r) == 0
    assert f"pretrained models not found in {tmp_path / 'none'}/: skipping (make pretrained)" in capsys.readouterr().out
    _, out = sources
    monkeypatch.setenv(ENV_VAR, str(out))
    assert plan_pretrained(r) == 0
    text = capsys.readouterr().out
    assert re.search(r"pretrained planar: top grasp u=\S+ v=\S+ angle=\S+deg depth=\S+m width=\S+m quality=0\.\d+",
                     text)
    assert (r / "overlay_pretrained_planar.png").is_file() and (r / "grasps_pretrained_planar.json").is_file()
    # the untrained 6-DoF pair may find no clear grasp: either a top grasp or the demo's note, never a failure
    assert "pretrained 6dof: top grasp" in text or "pretrained 6-DoF models proposed no feasible grasp" in text
    (out / "vae.ckpt").rename(tmp_path / "vae.ckpt")
    try:
        assert plan_pretrained(r) == 0
        assert "pretrained 6dof model not found in" in capsys.readouterr().out
    finally:
        (tmp_path / "vae.ckpt").rename(out / "vae.ckpt")


def test_model_card_is_written_from_the_reports_and_says_what_is_missing(tmp_path):
    from scripts.model_card import write_card

    out, runs = tmp_path / "pretrained", tmp_path / "runs"
    (runs / "eval" / "clutter_packed").mkdir(parents=True)
    out.mkdir()
    (out / "manifest.json").write_text(json.dumps({"files": {"gqcnn.ckpt": {
        "size_bytes": 1_234_567, "sha256": "ab" * 32, "train_config": "configs/train/gqcnn_pretrained.yaml",
        "train_wall_s": 600.0}}}))
    (runs / "eval" / "clutter_packed" / "report.json").write_text(json.dumps({"policies": {
        "gqcnn": {"gsr": 0.8125, "gsr_ci": [0.7, 0.9], "dr": 0.75, "dr_ci": [0.6, 0.85], "attempts": 32,
                  "plan_p50_s": 0.1, "plan_p95_s": 0.2}}, "skipped": {"vae": "no checkpoints"}}))
    text = write_card(out, runs, tmp_path / "no_data", tmp_path / "no_heldout").read_text()
    assert "| `gqcnn.ckpt` | 1.23 MB | `abababababababab...` |" in text and "10.0 min" in text
    assert "| packed | gqcnn | 81.2% | 70.0-90.0 | n/a | 75.0% | 60.0-85.0 | 32 | 100 ms / 200 ms |" in text
    assert "| packed | vae: skipped (no checkpoints)" in text and "| pile | not measured |" in text
    assert "training dataset: not found" in text and text.count("Not measured") == 3
    assert "Not recorded (`RUNS/recipe.json` not found" in text and "the recipe's evaluation mines none" in text
    assert "Sensor noise: not recorded." in text and "(objects not recorded)" in text
    assert "Clutter scenes: not recorded." in text
    assert "averaged over (not recorded) robust samples" in text and "gqcnn (no time limit recorded)" in text
    # what the runs recorded: the dataset's robust draws and each run's max_minutes
    data = tmp_path / "data"
    data.mkdir()
    (data / "manifest.json").write_text(json.dumps({"config_hash": "c" * 64, "config": {"name": "train", "analytic": {
        "gfo": {"noise": {"num_samples": 64, "stratified": True}}}}}))
    assert "- Label of gqcnn, vae, evaluator: `(not recorded)`." in text
    gfo = "data:\n  label: {rules: {analytic/gfo_margin: {'>=': 1.0}}}\n"
    phys = "data:\n  label: {rules: {physics/success_rate: {'>=': 0.5}}}\nmodel: {arch: grasp_frame}\n"
    for kind, minutes, extra in (("gqcnn", 15.0, gfo), ("vae", 60.0, gfo), ("evaluator", 60.0, phys)):
        (runs / kind).mkdir()
        (runs / kind / "config.yaml").write_text(f"kind: {kind}\nmax_minutes: {minutes}\n{extra}")
    text = write_card(out, runs, data, tmp_path / "no_heldout").read_text()
    assert "- Label of gqcnn, vae: `analytic/gfo_margin >= 1`." in text
    assert "- Label of evaluator (grasp_frame): `physics/success_rate >= 0.5`." in text
    assert "averaged over 64 Latin-hypercube robust samples" in text
    from scripts.model_card import gfo_samples

    assert gfo_samples({"config": {"analytic": {"gfo": None}}}) == "(not recorded)" == gfo_samples(None)
    assert "at most gqcnn 15 min, vae 60 min, evaluator 60 min;" in text and "was fine-tuned" not in text
    # a fine-tuned evaluator: both runs' minutes, and how the second one ran
    (runs / "evaluator_exec" / "checkpoints").mkdir(parents=True)  # a finished fine-tuning run
    (runs / "evaluator_exec" / "checkpoints" / "best.ckpt").write_bytes(b"")
    (runs / "evaluator_exec" / "pretrained_train.json").write_text("{}")
    mined = tmp_path / "mined"
    mined.mkdir()
    (mined / "index.json").write_text(json.dumps({"shards": {"a": {"count": 120}, "b": {"count": 24}}}))
    (mined / "config.yaml").write_text("kind: onpolicy\nview_stride: 3\nphysics: {mode: table}\n")
    share = phys.replace("data:\n", f"data:\n  hard_negative_fraction: 0.1\n  extra_fraction: 0.5\n"
                                     f"  extra_grasps: [{mined}]\n")
    (runs / "evaluator_exec" / "config.yaml").write_text(
        f"kind: evaluator\nmax_minutes: 25.0\ntrainer: {{lr: 0.0003}}\n{share}")
    text = write_card(out, runs, data, tmp_path / "no_heldout").read_text()
    assert "at most gqcnn 15 min, vae 60 min, evaluator 60 + 25 min;" in text
    flat = " ".join(text.split())
    assert (f"then the evaluator was fine-tuned from that checkpoint on 144 on-policy grasps from 2 cloud shards, one "
            f"view in 3, in `{mined}` (physics: the dataset's protocol with mode: table)") in flat
    assert "0.5 of each item" in flat
    assert ("by `configs/train/evaluator_exec_pretrained.yaml` (lr 0.0003, hard-negative share 0.1, at most 25 "
            "min)") in flat
    assert "- Label of evaluator (grasp_frame): `physics/success_rate >= 0.5`." in text
    # a fine-tuning round stopped before it finished: the export took the first stage, and so does the card
    (runs / "evaluator_exec" / "pretrained_train.json").unlink()
    text = write_card(out, runs, data, tmp_path / "no_heldout").read_text()
    assert "was fine-tuned" not in text and "evaluator 60 min;" in text


def test_model_card_says_when_the_labels_simulated_legacy_shapes():
    from scripts.model_card import shapes_note

    legacy = {"config": {"physics": {"decomposition": {"resolution": 100000}}}}
    assert "legacy convex decomposition" in shapes_note(legacy) and shapes_note(legacy).endswith("shapes.\n")
    assert shapes_note({"config": {"physics": {"decomposition": {"max_outside": 0.002}}}}) == ""
    assert shapes_note(None) == "" == shapes_note({"config": {}})
    both = shapes_note(legacy, legacy)
    assert both.startswith(shapes_note(legacy)) and "held-out dataset's stored physics labels" in both


def test_model_card_sampler_section_shows_the_split_ranking_beside_the_label_column():
    from scripts.model_card import sampler_section

    auc = {"auc": 0.7, "auc_per_object": 0.75, "n": 100}
    lines = sampler_section({"num_views": 2, "num_objects": 1, "label": "x", "methods": {}, "target": {},
                             "split_ranking": {"views": 12, "vs_label": auc, "vs_physics": auc,
                                               "reference_vs_physics": {"auc": 0.83, "auc_per_object": 0.8},
                                               "reference": "analytic/gfo_margin",
                                               "physics_label": "physics/success_rate >= 0.5"}})
    text = "\n".join(lines)
    assert "(12 views, 100 grasps; physics = the stored `physics/success_rate >= 0.5`)" in text
    assert "| evaluator | physics | 0.700 | 0.750 |" in text
    assert "| `analytic/gfo_margin` (the label column) | physics | 0.830 | 0.800 |" in text


def test_model_card_sampler_section_shows_each_methods_own_sample_ranking():
    from scripts.model_card import sampler_section

    own = {"auc": 0.71, "auc_per_object": 0.78, "n": 480}
    methods = {"vae": {"num_samples": 10, "physics": {"success_rate": 0.5, "sample_ranking": own}},
               "random": {"num_samples": 10, "physics": {"success_rate": 0.1}}}
    text = "\n".join(sampler_section({"num_views": 2, "num_objects": 1, "label": "x", "methods": methods,
                                      "target": {}}))
    assert "own physics-checked samples (the ranking the planner relies on): vae ROC-AUC 0.710 pooled, " \
           "0.780 per object (480)." in text
    assert "random ROC-AUC" not in text
    assert "own physics-checked" not in "\n".join(sampler_section({"methods": {"vae": {}}, "target": {}}))


def test_model_card_onpolicy_section_shows_each_evaluator_or_says_it_was_not_run():
    from models.benchmark.onpolicy_ranking import ranking_summary
    from scripts.model_card import onpolicy_section

    r = ranking_summary([np.array([0.9, 0.1])], [np.array([True, False])], [np.zeros(2)], [np.array([1, 0])], (0.5,))
    text = onpolicy_section({"evaluators": {"v3": r, "v4": r}, "config": {"mined": "data/onpolicy_heldout"}})
    assert text.startswith("1 views, 2 mined candidates (1 physics successes: `physics/success_rate >= 0.5`), "
                           "`data/onpolicy_heldout`.")
    assert "| v3 | 1.000 / 1.000 | 1.000 | 0.500 | 0.000 | 0.500, 1.000 |" in text and "| v4 |" in text
    assert onpolicy_section(None).startswith("Not measured")


def test_make_pretrained_root_puts_every_product_under_it(tmp_path, monkeypatch):
    import scripts.pretrained as sp

    monkeypatch.delenv(sp.ROOT_ENV, raising=False)
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "shipped"))
    r = tmp_path / "r"
    paths = sp.recipe_paths(sp.make_parser().parse_args(["--root", str(r)]))
    assert paths == sp.RecipePaths(data=r / "data/pretrained", runs=r / "runs/pretrained", out=r / "pretrained",
                                   onpolicy_table=r / "data/onpolicy_table",
                                   heldout=r / "data/heldout", root=r)  # the exported models too: not the shipped
    monkeypatch.setenv(sp.ROOT_ENV, str(tmp_path / "env"))
    paths = sp.recipe_paths(sp.make_parser().parse_args(["--data", str(tmp_path / "d")]))
    assert paths.data == tmp_path / "d" and paths.runs == tmp_path / "env/runs/pretrained"
    assert paths.out == tmp_path / "env/pretrained"
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert sp.recipe_paths(sp.make_parser().parse_args(["--root", "~/x"])).runs == tmp_path / "home/x/runs/pretrained"
    monkeypatch.delenv(sp.ROOT_ENV)
    paths = sp.recipe_paths(sp.make_parser().parse_args([]))
    assert paths.heldout == Path("data/heldout") and paths.out == tmp_path / "shipped"  # no root: pretrained/
    # the default recipe runs every step but the on-policy round (docs/pretrained.md: it did not help)
    assert sp._steps(sp.make_parser().parse_args([]).steps, False) == [
        "dataset", "gqcnn", "vae", "evaluator", "export", "evaluate", "card"]


def test_a_recipe_with_a_root_keeps_its_decompositions_under_it(tmp_path, monkeypatch):
    """From an empty root the recipe computes the convex decompositions in its own time (ROOT/cache), records how
    many the cache held at its first call, and leaves the caller's environment as it was."""

    import scripts.pretrained as sp
    from dataset_gen.sim.decompose import default_cache_dir

    monkeypatch.delenv(sp.CACHE_ENV, raising=False)
    root, runs = tmp_path / "r", tmp_path / "r/runs/pretrained"
    with sp.root_cache(root, runs) as folder:
        assert folder == root / "cache/vhacd" == default_cache_dir()  # what the steps' subprocesses inherit
    assert sp.CACHE_ENV not in os.environ
    assert json.loads((runs / "recipe.json").read_text())["cache"] == {"dir": str(root / "cache/vhacd"),
                                                                     "decompositions_at_start": 0}
    folder.mkdir(parents=True)
    (folder / "a.obj").write_text("o piece_0\n")
    with sp.root_cache(root, runs):  # a resumed run keeps its first record
        pass
    assert json.loads((runs / "recipe.json").read_text())["cache"]["decompositions_at_start"] == 0
    other = tmp_path / "mine"
    monkeypatch.setenv(sp.CACHE_ENV, str(other))  # a cache the user names wins
    with sp.root_cache(tmp_path / "r2", tmp_path / "r2/runs") as folder2:
        assert folder2 == other / "vhacd"
    assert os.environ[sp.CACHE_ENV] == str(other)
    monkeypatch.delenv(sp.CACHE_ENV)
    with pytest.raises(RuntimeError), sp.root_cache(tmp_path / "r4", tmp_path / "r4/runs"):  # a failing step
        assert os.environ[sp.CACHE_ENV] == str(tmp_path / "r4/cache")
        raise RuntimeError("step failed")
    assert sp.CACHE_ENV not in os.environ  # restored all the same
    runs3 = tmp_path / "r3/runs"
    runs3.mkdir(parents=True)
    (runs3 / "recipe.json").write_text(json.dumps({"steps": [{"step": "dataset", "wall_s": 1.0}]}))
    with sp.root_cache(tmp_path / "r3", runs3):  # a run begun before the record: nothing guessed
        pass
    assert "cache" not in json.loads((runs3 / "recipe.json").read_text())
    with sp.root_cache(tmp_path / "r5", tmp_path / "r5/runs", record=False):  # a first call without the dataset
        pass
    assert not (tmp_path / "r5/runs/recipe.json").exists()


def test_model_card_states_the_run_its_commit_machine_and_step_times(tmp_path):
    from scripts.model_card import protocol_words, run_section, scenes_line, sensors_line

    runs = tmp_path / "runs"
    runs.mkdir()
    assert run_section(runs)[0].startswith("Not recorded")
    steps = [{"step": step, "wall_s": wall, "commit": "a" * 40, "dirty": False, "ended": f"2026-12-24T{end}:00Z"}
             for step, wall, end in (("dataset", 1800.0, "00:30"), ("train", 1500.0, "00:55"),
                                     ("onpolicy", 600.0, "01:05"), ("evaluate", 2400.0, "01:45"),
                                     ("evaluate", 600.0, "02:00"))]
    (runs / "recipe.json").write_text(json.dumps({"steps": steps}))
    (runs / "environment.json").write_text(json.dumps({"environments": [{"cpu": "AMD EPYC", "cpu_count": 2}]}))
    lines = run_section(runs)
    assert lines[0] == "- Commit: `aaaaaaaaaaaa`; last step ended 2026-12-24T02:00:00Z."
    assert lines[1].startswith("- Machine: AMD EPYC, 2 cores")
    assert lines[2].startswith("- Convex decompositions: not recorded")
    assert lines[3] == ("- Wall time per step: dataset 30.0 min, train 25.0 min, onpolicy 10.0 min, evaluate 50.0 min; "
                        "**115.0 min in all** (incomplete: export not recorded as finished, so the budget is not "
                        "judged).")
    steps.append({"step": "export", "wall_s": 6.0, "commit": "a" * 40, "ok": True})
    (runs / "recipe.json").write_text(json.dumps({"steps": steps}))
    assert "115.1 min in all** (budget 120 min: met)." in run_section(runs)[3]
    (runs / "recipe.json").write_text(json.dumps({"steps": steps, "cache": {"dir": "/r/cache/vhacd",
                                                                            "decompositions_at_start": 0}}))
    assert run_section(runs)[2] == ("- Convex decompositions: cached in `/r/cache/vhacd`, which held 0 when the run "
                                    "started (every one was computed in the run's time, as on a fresh machine).")
    steps.append({"step": "evaluate", "wall_s": 1200.0, "commit": "b" * 40, "dirty": True, "ok": False})
    (runs / "recipe.json").write_text(json.dumps({"steps": steps}))
    lines = run_section(runs)
    assert "`bbbbbbbbbbbb` (tree dirty)" in lines[0] and "resumed across commits" in lines[0]
    assert "135.1 min in all** (budget 120 min: not met); 1 failed call(s) included." in lines[3]
    no_round = [c for c in steps[:-1] if c["step"] != "onpolicy"]  # the default recipe: no on-policy round
    (runs / "recipe.json").write_text(json.dumps({"steps": no_round}))
    assert "105.1 min in all** (budget 120 min: met)." in run_section(runs)[3]
    (runs / "recipe.json").write_text(json.dumps({"steps": "nonsense"}))
    assert run_section(runs)[0].startswith("Not recorded")
    rep = {"protocol": {"name": "headline", "grip_force_n": 20.0, "execution_noise": False,
                        "depth_noise": {"gamma_shape": 1000.0, "gaussian_sigma": 0.005, "gaussian_corr_length": 4.0,
                                        "gaussian_prob": 0.5, "gaussian_grid": "bilinear"},
                        "success": "held after the shake", "success_vgn": "held after the lift"}}
    assert protocol_words(rep) == ("Protocol `headline`: 20 N per finger, nominal execution, depth noise "
                                   "`giga_dex`. Success: held after the shake; VGN's: held after the lift.")
    rep["protocol"]["depth_noise"] = {"gaussian_sigma": 0.002, "dropout_prob": 0.01}
    assert "depth noise Gaussian + dropout." in protocol_words(rep)
    assert protocol_words({}) == "Protocol not recorded."
    assert protocol_words({"protocol": {"name": "x"}}).startswith(  # a partial record: words, not a traceback
        "Protocol `x`: grip force not recorded per finger, not recorded execution")
    from dataset_gen.config import to_dict
    from dataset_gen.observe.noise import NOISE_PRESETS, make_noise

    mix = [to_dict(NOISE_PRESETS["structured_light"]), to_dict(make_noise("industrial", dropout_prob=0.02))]
    m = {"config": {"noise_mix": mix, "scenes": {"count": 200, "objects_per_scene": 5, "kinds": ["pile", "bin"]}}}
    assert sensors_line(m) == ("Sensor noise: each training image draws one of 2 sensor models (`noise_mix`: "
                               "`structured_light`, Gaussian + shadows + dropout + edge dropout; "
                               "docs/observations.md).")
    assert sensors_line({"config": {"noise": {}}}) == "Sensor noise: none for every image."
    assert scenes_line(m).startswith("200 clutter scenes of 5 objects, kinds pile, bin in turn")
    assert scenes_line({"config": {"scenes": {"count": 0}}}) == "No clutter scenes."


def test_make_pretrained_evaluate_lanes_overlap_and_a_failure_stops_the_held_out_job(tmp_path, monkeypatch, capsys):
    import threading

    import scripts.pretrained as sp

    class FakeJob:  # the held-out dataset job: runs until stopped (or until it is waited for)
        started, terminated = [], []

        def __init__(self, cmd, **kw):
            FakeJob.started.append(cmd)
            self.returncode = None

        def poll(self):
            return self.returncode

        def wait(self, timeout=None):
            if self.returncode is None:
                self.returncode = 0
            return self.returncode

        def terminate(self):
            FakeJob.terminated.append(True)
            self.returncode = -15

    monkeypatch.setattr(sp.subprocess, "Popen", FakeJob)
    monkeypatch.setattr(sp, "dataset_finished", lambda data, config=None: False)
    monkeypatch.setattr(sp, "git_state", lambda root=None: {"commit": None, "dirty": None})
    barrier = threading.Barrier(2, timeout=10)
    logs = []

    def overlapping(cmd, log=None):  # the first evaluation of each lane meets the other's: they run side by side
        logs.append(log)
        if any(a.endswith(("clutter_packed", "sampler")) for a in cmd):
            barrier.wait()
        return 0

    monkeypatch.setattr(sp, "run_command", overlapping)
    runs, out, heldout = tmp_path / "runs", tmp_path / "out", tmp_path / "heldout"
    argv = ["--runs", str(runs), "--out", str(out), "--heldout", str(heldout), "--steps", "evaluate"]
    assert sp.main(argv) == 0, capsys.readouterr().err
    assert len(logs) == 5 and all(log is not None and log.name == "eval.log" for log in logs)  # one log each
    # a lane that fails: the other lane starts nothing more, the held-out job is stopped, the step says which
    shutil.rmtree(runs / "eval")
    FakeJob.started.clear()
    calls = []

    def failing(cmd, log=None):
        calls.append(cmd)
        return 3 if any(a.endswith("clutter_packed") for a in cmd) else 0

    stopped = threading.Event()

    class LongJob(FakeJob):  # still generating when the lane fails: its readers wait until it is stopped
        def wait(self, timeout=None):
            stopped.wait(10)
            return self.returncode

        def terminate(self):
            super().terminate()
            stopped.set()

    monkeypatch.setattr(sp, "run_command", failing)
    monkeypatch.setattr(sp.subprocess, "Popen", LongJob)
    assert sp.main(argv + ["--evaluations", "clutter_packed,gqcnn,sampler"]) == 2  # packed | (the job), readers
    err = capsys.readouterr().err
    assert "evaluate: clutter_packed failed with exit code 3 (see " in err and "clutter_packed/eval.log)" in err
    ran = [Path(next(a for a in c if a.startswith("out="))[4:]).name for c in calls]
    assert len(FakeJob.started) == 1 and FakeJob.terminated and ran == ["clutter_packed"]  # gqcnn waited, never ran
    rec = json.loads((runs / sp.RECIPE_RECORD).read_text())["steps"]
    assert [(r["step"], r["ok"]) for r in rec] == [("evaluate", True), ("evaluate", False)]
    # the job fails while both lanes wait for it: no reader runs, in either lane, and the step says why

    class FailingJob(FakeJob):
        def wait(self, timeout=None):
            self.returncode = 3
            return 3

    calls.clear()
    monkeypatch.setattr(sp.subprocess, "Popen", FailingJob)
    assert sp.main(argv + ["--evaluations", "gqcnn,sampler"]) == 2
    assert "the held-out dataset job failed with exit code 3" in capsys.readouterr().err and calls == []


def test_the_held_out_job_starts_with_the_first_step_at_idle_priority_and_is_stopped_when_a_step_fails(
        tmp_path, monkeypatch, capsys):
    import scripts.pretrained as sp

    events = []

    class FakeJob:  # the held-out dataset job: records how it was started, runs until waited for or stopped
        def __init__(self, cmd, **kw):
            events.append(("started", cmd, kw.get("preexec_fn")))
            self.returncode = None

        def poll(self):
            return self.returncode

        def wait(self, timeout=None):
            events.append(("waited",))
            self.returncode = 0 if self.returncode is None else self.returncode
            return self.returncode

        def terminate(self):
            events.append(("terminated",))
            self.returncode = -15

    rc = {"dataset": 0}

    def fake_run(cmd, log=None):
        step = "dataset" if "dataset_gen" in cmd else "eval"
        events.append((step, cmd))
        return rc.get(step, 0)

    monkeypatch.setattr(sp.subprocess, "Popen", FakeJob)
    monkeypatch.setattr(sp, "run_command", fake_run)
    monkeypatch.setattr(sp, "dataset_finished", lambda data, config=None: False)
    monkeypatch.setattr(sp, "git_state", lambda root=None: {"commit": None, "dirty": None})
    runs = tmp_path / "runs"
    argv = ["--runs", str(runs), "--out", str(tmp_path / "out"), "--heldout", str(tmp_path / "heldout"),
            "--data", str(tmp_path / "data"), "--steps", "dataset,evaluate"]
    def first_reader():
        return min(i for i, e in enumerate(events) if e[0] == "eval"
                   and any(a.endswith(("sampler", "policy", "gqcnn")) for a in e[1]))

    assert sp.main(argv) == 0, capsys.readouterr().err
    kinds = [e[0] for e in events]
    assert kinds[:2] == ["started", "dataset"]  # before the first step, with every worker, at idle priority
    started = events[0]
    assert "heldout.yaml" in started[1][started[1].index("--config") + 1]
    assert started[1][started[1].index("--workers") + 1] == "2" and started[2] is sp.idle_priority
    # still running when the evaluate step begins: restarted at normal priority (--resume keeps its shards), with
    # one worker beside the lane that runs the clutter benchmark, and waited for before the first reader
    assert kinds[2:5] == ["terminated", "waited", "started"]
    again = events[4]
    assert again[2] is None and again[1][again[1].index("--workers") + 1] == "1" and "--resume" in again[1]
    assert kinds.count("started") == 2 and kinds.index("waited", 4) < first_reader()
    # a job that finished in the idle time is used as it is: no restart, no second job
    events.clear()
    shutil.rmtree(runs)

    class DoneJob(FakeJob):
        def poll(self):
            return 0

    monkeypatch.setattr(sp.subprocess, "Popen", DoneJob)
    assert sp.main(argv) == 0, capsys.readouterr().err
    kinds = [e[0] for e in events]
    assert kinds.count("started") == 1 and "terminated" not in kinds and kinds.index("waited") < first_reader()
    # one that failed early: the step after which it is noticed fails, naming its log
    events.clear()
    shutil.rmtree(runs)

    class FailedJob(FakeJob):
        def poll(self):
            return 1

        def wait(self, timeout=None):
            events.append(("waited",))
            return 1

    monkeypatch.setattr(sp.subprocess, "Popen", FailedJob)
    assert sp.main(argv) == 2
    assert "the held-out dataset job failed with exit code 1 (see " in capsys.readouterr().err
    assert [e[0] for e in events] == ["started", "dataset", "waited"]  # no evaluation ran
    monkeypatch.setattr(sp.subprocess, "Popen", FakeJob)
    # a failing earlier step: the job is stopped (what it wrote resumes), the step says so
    events.clear()
    shutil.rmtree(runs)
    rc["dataset"] = 4
    assert sp.main(argv) == 2
    assert "dataset: python -m dataset_gen failed with exit code 4" in capsys.readouterr().err
    assert [e[0] for e in events] == ["started", "dataset", "terminated", "waited"]
    # a SIGTERM to the recipe (as from `kill PID`) is an interruption: the job is stopped, the exit code 130
    events.clear()
    shutil.rmtree(runs)
    rc["dataset"] = 0

    def killed(cmd, log=None):
        events.append(("dataset", cmd))
        os.kill(os.getpid(), signal.SIGTERM)
        return 0

    monkeypatch.setattr(sp, "run_command", killed)
    before = signal.getsignal(signal.SIGTERM)
    assert sp.main(argv) == 130
    assert "interrupted; the same command resumes" in capsys.readouterr().err
    assert [e[0] for e in events] == ["started", "dataset", "terminated", "waited"]
    assert signal.getsignal(signal.SIGTERM) is before  # the caller's handler is back
    monkeypatch.setattr(sp, "run_command", fake_run)
    # one worker, or nothing before the evaluate step: no idle job (the evaluate step starts its own)
    events.clear()
    rc["dataset"] = 0
    assert sp.main(argv + ["--workers", "1"]) == 0
    assert [e[0] for e in events][:2] == ["dataset", "started"]


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux's")
def test_idle_priority_puts_a_child_on_sched_idle():
    import subprocess

    from scripts.pretrained import idle_priority

    code = "import os; print(os.sched_getscheduler(0) == os.SCHED_IDLE)"
    out = subprocess.run([sys.executable, "-c", code], preexec_fn=idle_priority, capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "True"


def test_model_card_gives_the_work_units_cpu_time_beside_their_wall_time():
    """A unit's wall seconds count its waits for a core (an idle-priority job's); the card gives the CPU where every
    unit recorded it, and says so where some did not (a dataset made before ``cpu_s``)."""
    from scripts.model_card import _work_hours
    t = {"worker_s": {"label": 7200.0, "render": 1044.0}, "worker_cpu_s": {"label": 1000.0, "render": 188.0},
         "units": 80, "units_without_cpu_s": 0}  # an example, not a measured run
    assert _work_hours(t) == "work units: 2.29 h of wall time, 0.33 core-hours of CPU"
    assert _work_hours({**t, "units_without_cpu_s": 3}).endswith("; CPU not recorded for 3 of 80 units")
    assert _work_hours({"worker_s": {"label": 3600.0}}) == "work units: 1.00 h of wall time (no CPU time recorded)"
