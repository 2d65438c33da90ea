"""Shards and manifest on disk: atomic writes, checksums, and readers for training.

Layout (see docs/interfaces.md)::

    OUT/manifest.json      config + hash, version, objects, shards (path, kind, object_index, count, sha256)
    OUT/config.yaml        the resolved config
    OUT/objects/*.npz      per-object grasps and labels in the object frame
    OUT/image/*.npz        GQ-CNN crops
    OUT/cloud/*.npz        partial clouds + 6-DoF grasps in the camera frame

Shards are uncompressed ``.npz`` (zip "stored"): :func:`read_shard` verifies the sha256 recorded in the
manifest, so a truncated or corrupted shard is reported with its path instead of producing garbage.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import json
import os
import zipfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "StorageError",
    "ShardRecord",
    "Manifest",
    "write_shard",
    "read_shard",
    "sha256_file",
    "atomic_write_bytes",
    "atomic_write_json",
    "open_dataset",
    "DatasetReader",
    "MANIFEST_NAME",
    "FORMAT",
]

MANIFEST_NAME = "manifest.json"
FORMAT = "graspq-dataset/1"


class StorageError(ValueError):
    """A dataset file is missing, corrupt, truncated or of the wrong format (the message names the path)."""


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def _write_file(path: Path, data: bytes) -> None:
    """Write, flush and fsync ``data`` to a new file (the one place the job's bytes reach the disk)."""
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder, fsync and rename.

    Either the whole new file is at ``path`` or the old one (if any) is untouched: a failed write (a full disk, a
    lost mount) removes its temporary file and raises.

    Raises:
        StorageError: The file could not be written (the message names the path and the OS error).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_file(tmp, data)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        hint = " (disk full)" if exc.errno in (errno.ENOSPC, errno.EDQUOT) else ""
        raise StorageError(f"cannot write {path}: {exc.strerror or exc}{hint}") from None


def atomic_write_json(path: str | Path, obj: Any) -> None:
    """Write JSON atomically (sorted keys, indented)."""
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def _canonical_npz_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    """Uncompressed npz with fixed zip timestamps, so equal arrays give byte-identical files."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for key in sorted(arrays):
            arr = np.asarray(arrays[key])
            if arr.dtype == object:
                raise StorageError(f"shard key {key!r}: object arrays are not allowed")
            member = io.BytesIO()
            arr = arr if arr.flags.c_contiguous else arr.copy(order="C")  # keeps 0-d arrays 0-d
            np.lib.format.write_array(member, arr, allow_pickle=False)
            info = zipfile.ZipInfo(key + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_STORED
            info.external_attr = 0o644 << 16
            zf.writestr(info, member.getvalue())
    return buf.getvalue()


def write_shard(path: str | Path, arrays: Mapping[str, np.ndarray]) -> str:
    """Write a shard atomically and return its sha256 (hex).

    Args:
        path: Destination ``.npz`` path.
        arrays: Name -> array (names may contain ``/``, e.g. ``label/analytic/epsilon``).
    """
    data = _canonical_npz_bytes(arrays)
    atomic_write_bytes(path, data)
    return hashlib.sha256(data).hexdigest()


def read_shard(path: str | Path, sha256: str | None = None, keys: list[str] | None = None) -> dict[str, np.ndarray]:
    """Load a shard into memory, verifying its checksum when given.

    Raises:
        StorageError: Missing file, checksum mismatch (truncated or corrupted), or not an npz.
    """
    path = Path(path)
    if not path.is_file():
        raise StorageError(f"{path}: shard file not found")
    data = path.read_bytes()
    if sha256 is not None and hashlib.sha256(data).hexdigest() != sha256:
        raise StorageError(f"{path}: checksum mismatch (file truncated or corrupted; expected sha256 {sha256[:12]}...)")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            names = npz.files if keys is None else keys
            missing = [k for k in names if k not in npz.files]
            if missing:
                raise StorageError(f"{path}: missing keys {missing}; present: {sorted(npz.files)}")
            return {k: npz[k] for k in names}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        if isinstance(exc, StorageError):
            raise
        raise StorageError(f"{path}: not a readable npz shard ({exc})") from None


@dataclass
class ShardRecord:
    """One shard in the manifest (path relative to the dataset root).

    Object shards name their object (``object_index``); scene shards (stage 3) have ``object_index`` -1, their
    ``scene`` index and the ``split`` of their objects.
    """

    path: str
    kind: str
    object_index: int
    count: int
    sha256: str
    split: str | None = None
    scene: int | None = None

    def to_json(self) -> dict:
        d = {"path": self.path, "kind": self.kind, "object_index": self.object_index, "count": self.count,
             "sha256": self.sha256}
        if self.scene is not None:
            d.update(split=self.split, scene=self.scene)
        return d


_SHARD_FIELDS = {"path": str, "kind": str, "object_index": int, "count": int, "sha256": str}
_SCENE_FIELDS = {"split": str, "scene": int}  # scene shards only
_OBJECT_FIELDS = {"index": int, "split": str}


def _check_manifest(d: dict, path: Path) -> None:
    """Raise StorageError naming the first field of a manifest that has the wrong type."""
    def bad(where: str, expected: str, value: Any) -> StorageError:
        return StorageError(f"{path}: malformed manifest: {where} must be {expected}, got {value!r:.60}")

    for key, tp, name in (("config", dict, "a mapping"), ("config_hash", str, "a string"),
                          ("version", str, "a string"), ("objects", list, "a list"), ("shards", list, "a list"),
                          ("stats", dict, "a mapping"), ("timing", dict, "a mapping")):
        if key not in d and key in ("stats", "timing"):
            continue
        if not isinstance(d.get(key), tp):
            raise bad(key, name, d.get(key))
    for where, items, fields in (("shards", d["shards"], _SHARD_FIELDS), ("objects", d["objects"], _OBJECT_FIELDS)):
        for i, item in enumerate(items):
            if not isinstance(item, dict):
                raise bad(f"{where}[{i}]", "a mapping", item)
            for key, tp in fields.items():
                value = item.get(key)
                if not isinstance(value, tp) or isinstance(value, bool):
                    raise bad(f"{where}[{i}].{key}", tp.__name__, value)
                if tp is str and key == "path" and (Path(value).is_absolute() or ".." in Path(value).parts):
                    raise bad(f"{where}[{i}].path", "a path inside the dataset", value)
            if where == "shards":
                for key, tp in _SCENE_FIELDS.items():
                    if key in item and (not isinstance(item[key], tp) or isinstance(item[key], bool)):
                        raise bad(f"{where}[{i}].{key}", tp.__name__, item[key])


@dataclass
class Manifest:
    """The dataset's only shared state: what was asked (config) and what is on disk (shards)."""

    config: dict
    config_hash: str
    version: str
    objects: list[dict] = field(default_factory=list)
    shards: list[ShardRecord] = field(default_factory=list)
    stats: dict = field(default_factory=dict)
    timing: dict = field(default_factory=dict)
    format: str = FORMAT

    def to_json(self) -> dict:
        return {
            "format": self.format, "version": self.version, "config_hash": self.config_hash, "config": self.config,
            "objects": self.objects, "shards": [s.to_json() for s in self.shards], "stats": self.stats,
            "timing": self.timing,
        }

    def save(self, root: str | Path) -> None:
        atomic_write_json(Path(root) / MANIFEST_NAME, self.to_json())

    @classmethod
    def load(cls, root: str | Path) -> Manifest:
        path = Path(root) / MANIFEST_NAME
        if not path.is_file():
            raise StorageError(f"{path}: no manifest (is {root} a graspq dataset? run python -m dataset_gen first)")
        try:
            d = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise StorageError(f"{path}: manifest is not valid JSON ({exc})") from None
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            got = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise StorageError(f"{path}: unknown dataset format {got!r}, expected {FORMAT!r}")
        _check_manifest(d, path)
        shards = [ShardRecord(**{k: s[k] for k in _SHARD_FIELDS}, **{k: s[k] for k in _SCENE_FIELDS if k in s})
                  for s in d["shards"]]
        return cls(config=d["config"], config_hash=d["config_hash"], version=d["version"], objects=d["objects"],
                   shards=shards, stats=d.get("stats", {}), timing=d.get("timing", {}))

    def split_of(self) -> dict[int, str]:
        """Object index -> split name."""
        return {int(o["index"]): o["split"] for o in self.objects}


class DatasetReader:
    """Read access to a dataset folder: manifest, shards by kind and split, per-object grasp files."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.manifest = Manifest.load(self.root)
        self._split = self.manifest.split_of()

    def shards(self, kind: str, split: str | None = None) -> list[ShardRecord]:
        """Shards of one kind ("image", "cloud", "object"), optionally only those of one split (an object shard
        has its object's split, a scene shard its objects')."""
        return [s for s in self.manifest.shards
                if s.kind == kind and (split is None or (s.split or self._split.get(s.object_index)) == split)]

    def read(self, shard: ShardRecord, keys: list[str] | None = None) -> dict[str, np.ndarray]:
        """Load one shard (checksum verified)."""
        return read_shard(self.root / shard.path, shard.sha256, keys)

    def iter_shards(self, kind: str, split: str | None = None) -> Iterator[tuple[ShardRecord, dict[str, np.ndarray]]]:
        for s in self.shards(kind, split):
            yield s, self.read(s)

    def count(self, kind: str, split: str | None = None) -> int:
        return sum(s.count for s in self.shards(kind, split))

    def label_keys(self, kind: str) -> list[str]:
        """``label/...`` keys present in the first shard of a kind."""
        shards = self.shards(kind)
        if not shards:
            return []
        with np.load(self.root / shards[0].path) as npz:
            return sorted(k for k in npz.files if k.startswith("label/"))

    def verify(self) -> list[str]:
        """Paths of shards whose checksum does not match (empty when all are intact)."""
        bad = []
        for s in self.manifest.shards:
            p = self.root / s.path
            if not p.is_file() or sha256_file(p) != s.sha256:
                bad.append(str(p))
        return bad


def open_dataset(root: str | Path) -> DatasetReader:
    """Open a dataset folder written by ``python -m dataset_gen``."""
    return DatasetReader(root)
