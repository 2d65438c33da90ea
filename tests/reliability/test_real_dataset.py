"""The real job's tiny dataset (the fixture models tests use) is complete and its rows match their objects."""

from dataset_gen.job.storage import open_dataset
from tests.dataset_gen.job.test_pipeline import assert_rows_match_objects
from tests.reliability.real_dataset import real_tiny_dataset  # noqa: F401 (session fixture)


def test_real_tiny_dataset_is_consistent(real_tiny_dataset):  # noqa: F811
    ds = open_dataset(real_tiny_dataset.root)
    assert ds.verify() == []
    counts = ds.manifest.stats["counts"]
    assert counts["objects_done"] == 6 and counts["physics_trials"] > 0
    assert {s: ds.count("image", s) > 0 for s in ("train", "val", "test")} == {"train": True, "val": True, "test": True}
    assert assert_rows_match_objects(real_tiny_dataset.root) == counts["image_records"] + counts["cloud_grasps"]
