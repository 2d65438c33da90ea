"""Faults during the dataset job: a worker killed with SIGKILL, a full disk, a corrupt decomposition cache.

Each fault is reported as one clear error, nothing already written is lost (every shard the manifest records
keeps its checksum), and ``--resume`` ends with bytes identical to an uninterrupted run (issue 15).
"""

import errno
import json
import os
import signal
import sys
from pathlib import Path

import pytest

from dataset_gen.__main__ import main as cli_main
from dataset_gen.config import from_dict
from dataset_gen.job import pipeline as job_mod
from dataset_gen.job import storage
from dataset_gen.job.pipeline import DatasetConfig, JobError, run_job
from dataset_gen.job.render_stage import render_object
from dataset_gen.job.storage import StorageError, sha256_file
from tests.dataset_gen.job.test_pipeline import SMALL, _shard_bytes, small_cfg

pytestmark = pytest.mark.slow

KILLED = 1  # the object whose worker is killed
_REAL_WRITE_FILE = storage._write_file


def _kill_once(root: str, index: int) -> None:
    """SIGKILL this process the first time object ``KILLED`` runs for dataset ``root`` (marker next to it)."""
    marker = Path(root).parent / f"killed_{Path(root).name}"
    if index == KILLED and not marker.exists():
        marker.write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)


def killing_label(cfg, index, spec, root):
    _kill_once(root, index)
    return job_mod.label_object(cfg, index, spec, root)


def killing_render(cfg, index, object_id, object_sha, root):
    _kill_once(root, index)
    return render_object(cfg, index, object_id, object_sha, root)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("faults_ref")
    run_job(small_cfg(), out, workers=1, progress=False)
    return _shard_bytes(out)


def _recorded_shards_intact(out: Path) -> int:
    """Every shard in the manifest exists with its recorded sha256; returns how many there are."""
    job = json.loads((out / "manifest.json").read_text())["stats"]["job"]
    records = [r["shard"] for r in job["labelled"]] + [s for r in job["rendered"] for s in r["shards"]]
    for rec in records:
        assert sha256_file(out / rec["path"]) == rec["sha256"], rec["path"]
    return len(records)


def _no_temporaries(out: Path) -> None:
    assert not list(out.rglob("*.tmp")), list(out.rglob("*.tmp"))


@pytest.mark.parametrize("stage", ["label", "render"])
def test_worker_killed_local_pool(reference, tmp_path, monkeypatch, stage):
    out = tmp_path / "out"
    killer = killing_label if stage == "label" else killing_render
    monkeypatch.setattr(job_mod, f"{stage}_object", killer)
    # the pool names the dead pid when it still holds it; on a loaded machine its manager thread may have
    # reaped the workers first, and the message says the exit status is unknown
    died = r"worker process died \((pid \d+ killed by SIGKILL|exit status unknown).*--resume"
    with pytest.raises(JobError, match=died):
        run_job(small_cfg(), out, workers=2, progress=False)
    assert (tmp_path / "killed_out").exists()
    _recorded_shards_intact(out)
    run_job(small_cfg(), out, workers=2, resume=True, progress=False)
    assert _shard_bytes(out) == reference
    _no_temporaries(out)


def test_worker_killed_ray(reference, tmp_path, monkeypatch):
    ray = pytest.importorskip("ray")
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the Ray workers need not import the tests
    out = tmp_path / "out"
    monkeypatch.setattr(job_mod, "render_object", killing_render)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        with pytest.raises(JobError, match=r"Ray worker died .*--resume"):
            run_job(small_cfg(), out, workers=2, backend="ray", progress=False)
        assert (tmp_path / "killed_out").exists()
        _recorded_shards_intact(out)
        run_job(small_cfg(), out, workers=2, backend="ray", resume=True, progress=False)
    finally:
        ray.shutdown()
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert _shard_bytes(out) == reference


def _fill_disk_after(monkeypatch, n_ok: int) -> list[Path]:
    """Let ``n_ok`` files through, then every write stops half way with ENOSPC (like a full disk)."""
    real = storage._write_file
    calls: list[Path] = []

    def write(path, data):
        calls.append(path)
        if len(calls) <= n_ok:
            return real(path, data)
        with open(path, "wb") as fh:
            fh.write(data[: len(data) // 2])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(storage, "_write_file", write)
    return calls


@pytest.mark.parametrize("n_ok", [4, 9])  # full during stage 1 (label), during stage 2 (render)
def test_disk_full(reference, tmp_path, monkeypatch, capsys, n_ok):
    out = tmp_path / "out"
    cfg_file = tmp_path / "small.yaml"
    cfg_file.write_text(json.dumps(SMALL))  # JSON is YAML
    _fill_disk_after(monkeypatch, n_ok)
    assert cli_main(["--config", str(cfg_file), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device (disk full)" in err[0] and str(out) in err[0], err
    assert _recorded_shards_intact(out) > 0
    _no_temporaries(out)
    monkeypatch.setattr(storage, "_write_file", _REAL_WRITE_FILE)  # space freed
    assert cli_main(["--config", str(cfg_file), "--out", str(out), "--no-progress", "--resume"]) == 0
    assert _shard_bytes(out) == reference


def test_disk_full_storage_layer(tmp_path, monkeypatch):
    target = tmp_path / "a.npz"
    storage.write_shard(target, {"x": [1, 2, 3]})
    before = target.read_bytes()
    _fill_disk_after(monkeypatch, 0)
    with pytest.raises(StorageError, match=r"cannot write .*a\.npz: No space left on device \(disk full\)"):
        storage.write_shard(target, {"x": [4, 5, 6]})
    assert target.read_bytes() == before  # the old file is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz"]


def _cache_cfg(cache: Path) -> DatasetConfig:
    data = json.loads(json.dumps(SMALL))
    data["physics"]["decomposition"]["cache_dir"] = str(cache)
    return from_dict(DatasetConfig, data)


@pytest.fixture(scope="module")
def populated_cache(tmp_path_factory):
    """A decomposition cache filled by one run of the small set (its concave objects)."""
    from dataset_gen.sim import decompose

    root = tmp_path_factory.mktemp("cache")
    job_mod._WORLD.clear()
    decompose.clear_memory_cache()
    run_job(_cache_cfg(root / "vhacd"), root / "first", workers=1, progress=False)
    assert sorted((root / "vhacd").glob("*.obj")), "the small set has concave objects: their pieces are cached"
    return root / "vhacd"


@pytest.mark.parametrize("damage", ["truncated", "garbage", "moved_vertex"])
def test_corrupt_decomposition_cache(reference, populated_cache, tmp_path, caplog, damage):
    import shutil

    from dataset_gen.sim import decompose

    cache = tmp_path / "vhacd"
    shutil.copytree(populated_cache, cache)
    for f in sorted(cache.glob("*.obj")):
        text = f.read_text()
        if damage == "truncated":
            f.write_text(text[: len(text) // 2])
        elif damage == "garbage":
            f.write_bytes(b"\x00\xff not an obj file")
        else:  # still parses: one vertex moved by 5 mm
            lines = text.splitlines()
            k = next(i for i, line in enumerate(lines) if line.startswith("v "))
            x, y, z = (float(t) for t in lines[k].split()[1:4])
            lines[k] = f"v {x + 0.005:.9g} {y:.9g} {z:.9g}"
            f.write_text("\n".join(lines) + "\n")
    job_mod._WORLD.clear()
    decompose.clear_memory_cache()
    try:
        with caplog.at_level("WARNING", logger="dataset_gen.sim.decompose"):
            run_job(_cache_cfg(cache), tmp_path / "out", workers=1, progress=False)
    finally:
        job_mod._WORLD.clear()
        decompose.clear_memory_cache()
    assert _shard_bytes(tmp_path / "out") == reference
    assert any("corrupt" in r.getMessage() and str(cache) in r.getMessage() for r in caplog.records), caplog.text


def test_death_report_names_the_worker_that_died_not_the_ones_the_pool_stopped():
    from dataset_gen.job.executors import death_report

    report = death_report([(11, -9), (12, -15)])
    assert report == ("pid 11 killed by SIGKILL (killed, e.g. kill -9 or the out-of-memory killer); "
                      "the pool then stopped 1 other worker(s)")
    # the pool reaped the killed worker before we looked: only its SIGTERMed siblings are left
    assert death_report([(12, -15), (13, None)]) == "exit status unknown; the pool then stopped 1 other worker(s)"
    assert death_report([]) == "exit status unknown"
    assert death_report([(14, 3), (15, 0)]) == "pid 14 exit code 3"
