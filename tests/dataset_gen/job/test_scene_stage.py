"""Stage 3 of the dataset job: cluttered scenes of labelled objects (real meshes, pybullet, rendering)."""

import shutil

import numpy as np
import pytest
import trimesh

from dataset_gen.analytic.collision import CollisionChecker
from dataset_gen.gripper import GripperSpec
from dataset_gen.job.pipeline import JobError, dataset_hashes, run_job
from dataset_gen.job.scene_stage import FAIL_VALUES, SceneDatasetConfig, neighbour_collisions, scene_members
from dataset_gen.job.storage import open_dataset
from tests.dataset_gen.job.test_pipeline import small_cfg

SCENES = {"count": 2, "objects_per_scene": 3, "views_per_scene": 1}


def test_scene_members_are_seeded_per_scene_and_stay_in_one_split():
    by_split = {"train": [0, 2, 3, 5, 7], "val": [1], "test": [4, 6]}
    draws = [scene_members(0, k, by_split, 3) for k in range(40)]
    assert draws == [scene_members(0, k, by_split, 3) for k in range(40)]
    for split, idx in draws:
        assert set(idx) <= set(by_split[split]) and len(idx) == min(3, len(by_split[split]))
        assert idx == sorted(set(idx))
    counts = {s: sum(d[0] == s for d in draws) for s in by_split}
    assert counts["train"] > counts["test"] > 0  # in proportion to the splits' sizes
    assert draws != [scene_members(1, k, by_split, 3) for k in range(40)]
    with pytest.raises(JobError, match="no labelled object"):
        scene_members(0, 0, {"train": []}, 3)


def test_scene_config_rejects_bad_values():
    for bad in ({"count": -1}, {"objects_per_scene": 0}, {"kinds": ("heap",)}, {"kinds": ()},
                {"views_per_scene": 0}):
        with pytest.raises(JobError):
            SceneDatasetConfig(**bad)


def test_neighbour_collision_of_a_finger_sweeping_through_a_box():
    g = GripperSpec()
    box = trimesh.creation.box((0.04, 0.04, 0.04))
    checker = CollisionChecker(box, g)
    radius = float(np.linalg.norm(box.vertices, axis=1).max())
    T_box = np.eye(4)
    T_box[:3, 3] = [0.0, 0.0, 0.02]
    # Top-down grasps (approach -z in the world: gripper z points down) at the box's side: the finger at
    # +-x half the opening lands on the box when the grasp centre is beside it, and not when it is far.
    R_down = np.diag([1.0, -1.0, -1.0])
    T = np.repeat(np.eye(4)[None], 3, axis=0)
    T[:, :3, :3] = R_down
    half = g.max_opening / 2
    T[0, :3, 3] = [-half, 0.0, 0.03]   # the +x finger comes down on the box's centre
    T[1, :3, 3] = [0.5, 0.0, 0.03]     # far away
    T[2, :3, 3] = [-half - 0.05, 0.0, 0.03]  # 5 cm further: clear
    hit = neighbour_collisions(T, [(checker, T_box, radius)], reach=0.2)
    assert hit.tolist() == [True, False, False]
    assert not neighbour_collisions(T[:0], [(checker, T_box, radius)], reach=0.2).any()


@pytest.fixture(scope="module")
def scened(tmp_path_factory):
    out = tmp_path_factory.mktemp("objects")
    run_job(small_cfg(), out, workers=1, progress=False)
    before = {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*.npz"))}
    manifest = run_job(small_cfg(scenes=SCENES), out, workers=1, resume=True, progress=False)
    return out, before, manifest


def test_scenes_added_by_resume_reuse_the_objects_and_carry_their_labels(scened):
    out, before, manifest = scened
    after = {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*.npz"))}
    assert all(after[k] == v for k, v in before.items())  # stages 1-2 untouched
    assert manifest.stats["counts"]["scenes"] == 2
    assert manifest.config_hash == dataset_hashes(small_cfg(scenes=SCENES))[0] != dataset_hashes(small_cfg())[0]
    ds = open_dataset(out)
    assert ds.verify() == []
    scene_shards = [s for s in ds.shards("cloud") if s.scene is not None]
    assert scene_shards and all(s.object_index == -1 and s.split in ("train", "val", "test") for s in scene_shards)
    for s in scene_shards:
        assert s in ds.shards("cloud", s.split)
    split_of = manifest.split_of()
    objects = {s.object_index: ds.read(s) for s in ds.shards("object")}
    for s in scene_shards:
        c = ds.read(s)
        assert c["view_object_index"].tolist() == [-1] * len(c["points"])
        assert {split_of[int(i)] for i in np.unique(c["grasp_object_index"])} == {s.split}
        hit = c["label/scene/neighbour_collision"] > 0
        for key in ("analytic/gfo_margin", "physics/success", "analytic/com_line_dist"):
            ref = np.array([objects[int(o)][f"grasps/qualities/{key}"][int(g)]
                            for o, g in zip(c["grasp_object_index"], c["grasp_index"])])
            got = c[f"label/{key}"]
            np.testing.assert_array_equal(got[~hit], ref[~hit])  # the object's own labels, carried over
            if key in FAIL_VALUES:
                assert np.all(got[hit] == FAIL_VALUES[key])
            else:
                np.testing.assert_array_equal(got[hit], ref[hit])
        # grasps are in the camera frame of their view: the points lie in front of the camera
        assert np.all(c["points"][..., 2] > 0.3)


def test_scene_stage_is_deterministic_and_grows_with_count(scened, tmp_path):
    out, _, _ = scened
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    for p in copy.glob("*/scene_*.npz"):
        p.unlink()
    ref = {p.name: p.read_bytes() for p in sorted(out.glob("*/scene_*.npz"))}
    run_job(small_cfg(scenes=SCENES), copy, workers=2, resume=True, progress=False)  # missing files: redone
    assert {p.name: p.read_bytes() for p in sorted(copy.glob("*/scene_*.npz"))} == ref
    m = run_job(small_cfg(scenes={**SCENES, "count": 3}), copy, workers=1, resume=True, progress=False)
    assert m.stats["counts"]["scenes"] == 3
    assert {p.name: p.read_bytes() for p in sorted(copy.glob("*/scene_*.npz")) if p.name in ref} == ref


def test_training_readers_take_scene_shards_with_their_split(scened):
    from models.gqcnn.data import scan_image_split
    from models.label_rules import LabelConfig
    from models.sixdof.data import CloudDataConfig, EvaluatorGraspDataset, load_collision_checkers, load_views

    out, _, _ = scened
    ds = open_dataset(out)
    label = LabelConfig(rules={"analytic/gfo_margin": {">=": 1.0}})
    for split in ("train", "val", "test"):
        scene = [s for s in ds.shards("image", split) if s.scene is not None]
        if not scene:
            continue
        sp, _ = scan_image_split(ds, split, label)
        assert sp.n_rows == sum(s.count for s in ds.shards("image", split)) and sp.n > 0  # scene rows included
    views = [v for s in ("train", "val", "test") for v in load_views(ds, s, label)]
    scene_views = [v for v in views if v.object_index == -1]
    assert scene_views and all(len(v.points) > 0 for v in scene_views)
    checkers = load_collision_checkers(ds, [v.object_index for v in views], GripperSpec())
    assert -1 not in checkers
    item = EvaluatorGraspDataset(scene_views, CloudDataConfig(root=str(out), label=label, grasps_per_cloud=8),
                                 GripperSpec(), 0, True, checkers)[0]
    assert item["points"].shape[1] == 3 and item["label"].shape == (8,)


def test_a_manifest_hashed_before_a_legacy_field_existed_still_resumes(scened, tmp_path, monkeypatch):
    """A dataset written before a config field existed (its hash computed without it) resumes under a config that
    sets the field to its legacy value: nothing is redone, and the manifest is rewritten with today's hashes."""
    import json

    import dataset_gen.job.pipeline as pipeline
    import scripts.pretrained as sp

    out = tmp_path / "old"
    shutil.copytree(scened[0], out)
    cfg = small_cfg(scenes=SCENES)
    # pretend `stratified` (True in this config) is a field added later whose legacy value is True
    monkeypatch.setattr(pipeline, "LEGACY_DEFAULTS", {"stratified": True})
    now, old = pipeline.accepted_hashes(cfg)
    assert now == pipeline.dataset_hashes(cfg) and old != now
    m = json.loads((out / "manifest.json").read_text())
    m["config_hash"], m["stats"]["job"]["base_config_hash"] = old[0], old[1]
    for rec in m["stats"]["job"]["scenes"]:
        rec["scenes_hash"] = old[2]
    (out / "manifest.json").write_text(json.dumps(m))
    before = {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*.npz"))}
    manifest = run_job(cfg, out, workers=1, resume=True, progress=False)
    after = {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*.npz"))}
    assert after == before and manifest.stats["counts"]["scenes"] == 2
    m = json.loads((out / "manifest.json").read_text())
    assert m["config_hash"] == now[0] and {r["scenes_hash"] for r in m["stats"]["job"]["scenes"]} == {now[2]}
    # a legacy-hashed finished dataset counts as finished for make pretrained
    m["config_hash"] = old[0]
    (out / "manifest.json").write_text(json.dumps(m))
    (tmp_path / "cfg.yaml").write_text(json.dumps(pipeline.to_dict(cfg)))
    assert sp.dataset_finished(out, tmp_path / "cfg.yaml")
    # a field at another value than its legacy one is a different config
    monkeypatch.setattr(pipeline, "LEGACY_DEFAULTS", {"stratified": False})
    assert pipeline.accepted_hashes(cfg) == [now]


def test_a_legacy_shape_dataset_hashes_as_before_the_fidelity_test_existed():
    """A dataset labelled before the decomposition's fidelity test recorded no ``max_outside`` (nor its quantile
    and refinement ladder), though it recorded the older legacy field ``stratified``: ``max_outside: null`` (the
    legacy rule) accepts that hash; the faithful default does not, so such a dataset is never taken for a faithful
    one."""
    import dataset_gen.job.pipeline as pipeline
    from dataset_gen.config import config_hash

    legacy = small_cfg(physics={"num_trials": 1, "decomposition": {"max_outside": None}})
    faithful = small_cfg(physics={"num_trials": 1})
    full = pipeline.to_dict(legacy)
    for key in ("max_outside", "outside_quantile", "fine_resolutions"):
        del full["physics"]["decomposition"][key]
    old = config_hash({k: v for k, v in full.items() if k != "scenes"})  # the hash an old manifest recorded
    assert old in {h[0] for h in pipeline.accepted_hashes(legacy)}
    assert old not in {h[0] for h in pipeline.accepted_hashes(faithful)}


def test_a_dataset_made_before_the_working_force_still_counts_as_finished():
    """GripperSpec.working_force (the headline protocol's 20 N) came after datasets were made without it: the hash
    such a manifest recorded is accepted while the gripper keeps the default; another working force is not."""
    import dataset_gen.job.pipeline as pipeline
    from dataset_gen.config import config_hash

    cfg = small_cfg(physics={"num_trials": 1})
    full = pipeline.to_dict(cfg)
    del full["gripper"]["working_force"]
    old = config_hash({k: v for k, v in full.items() if k != "scenes"})
    assert old in {h[0] for h in pipeline.accepted_hashes(cfg)}
    other = small_cfg(physics={"num_trials": 1}, gripper={"preset": "panda", "working_force": 30.0})
    assert old not in {h[0] for h in pipeline.accepted_hashes(other)}


def test_scene_config_refuses_a_workspace_of_no_size():
    from dataset_gen.job.layout import JobError
    from dataset_gen.job.scene_stage import SceneDatasetConfig

    with pytest.raises(JobError, match="scenes.workspace_size"):
        SceneDatasetConfig(workspace_size=0.0)


def test_scene_clouds_follow_clean_depth_and_the_images_do_not(tmp_path):
    """``cloud.clean_depth`` reaches the scene stage: the scenes' image shards are the noisy dataset's byte for byte,
    their cloud shards are not (they come from ``SceneView.clean_depth``, the render before the noise:
    tests/dataset_gen/sim/test_scene.py)."""
    noisy = small_cfg(noise="structured_light", scenes=SCENES)
    clean = small_cfg(noise="structured_light", cloud={"num_points": 128, "clean_depth": True}, scenes=SCENES)
    shards = {}
    for name, cfg in (("noisy", noisy), ("clean", clean)):
        run_job(cfg, tmp_path / name, workers=1, progress=False)
        ds = open_dataset(tmp_path / name)
        shards[name] = {s.path: (tmp_path / name / s.path).read_bytes()
                        for kind in ("image", "cloud") for s in ds.shards(kind) if s.scene is not None}
    assert shards["noisy"].keys() == shards["clean"].keys()
    images = [p for p in shards["noisy"] if "image" in p]
    clouds = [p for p in shards["noisy"] if "cloud" in p]
    assert images and clouds
    assert all(shards["noisy"][p] == shards["clean"][p] for p in images)
    assert all(shards["noisy"][p] != shards["clean"][p] for p in clouds)
