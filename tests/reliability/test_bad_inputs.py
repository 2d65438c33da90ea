"""Hypothesis bad-input suite: config loader, shard and manifest readers, the planner API and predict.py.

Every generated input either works or raises the documented error type (``ConfigError``, ``StorageError``,
``PlanningError``; predict.py: exit 2 with one ``predict.py: error:`` line) with a one-line message, never
another exception, a hang, or a half-written output. Each test prints how many cases ran (``pytest -s``).
"""

from __future__ import annotations

import dataclasses
import io
import json
import tempfile
import typing
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from dataset_gen.config import ConfigError, apply_overrides, config_hash, from_dict, load_config, to_dict
from dataset_gen.job.pipeline import DatasetConfig
from dataset_gen.job.storage import Manifest, ShardRecord, StorageError, open_dataset, read_shard, write_shard
from tests.reliability.bad_input import COUNTS, SUITE_SETTINGS, expect_ok_or, report

JUNK = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=8,
)


def _plausible(tp, depth: int):
    """Values near what a field of type ``tp`` accepts, mixed with junk."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if dataclasses.is_dataclass(tp) and depth < 3:
        return config_data(tp, depth + 1) | JUNK
    if origin is typing.Literal:
        return st.sampled_from(args) | JUNK
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        return st.one_of([_plausible(a, depth) for a in args])
    if tp is bool:
        return st.booleans() | JUNK
    if tp is int:
        return st.integers(-3, 3000) | JUNK
    if tp is float:
        return (st.floats(-2, 2000) | st.just(float("nan"))) | JUNK
    if tp is str:
        return st.text(max_size=10) | JUNK
    if origin is tuple:
        return st.lists(st.floats(-1, 1) | st.integers(-3, 3000), max_size=4) | JUNK
    if tp is type(None):
        return st.none()
    return JUNK


def config_data(cls, depth: int = 0):
    """Mappings over ``cls``'s field names (any subset, nested configs recursively) plus, rarely, a stray key."""
    hints = typing.get_type_hints(cls)
    optional = {f.name: _plausible(hints[f.name], depth) for f in dataclasses.fields(cls) if f.init}
    base = st.fixed_dictionaries({}, optional=optional)
    stray = st.dictionaries(st.text(min_size=1, max_size=6), JUNK, max_size=1)
    return st.tuples(base, st.booleans(), stray).map(lambda t: {**t[0], **(t[2] if t[1] else {})})


# ------------------------------------------------------------------------------------------------ configs
@settings(SUITE_SETTINGS, max_examples=250)
@given(data=config_data(DatasetConfig))
def test_config_loader(data):
    result = expect_ok_or("config from_dict", ConfigError, lambda: from_dict(DatasetConfig, data, where="x.yaml"))
    if isinstance(result, DatasetConfig):  # accepted: it round-trips through its own dict
        assert config_hash(from_dict(DatasetConfig, to_dict(result))) == config_hash(result)
    else:
        assert str(result).startswith("x.yaml"), str(result)  # names the file


@settings(SUITE_SETTINGS, max_examples=100)
@given(text=st.text(max_size=200) | st.binary(max_size=200).map(lambda b: b.decode("latin-1")),
       overrides=st.lists(st.text(max_size=20), max_size=3))
def test_config_files_and_overrides(text, overrides):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cfg.yaml"
        path.write_text(text, encoding="utf-8", errors="surrogateescape")
        expect_ok_or("config file + overrides", ConfigError, lambda: load_config(DatasetConfig, path, overrides))
    expect_ok_or("config file + overrides", ConfigError, lambda: apply_overrides({"seed": 1}, overrides))


def test_config_report(capsys):
    with capsys.disabled():
        print("\n" + report("config from_dict") + "; " + report("config file + overrides"))


# ------------------------------------------------------------------------------------------------ shards
def _valid_shard_bytes() -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "s.npz"
        write_shard(p, {"crop": np.zeros((2, 4, 4), np.float32), "label/a/b": np.array([0.5, np.nan], np.float32),
                        "grasp_index": np.array([3, 1], np.int32)})
        return p.read_bytes()


VALID_SHARD = _valid_shard_bytes()
PWNED = Path(tempfile.gettempdir()) / "graspq_bad_input_pwned"


class _Pwn:
    def __reduce__(self):
        return (PWNED.write_text, ("unpickled",))


def _pickled_npz() -> bytes:
    buf = io.BytesIO()
    np.savez(buf, x=np.array([_Pwn()], dtype=object))
    return buf.getvalue()


def _mutate(data: bytes, kind: str, pos: int, value: int) -> bytes:
    pos %= max(len(data), 1)
    if kind == "truncate":
        return data[:pos]
    if kind == "flip":
        return data[:pos] + bytes([data[pos] ^ (value or 1)]) + data[pos + 1:]
    if kind == "insert":
        return data[:pos] + bytes([value]) + data[pos:]
    return data


SHARD_BYTES = (
    st.binary(max_size=600)
    | st.tuples(st.sampled_from(["truncate", "flip", "insert"]), st.integers(0, 10**6), st.integers(0, 255)).map(
        lambda t: _mutate(VALID_SHARD, *t))
    | st.just(_pickled_npz())
)


@settings(SUITE_SETTINGS, max_examples=250)
@given(data=SHARD_BYTES, with_sha=st.booleans(),
       keys=st.none() | st.lists(st.sampled_from(["crop", "label/a/b", "grasp_index", "nope"]), max_size=3))
def test_shard_reader(data, with_sha, keys):
    import hashlib

    PWNED.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "s.npz"
        p.write_bytes(data)
        sha = hashlib.sha256(data).hexdigest() if with_sha else None
        out = expect_ok_or("shard reader", StorageError, lambda: read_shard(p, sha, keys))
        if isinstance(out, dict):
            assert all(isinstance(v, np.ndarray) and v.dtype != object for v in out.values())
        wrong = expect_ok_or("shard reader", StorageError, lambda: read_shard(p, "0" * 64))
        assert isinstance(wrong, StorageError)  # a wrong checksum is always refused
    assert not PWNED.exists(), "a shard was unpickled"


def _valid_manifest() -> dict:
    m = Manifest(config={"seed": 0}, config_hash="h", version="0", objects=[
        {"index": 0, "id": "a", "split": "train", "status": "done"},
        {"index": 1, "id": "b", "split": "test", "status": "done"}],
        shards=[ShardRecord("image/obj_00000_000.npz", "image", 0, 2, "0" * 64),
                ShardRecord("objects/obj_00001.npz", "object", 1, 5, "1" * 64)],
        stats={"counts": {}}, timing={})
    return m.to_json()


def _set_path(d, path: list, value):
    """A copy of ``d`` with the item at ``path`` (dict keys / list positions, taken modulo) replaced or deleted."""
    d = json.loads(json.dumps(d))
    node = d
    for k in path[:-1]:
        if isinstance(node, dict) and node:
            node = node[sorted(node)[k % len(node)]]
        elif isinstance(node, list) and node:
            node = node[k % len(node)]
        else:
            return d
    if isinstance(node, dict) and node:
        key = sorted(node)[path[-1] % len(node)]
        if value == "<delete>":
            del node[key]
        else:
            node[key] = value
    elif isinstance(node, list) and node:
        node[path[-1] % len(node)] = value
    return d


@settings(SUITE_SETTINGS, max_examples=200)
@given(edits=st.lists(st.tuples(st.lists(st.integers(0, 20), min_size=1, max_size=4), JUNK | st.just("<delete>")),
                      max_size=3),
       raw=st.none() | st.text(max_size=40))
def test_manifest_and_reader(edits, raw):
    manifest = _valid_manifest()
    for path, value in edits:
        manifest = _set_path(manifest, path, value)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "manifest.json").write_text(raw if raw is not None else json.dumps(manifest))

        def use():
            ds = open_dataset(root)
            ds.manifest.split_of()
            for kind in ("image", "object", "cloud"):
                for split in (None, "train", "val", "test"):
                    ds.shards(kind, split)
                    ds.count(kind, split)
            ds.verify()
            return ds

        expect_ok_or("manifest + reader", StorageError, use)


def test_shard_report(capsys):
    with capsys.disabled():
        print("\n" + report("shard reader") + "; " + report("manifest + reader"))


# ------------------------------------------------------------------------------------------------ planner
def _scene(h: int, w: int, box: bool) -> np.ndarray:
    """A table 0.7 m away with (``box``) a block ~4 cm wide in front of it, seen with :func:`_scene_K`."""
    d = np.full((h, w), 0.7, np.float32)
    if box:
        d[h // 3: 2 * h // 3, 5 * w // 12: 7 * w // 12] = 0.64
    return d


def _scene_K(h: int, w: int) -> np.ndarray:
    return np.array([[2.5 * w, 0.0, (w - 1) / 2], [0.0, 2.5 * w, (h - 1) / 2], [0.0, 0.0, 1.0]])


@st.composite
def plannable(draw):
    """A scene the planner can work on (a valid depth, K and top_k), sometimes with a mask or a stated size."""
    h, w = draw(st.integers(24, 64)), draw(st.integers(24, 64))
    d = _scene(h, w, draw(st.booleans()))
    mask = draw(st.none() | st.just(d < 0.69) | st.just(np.zeros((h, w), bool)) | st.just(np.ones((h + 1, w), bool)))
    size = draw(st.none() | st.just((h, w)) | st.just((w, h)))
    return d, _scene_K(h, w), mask, draw(st.integers(1, 4)), size


DEPTHS = (
    st.tuples(st.integers(8, 40), st.integers(8, 40), st.booleans()).map(lambda t: _scene(*t))
    | hnp.arrays(st.sampled_from([np.float32, np.float64, np.uint16, np.int32, np.bool_]),
                 hnp.array_shapes(min_dims=1, max_dims=3, min_side=1, max_side=24),
                 elements=None)
    | st.tuples(st.integers(8, 32), st.integers(8, 32), st.sampled_from([np.nan, np.inf, -1.0, 0.0, 1e4])).map(
        lambda t: np.where(np.arange(t[0] * t[1]).reshape(t[0], t[1]) % 7 == 0, t[2], 0.7).astype(np.float32))
    | JUNK
)


def _intrinsics(f: float, cx: float, cy: float, skew: float, last: float) -> np.ndarray:
    return np.array([[f, skew, cx], [0.0, f, cy], [0.0, 0.0, last]])


KS = (
    st.tuples((st.floats(-50, 400) | st.just(float("nan"))), st.floats(-10, 60), st.floats(-10, 60),
              st.sampled_from([0.0, 0.0, 1.0]), st.sampled_from([1.0, 1.0, 0.0])).map(lambda t: _intrinsics(*t))
    | hnp.arrays(np.float64, hnp.array_shapes(max_dims=2, max_side=4), elements=st.floats(allow_nan=True))
    | JUNK
)


@settings(SUITE_SETTINGS, max_examples=120)
@given(case=plannable() | st.tuples(DEPTHS, KS, st.none() | DEPTHS, st.integers(-2, 6) | JUNK,
                                     st.none() | st.tuples(st.integers(-1, 40), st.integers(-1, 40))))
def test_planner_api(planner, case):
    from models.planning.types import PlanningError

    depth, K, mask, top_k, size = case

    out = expect_ok_or("planner API", PlanningError,
                       lambda: planner.plan(depth, K, mask, top_k, rng=np.random.default_rng(0), image_size=size))
    if not isinstance(out, Exception):
        assert 1 <= len(out) <= int(top_k)
        assert np.all(np.isnan(out.quality))  # the random baseline scores nothing (documented)
        assert np.all(np.isfinite(out.pose)) and np.allclose(out.pose[:, 3], [0, 0, 0, 1])


@pytest.fixture(scope="module")
def planner():
    from models.planning.planner import GraspPlanner

    return GraspPlanner.random()


# ------------------------------------------------------------------------------------------------ predict.py
@pytest.fixture(scope="module")
def gqcnn_checkpoint(tmp_path_factory):
    from dataset_gen.config import from_dict as fd
    from models.gqcnn.net import GQCNN, GQCNNConfig
    from tests.models.synth_image import write_gqcnn_checkpoint

    model = GQCNN(fd(GQCNNConfig, {"conv_channels": [4, 4, 4, 4], "image_fc": 8, "pose_fc": 4, "merge_fc": 8}))
    return write_gqcnn_checkpoint(model, tmp_path_factory.mktemp("ckpt") / "gqcnn.ckpt")


def _write_depth(d, kind: str, tmp: Path) -> str:
    if kind == "missing":
        return str(tmp / "missing.npy")
    if kind == "bytes":
        (tmp / "d.npy").write_bytes(b"\x93NUMPY junk")
        return str(tmp / "d.npy")
    if kind == "png":
        import cv2

        arr = np.asarray(d) if isinstance(d, np.ndarray) else np.zeros((4, 4))
        if (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] in (1, 3, 4))) and arr.size and arr.dtype != np.bool_:
            cv2.imwrite(str(tmp / "d.png"), np.nan_to_num(arr).clip(0, 65535).astype(np.uint16))
        else:
            (tmp / "d.png").write_bytes(b"not a png")
        return str(tmp / "d.png")
    if isinstance(d, np.ndarray):
        np.save(tmp / "d.npy", d, allow_pickle=False)
    else:
        (tmp / "d.npy").write_text(json.dumps(d))
    return str(tmp / "d.npy")


INTRINSICS = (
    st.tuples((st.floats(-10, 400) | st.just(float("nan"))), st.floats(-5, 40), st.floats(-5, 40)).map(
        lambda t: f"{t[0]},{t[0]},{t[1]},{t[2]}")
    | st.text(max_size=16).filter(lambda s: not s.startswith("-"))
    | st.builds(lambda d: ("json", d), JUNK | st.fixed_dictionaries(
        {"fx": st.floats(1, 400), "fy": st.floats(1, 400), "cx": st.floats(0, 30), "cy": st.floats(0, 30)},
        optional={"width": st.integers(-1, 40) | JUNK, "height": st.integers(-1, 40) | JUNK}))
)


PREDICT_FIELDS = {
    "depth": DEPTHS, "kind": st.sampled_from(["npy", "png", "bytes", "missing"]), "intr": INTRINSICS,
    "top_k": st.sampled_from(["0", "-1", "x", "2.5", ""]), "ckpt": st.sampled_from(["junk", "missing"]),
    "mask": DEPTHS,
}


@st.composite
def predict_case(draw):
    """A working command line (a scene, its intrinsics, the good checkpoint) with 0, 1 or all fields drawn at random."""
    h, w = draw(st.integers(24, 48)), draw(st.integers(24, 48))
    case = {"depth": _scene(h, w, True), "kind": "npy", "intr": "scene", "top_k": draw(st.sampled_from(["1", "3"])),
            "ckpt": "good", "mask": None}
    bad = draw(st.sampled_from([None, "all", *PREDICT_FIELDS]))
    for name in PREDICT_FIELDS if bad == "all" else [bad] if bad else []:
        case[name] = draw(PREDICT_FIELDS[name])
    return case


@settings(SUITE_SETTINGS, max_examples=100)
@given(case=predict_case())
def test_predict_cli(gqcnn_checkpoint, capsys, case):
    import predict

    depth, kind, intr, top_k, ckpt, mask = (case[k] for k in ("depth", "kind", "intr", "top_k", "ckpt", "mask"))

    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        if intr == "scene":
            K = _scene_K(*(depth.shape[:2] if isinstance(depth, np.ndarray) and depth.ndim >= 2 else (24, 24)))
            intr = f"{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}"
        if isinstance(intr, tuple):
            (tmp / "K.json").write_text(json.dumps(intr[1]))
            intr = str(tmp / "K.json")
        ck = {"good": str(gqcnn_checkpoint), "junk": str(tmp / "junk.ckpt"), "missing": str(tmp / "none.ckpt")}[ckpt]
        (tmp / "junk.ckpt").write_bytes(b"PK\x03\x04 not a checkpoint")
        (tmp / "out").mkdir()
        argv = ["--depth", _write_depth(depth, kind, tmp), "--intrinsics", intr, "--checkpoint", ck,
                "--top-k", top_k, "--json", str(tmp / "out" / "g.json"), "--overlay", str(tmp / "out" / "o.png")]
        if mask is not None:
            np.save(tmp / "m.npy", np.asarray(mask) if isinstance(mask, np.ndarray) else np.zeros(3))
            argv += ["--mask", str(tmp / "m.npy")]
        capsys.readouterr()
        code = expect_ok_or("predict.py", (), lambda: predict.main(argv), seconds=60)
        err = capsys.readouterr().err.strip().splitlines()
        assert code in (0, 2), f"exit {code}: {err}"
        if code == 2:  # counted as refused, not ok
            COUNTS["predict.py"]["ok"] -= 1
            COUNTS["predict.py"]["refused"] += 1
        if code == 2:
            assert len(err) == 1 and err[0].startswith("predict.py: error: "), err
            assert not (tmp / "out" / "g.json").exists() and not (tmp / "out" / "o.png").exists(), "half-written"
        else:
            assert isinstance(json.loads((tmp / "out" / "g.json").read_text())["grasps"], list)


def test_planner_report(capsys):
    with capsys.disabled():
        print("\n" + report("planner API") + "; " + report("predict.py"))
