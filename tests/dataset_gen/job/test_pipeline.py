"""The dataset job end to end on a very small real object set (real meshes, pybullet, rendering)."""

import json
import logging
import os
import shutil
import stat
import time

import numpy as np
import pytest
import trimesh

from dataset_gen.__main__ import main as cli_main
from dataset_gen.config import ConfigError, from_dict
from dataset_gen.job import pipeline as job_mod
from dataset_gen.job.pipeline import DatasetConfig, JobError, dataset_hashes, run_job, summary_lines
from dataset_gen.job.storage import StorageError, open_dataset
from dataset_gen.observe.render import OBJECT_ID_START, render_depth
from dataset_gen.sim.decompose import DECOMPOSITION_FORMAT

SMALL = {
    "name": "test",
    "seed": 7,
    "objects": {
        "name": "test",
        "sources": [
            {"kind": "random_urdfs", "ids": [3, 4]},
            {"kind": "primitive", "shape": "box", "size": [0.03, 0.05, 0.08]},
        ],
        "max_stable_poses": 2,
    },
    "sampling": {"num_grasps": 12},
    "analytic": {"robust": {"num_samples": 4}, "gfo": {"noise": {"num_samples": 4}}},  # labels: not under test here
    "physics": {"num_trials": 1, "decomposition": {"fine_resolutions": []}},  # the 1M-voxel stage: test_decompose
    "physics_labels": {"max_grasps": 4},
    "camera": {"width": 160, "height": 120, "fx": 131.25, "fy": 131.25, "views_per_pose": 1},
    "max_poses": 2,
    "image": {"crop_size": 24, "out_size": 16, "planar_tol_deg": 20.0},
    "cloud": {"num_points": 128},
    "shard_size": 64,
}


def small_cfg(**changes) -> DatasetConfig:
    data = json.loads(json.dumps(SMALL))
    data.update(changes)
    return from_dict(DatasetConfig, data)


def _shard_bytes(root):
    return {p.relative_to(root).as_posix(): p.read_bytes()
            for p in sorted(root.rglob("*.npz"))}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    manifest = run_job(small_cfg(), out, workers=1, progress=False)
    return out, manifest


def test_dataset_contents(reference):
    out, manifest = reference
    ds = open_dataset(out)
    assert ds.verify() == []
    (machine,) = json.loads((out / "environment.json").read_text())["environments"]  # the machine that made it
    assert machine["versions"]["pybullet"] and machine["blas"]
    counts = manifest.stats["counts"]
    assert counts["objects_done"] == 3 and counts["grasps"] > 0
    assert {o["split"] for o in manifest.objects} == {"train", "val", "test"}
    # Object files: grasps in the object frame plus labels under <source>/<metric>.
    obj = ds.read(ds.shards("object")[0])
    n = len(obj["grasps/transforms"])
    assert obj["grasps/transforms"].shape == (n, 4, 4)
    for key in ("analytic/epsilon", "analytic/robust_epsilon", "analytic/p_force_closure",
                "analytic/min_friction", "analytic/volume", "physics/success_rate"):
        assert obj[f"grasps/qualities/{key}"].shape == (n,)
    # Image shards: aligned crops with all labels.
    assert ds.count("image") == counts["image_records"] > 0
    img = ds.read(ds.shards("image")[0])
    assert img["crop"].shape[1:] == (16, 16) and img["crop"].dtype == np.float32
    assert np.all(img["grasp_depth"] > 0.3)  # camera on a 0.65-0.75 m view sphere
    assert "label/analytic/robust_epsilon" in img
    # Cloud shards: camera-frame clouds and grasps that index them.
    cloud = ds.read(ds.shards("cloud")[0])
    assert cloud["points"].shape[1:] == (128, 3)
    assert cloud["grasp_view"].max() < len(cloud["points"])
    # Grasp poses in the camera frame agree with the object-frame grasps through T_cam_obj.
    g = 0
    T_cam_obj = cloud["T_cam_obj"][cloud["grasp_view"][g]]
    src = [s for s in ds.shards("object") if s.object_index == ds.shards("cloud")[0].object_index][0]
    T_obj_grasp = ds.read(src)["grasps/transforms"][cloud["grasp_index"][g]]
    assert np.allclose(T_cam_obj @ T_obj_grasp, cloud["grasp_pose"][g], atol=1e-5)
    # Stats, CPU time of every unit, and the saved config.
    assert "analytic/robust_epsilon" in manifest.stats["labels"]
    t = manifest.timing
    assert t["units_without_cpu_s"] == 0 and t["units"] == 6 and t["worker_cpu_s"]["label"] > 0  # 3 label, 3 render
    assert t["worker_cpu_s"]["render"] > 0 and t["worker_cpu_s"]["scenes"] == 0
    assert any(line.startswith("worker CPU per stage (s): label ") for line in summary_lines(manifest))
    assert all(r["cpu_s"] > 0 for r in manifest.stats["job"]["labelled"])
    assert (out / "config.yaml").is_file()


def test_two_workers_byte_identical(reference, tmp_path):
    ref_out, _ = reference
    m = run_job(small_cfg(), tmp_path, workers=2, progress=False)
    assert _shard_bytes(tmp_path) == _shard_bytes(ref_out)
    assert m.timing["units_without_cpu_s"] == 0 and m.timing["worker_cpu_s"]["label"] > 0  # timed in the workers


def _nap(seconds):
    time.sleep(seconds)
    return {"slept": seconds}


def test_timed_call_counts_cpu_not_waiting():
    from dataset_gen.job.executors import timed_call
    res = timed_call(_nap, 0.3)
    assert res["slept"] == 0.3 and 0 <= res["cpu_s"] < 0.1  # a unit waiting (for a core, here a sleep) costs no CPU
    assert timed_call(len, [1, 2]) == 2  # results that are not dicts pass through


def test_interrupted_job_resumes_to_identical_output(reference, tmp_path, monkeypatch):
    ref_out, _ = reference
    real = job_mod.render_object

    def flaky(cfg, index, *args):
        if index == 2:
            raise KeyboardInterrupt  # as if Ctrl-C arrived while rendering the third object
        return real(cfg, index, *args)

    monkeypatch.setattr(job_mod, "render_object", flaky)
    with pytest.raises(KeyboardInterrupt):
        run_job(small_cfg(), tmp_path, workers=1, progress=False)
    partial = json.loads((tmp_path / "manifest.json").read_text())
    assert len(partial["stats"]["job"]["rendered"]) == 2  # finished work is on record
    monkeypatch.setattr(job_mod, "render_object", real)
    with pytest.raises(JobError, match="--resume"):
        run_job(small_cfg(), tmp_path, workers=1, progress=False)
    run_job(small_cfg(), tmp_path, workers=1, resume=True, progress=False)
    assert _shard_bytes(tmp_path) == _shard_bytes(ref_out)
    with pytest.raises(JobError, match="another config"):
        run_job(small_cfg(seed=8), tmp_path, workers=1, resume=True, progress=False)


def test_a_dataset_begun_at_another_decomposition_format_does_not_resume(reference, tmp_path, caplog):
    """Its physics labels would mix two shapes of the same objects: the job says why and what to do instead. One
    begun before datasets recorded the format resumes, with a warning, and stays marked unknown."""
    ref_out, manifest = reference
    assert manifest.stats["job"]["decomposition_format"] == DECOMPOSITION_FORMAT
    out = tmp_path / "ds"
    shutil.copytree(ref_out, out)
    m = json.loads((out / "manifest.json").read_text())
    m["stats"]["job"]["decomposition_format"] = DECOMPOSITION_FORMAT - 1
    (out / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(JobError, match=rf"cannot resume .*convex decompositions of format {DECOMPOSITION_FORMAT - 1}, "
                                       rf"and this code makes format {DECOMPOSITION_FORMAT} .*use a new --out"):
        run_job(small_cfg(), out, workers=1, resume=True, progress=False)
    del m["stats"]["job"]["decomposition_format"]
    (out / "manifest.json").write_text(json.dumps(m))
    before = _shard_bytes(out)
    with caplog.at_level(logging.WARNING, logger="dataset_gen.job.pipeline"):
        again = run_job(small_cfg(), out, workers=1, resume=True, progress=False)
    assert "before datasets recorded their convex decompositions' format" in caplog.text
    assert again.stats["job"]["decomposition_format"] is None and _shard_bytes(out) == before


def test_unknown_keys_listed():
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['num_grasp'\].*valid keys"):
        from_dict(DatasetConfig, {"sampling": {"num_grasp": 3}})


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_unwritable_output_reported_first(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
    with pytest.raises(JobError, match="not writable"):
        run_job(small_cfg(), ro / "out", progress=False)


def test_output_that_is_a_file_reported(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(JobError, match="not writable"):
        run_job(small_cfg(), f / "out", progress=False)


def test_corrupt_shard_detected_with_path(reference, tmp_path):
    import shutil

    ref_out, _ = reference
    copy = tmp_path / "copy"
    shutil.copytree(ref_out, copy)
    shard = sorted((copy / "image").glob("*.npz"))[0]
    shard.write_bytes(shard.read_bytes()[:-50])
    ds = open_dataset(copy)
    rec = [s for s in ds.shards("image") if s.path.endswith(shard.name)][0]
    with pytest.raises(StorageError, match=shard.name):
        ds.read(rec)
    assert any(shard.name in p for p in ds.verify())


def test_cli_errors_and_inspect(reference, tmp_path, capsys):
    ref_out, _ = reference
    bad = tmp_path / "bad.yaml"
    bad.write_text("objects:\n  sources:\n    - kind: random_urdfs\n      ids: [168]\n")
    assert cli_main(["--config", str(bad), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "168.obj: empty mesh" in capsys.readouterr().err
    assert cli_main(["inspect", str(ref_out), "--out", str(tmp_path / "insp")]) == 0
    printed = capsys.readouterr().out
    assert "checksums: all ok" in printed
    assert (tmp_path / "insp" / "crops.png").stat().st_size > 1000
    assert (tmp_path / "insp" / "depth_grasps.png").stat().st_size > 1000
    assert cli_main(["inspect", str(ref_out), "--out", str(tmp_path / "i2"), "--label", "analytic/nosuch"]) == 2
    assert "--label: 'analytic/nosuch' is not a label column of" in capsys.readouterr().err
    assert cli_main(["inspect", str(ref_out), "--out", str(tmp_path / "i2"), "--num-crops", "-5"]) == 2
    assert "--num-crops: expected an integer >= 1, got -5" in capsys.readouterr().err


def test_ray_backend_identical(reference, tmp_path):
    ray = pytest.importorskip("ray")
    ref_out, _ = reference
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        run_job(small_cfg(), tmp_path, workers=2, backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert _shard_bytes(tmp_path) == _shard_bytes(ref_out)


def assert_rows_match_objects(root) -> int:
    """Every image and cloud row carries the labels, width and pose of the object grasp at its ``grasp_index``.

    Returns:
        How many rows were checked.
    """
    ds = open_dataset(root)
    objects = {s.object_index: ds.read(s) for s in ds.shards("object")}
    checked = 0
    for kind in ("image", "cloud"):
        for rec in ds.shards(kind):
            rows = ds.read(rec)
            obj = objects[rec.object_index]
            gi = rows["grasp_index"].astype(np.int64)
            label_keys = sorted(k for k in rows if k.startswith("label/"))
            obj_keys = sorted("label/" + k[len("grasps/qualities/"):] for k in obj if k.startswith("grasps/qualities/"))
            assert label_keys == obj_keys, (rec.path, label_keys, obj_keys)
            for key in label_keys:
                want = obj["grasps/qualities/" + key[len("label/"):]][gi]
                assert np.array_equal(rows[key], want, equal_nan=True), (rec.path, key)
            width = rows["width"] if kind == "image" else rows["grasp_width"]
            assert np.array_equal(width, obj["grasps/widths"][gi].astype(np.float32)), rec.path
            if kind == "image":
                assert np.all(rows["object_index"] == rec.object_index), rec.path
            else:
                T = rows["T_cam_obj"][rows["grasp_view"]] @ obj["grasps/transforms"][gi]
                assert np.allclose(T, rows["grasp_pose"], atol=1e-5), rec.path
                assert np.all(rows["view_object_index"] == rec.object_index), rec.path
            checked += len(gi)
    return checked


def test_rows_carry_their_grasps_labels(reference):
    out, manifest = reference
    checked = assert_rows_match_objects(out)
    counts = manifest.stats["counts"]
    assert checked == counts["image_records"] + counts["cloud_grasps"] > 0


def _cloud_gap_to_clean_render(root) -> np.ndarray:
    """(P,) |z - clean z| of every stored cloud point of the object views, m: each view's object re-rendered
    noise-free from its stored pose and the point looked up at its own pixel."""
    ds = open_dataset(root)
    cfg = small_cfg()
    meshes = {s.object_index: ds.read(s) for s in ds.shards("object")}
    gaps = []
    for rec in ds.shards("cloud"):
        rows = ds.read(rec)
        for pts, T_cam_obj, T_world_cam in zip(rows["points"], rows["T_cam_obj"], rows["T_world_cam"]):
            mesh = trimesh.Trimesh(meshes[rec.object_index]["mesh/vertices"], meshes[rec.object_index]["mesh/faces"],
                                   process=False)
            mesh.apply_transform(T_world_cam @ T_cam_obj)
            camera = cfg.camera.camera(T_world_cam)
            clean, _ = render_depth([(mesh, OBJECT_ID_START)], camera)
            u = np.rint(camera.K[0, 0] * pts[:, 0] / pts[:, 2] + camera.K[0, 2]).astype(int)
            v = np.rint(camera.K[1, 1] * pts[:, 1] / pts[:, 2] + camera.K[1, 2]).astype(int)
            gaps.append(np.abs(pts[:, 2] - clean[v, u]))
    return np.concatenate(gaps)


def test_clean_depth_clouds_keep_the_noisy_images(tmp_path):
    """``cloud.clean_depth``: the clouds lie on the noise-free render, the image crops are those of the noisy depth
    (byte for byte the same as without the option: the noise draws are the same)."""
    noisy = small_cfg(noise="structured_light")
    clean = small_cfg(noise="structured_light", cloud={"num_points": 128, "clean_depth": True})
    assert dataset_hashes(noisy) != dataset_hashes(clean)
    a, b = tmp_path / "noisy", tmp_path / "clean"
    run_job(noisy, a, workers=1, progress=False)
    run_job(clean, b, workers=1, progress=False)
    bytes_a, bytes_b = _shard_bytes(a), _shard_bytes(b)
    images = [k for k in bytes_a if "image" in k]
    assert images and all(bytes_a[k] == bytes_b[k] for k in images)
    assert _cloud_gap_to_clean_render(b).max() < 1e-6  # every point on the clean render
    assert np.mean(_cloud_gap_to_clean_render(a) > 5e-4) > 0.2  # the sensor's noise: the test can tell
