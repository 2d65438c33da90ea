"""The machine record (environment.json) that datasets, training runs and reports carry."""

from __future__ import annotations

import json
import logging

from dataset_gen.environment import ENVIRONMENT_FILE, environment, record_environment


def test_the_record_names_the_cpu_the_kernels_and_the_versions():
    env = environment()
    assert env["python"].count(".") == 2 and env["cpu_count"] >= 1
    assert env["versions"]["numpy"] and env["versions"]["pybullet"] and env["versions"]["graspq"]
    assert isinstance(env["cpu_flags"], list) and all(isinstance(f, str) for f in env["cpu_flags"])
    assert env["blas"] and all(set(b) == {"internal_api", "version", "architecture"} for b in env["blas"])
    assert env == environment()  # stable within a process
    json.dumps(env, allow_nan=False)


def test_one_entry_per_machine(tmp_path, caplog):
    path = record_environment(tmp_path)
    assert path == tmp_path / ENVIRONMENT_FILE
    first = json.loads(path.read_text())
    assert record_environment(tmp_path) == path and json.loads(path.read_text()) == first  # same machine: no entry
    other = dict(first["environments"][0], cpu="another CPU", cpu_flags=["avx512f"])
    path.write_text(json.dumps({"environments": [other]}))
    with caplog.at_level(logging.WARNING, logger="dataset_gen.environment"):
        record_environment(tmp_path)  # resumed elsewhere: both listed, and said
    entries = json.loads(path.read_text())["environments"]
    assert [e["cpu"] for e in entries] == ["another CPU", first["environments"][0]["cpu"]]
    assert "results from 2 machines or software versions" in caplog.text
    path.write_text("{broken")
    record_environment(tmp_path)  # an unreadable record is replaced
    assert json.loads(path.read_text()) == first


def test_an_unwritable_folder_is_a_warning_not_an_error(tmp_path, caplog):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with caplog.at_level(logging.WARNING, logger="dataset_gen.environment"):
        assert record_environment(blocker) is None  # a file, not a folder
    assert "could not write" in caplog.text
