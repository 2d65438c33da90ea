"""The machine record (environment.json) that datasets, training runs and reports carry."""

from __future__ import annotations

import json
import logging
import subprocess
import sys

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


def test_odd_records_are_replaced_and_a_folder_named_like_the_file_is_a_warning(tmp_path, caplog):
    path = tmp_path / ENVIRONMENT_FILE
    for text in ("[1]", '{"environments": 3}', '{"environments": [1, "x"]}', "[" * 100_000):
        path.write_text(text)
        assert record_environment(tmp_path) == path
        assert len(json.loads(path.read_text())["environments"]) == 1
    path.unlink()
    path.mkdir()
    with caplog.at_level(logging.WARNING, logger="dataset_gen.environment"):
        assert record_environment(tmp_path) is None
    assert "could not write" in caplog.text


def test_the_record_does_not_depend_on_what_the_process_imported():
    code = ("import json, sys\n{}\nfrom dataset_gen.environment import environment, _machine\n"
            "print(json.dumps(_machine(environment()), sort_keys=True))")
    bare, loaded = (subprocess.run([sys.executable, "-c", code.format(pre)], capture_output=True, text=True,
                                   check=True).stdout for pre in ("", "import torch, pybullet, trimesh, sklearn"))
    assert json.loads(bare) == json.loads(loaded)
