import numpy as np
import pytest

from dataset_gen.job.storage import Manifest, ShardRecord, StorageError, open_dataset, read_shard, write_shard


def test_round_trip_and_determinism(tmp_path):
    arrays = {"crop": np.arange(12, dtype=np.float32).reshape(3, 2, 2), "label/analytic/epsilon": np.ones(3)}
    h1 = write_shard(tmp_path / "a.npz", arrays)
    h2 = write_shard(tmp_path / "b.npz", dict(reversed(list(arrays.items()))))
    assert h1 == h2  # byte-identical regardless of insertion order or time
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    back = read_shard(tmp_path / "a.npz", h1)
    assert set(back) == set(arrays)
    assert np.array_equal(back["crop"], arrays["crop"]) and back["crop"].dtype == np.float32
    assert not list(tmp_path.glob(".*tmp"))  # no temporary files left behind


def test_corrupt_and_truncated_shards_named(tmp_path):
    p = tmp_path / "s.npz"
    h = write_shard(p, {"x": np.zeros(1000)})
    p.write_bytes(p.read_bytes()[:-100])
    with pytest.raises(StorageError, match=r"s\.npz: checksum mismatch"):
        read_shard(p, h)
    with pytest.raises(StorageError, match=r"s\.npz: not a readable npz"):
        read_shard(p)
    with pytest.raises(StorageError, match="not found"):
        read_shard(tmp_path / "nope.npz")


def test_manifest_and_reader(tmp_path):
    h = write_shard(tmp_path / "image" / "obj_00000_000.npz", {"crop": np.zeros((2, 4, 4)), "label/a/b": np.ones(2)})
    m = Manifest(config={"seed": 1}, config_hash="abc", version="0.1.0",
                 objects=[{"index": 0, "id": "x", "split": "train"}],
                 shards=[ShardRecord("image/obj_00000_000.npz", "image", 0, 2, h)])
    m.save(tmp_path)
    ds = open_dataset(tmp_path)
    assert ds.count("image", "train") == 2 and ds.count("image", "test") == 0
    assert ds.label_keys("image") == ["label/a/b"]
    assert ds.verify() == []
    with pytest.raises(StorageError, match="no manifest"):
        open_dataset(tmp_path / "image")
