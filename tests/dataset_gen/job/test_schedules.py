"""Dataset bytes never depend on scheduling: workers, backend, object order, world history, rebuild boundaries.

Every array of every file (objects, image, cloud, previews) is compared with a reference made by one worker in
a fresh world that never rebuilds, on concave objects that decompose into several convex pieces (issue 15).
"""

import json
from pathlib import Path

import numpy as np
import pytest

from dataset_gen.config import from_dict
from dataset_gen.job import pipeline as job_mod
from dataset_gen.job.executors import EXECUTORS
from dataset_gen.job.pipeline import DatasetConfig, run_job
from dataset_gen.job.storage import read_shard

pytestmark = pytest.mark.slow

SCHEDULE_CFG = {
    "name": "schedules",
    "seed": 3,
    "objects": {"name": "schedules", "sources": [{"kind": "random_urdfs", "ids": [2, 3]}], "max_stable_poses": 2},
    "sampling": {"num_grasps": 16},
    "aligned": {"per_pose": 6, "max_poses": 2},
    "analytic": {"robust": {"num_samples": 2}, "gfo": {"noise": {"num_samples": 4}}},
    "physics": {"num_trials": 1, "rebuild_every": 0},
    "camera": {"width": 96, "height": 72, "fx": 78.75, "fy": 78.75, "views_per_pose": 1},
    "max_poses": 2,
    "image": {"crop_size": 16, "out_size": 8, "planar_tol_deg": 25.0},
    "cloud": {"num_points": 32},
    "shard_size": 8,
}
REBUILD_EVERY = 3  # a world rebuild every 3 trials: boundaries fall inside every object, at offsets per schedule


def schedule_cfg(rebuild_every: int) -> DatasetConfig:
    data = json.loads(json.dumps(SCHEDULE_CFG))
    data["physics"]["rebuild_every"] = rebuild_every
    return from_dict(DatasetConfig, data)


def dataset_arrays(root: Path) -> dict[str, dict[str, np.ndarray]]:
    """Relative path -> every array of every ``.npz`` under ``root``."""
    return {p.relative_to(root).as_posix(): read_shard(p) for p in sorted(root.rglob("*.npz"))}


def assert_same_dataset(got_root: Path, ref: dict[str, dict[str, np.ndarray]], schedule: str) -> None:
    got = dataset_arrays(got_root)
    assert sorted(got) == sorted(ref), f"{schedule}: files differ: {sorted(set(got) ^ set(ref))}"
    diffs = []
    for path, arrays in ref.items():
        assert sorted(got[path]) == sorted(arrays), f"{schedule}: {path}: keys differ"
        for key, a in arrays.items():
            b = got[path][key]
            if a.dtype != b.dtype or a.shape != b.shape or not np.array_equal(a, b, equal_nan=a.dtype.kind == "f"):
                bad = np.flatnonzero(~np.isclose(a, b, rtol=0, atol=0, equal_nan=True)) if a.shape == b.shape else []
                diffs.append(f"{path}:{key} (rows {list(bad[:5])})")
    assert not diffs, f"{schedule}: {len(diffs)} arrays differ from the reference, e.g. {diffs[:6]}"


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One worker, a fresh world, never rebuilt: every trial after an object's first runs on a cached shape."""
    job_mod._WORLD.clear()
    out = tmp_path_factory.mktemp("sched_ref")
    run_job(schedule_cfg(0), out, workers=1, progress=False)
    return dataset_arrays(out)


def test_objects_are_concave_multi_piece():
    from dataset_gen.objects import enumerate_objects, load_object
    from dataset_gen.sim.decompose import convex_pieces

    cfg = schedule_cfg(0)
    for spec in enumerate_objects(cfg.objects):
        obj = load_object(spec, cfg.objects, cfg.gripper)
        assert len(convex_pieces(obj.mesh, cfg.physics.decomposition).pieces) > 1, spec.id


def test_rebuild_boundaries_inside_objects(reference, tmp_path):
    job_mod._WORLD.clear()
    run_job(schedule_cfg(REBUILD_EVERY), tmp_path, workers=1, progress=False)
    assert_same_dataset(tmp_path, reference, f"1 worker, rebuild_every={REBUILD_EVERY}")


def test_objects_in_another_order_in_a_used_world(reference, tmp_path, monkeypatch):
    def backwards(fn, calls, workers):
        for args in reversed(calls):
            yield fn(*args)

    monkeypatch.setitem(EXECUTORS, "backwards", backwards)
    job_mod._WORLD.clear()
    run_job(schedule_cfg(REBUILD_EVERY), tmp_path / "warm", workers=1, progress=False)  # the world runs both first
    run_job(schedule_cfg(REBUILD_EVERY), tmp_path / "out", workers=1, backend="backwards", progress=False)
    assert_same_dataset(tmp_path / "out", reference, "objects backwards in a world that already ran them")


@pytest.mark.parametrize("workers", [2, 3])
def test_local_pool(reference, tmp_path, workers):
    run_job(schedule_cfg(REBUILD_EVERY), tmp_path, workers=workers, progress=False)
    assert_same_dataset(tmp_path, reference, f"{workers} local workers")


def test_ray(reference, tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        run_job(schedule_cfg(REBUILD_EVERY), tmp_path, workers=2, backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert_same_dataset(tmp_path, reference, "Ray, 2 workers")
