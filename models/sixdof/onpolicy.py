"""On-policy grasps for the evaluator: the planner's own candidates on a dataset's views, labelled by physics.

``python -m models.sixdof.onpolicy --config configs/dataset/onpolicy_pretrained.yaml [key=value ...]``

A cloud dataset's stored grasps come from the mesh-antipodal sampler; the planner ranks the VAE's decodes, which
look different (other widths, approach angles, offsets). An evaluator trained on the stored grasps alone ranks the
planner's candidates worse than it ranks the stored ones. This job collects what the planner actually proposes on
the dataset's views and labels it with the dataset's own physics protocol, so the evaluator can be fine-tuned on it
(``data.extra_grasps`` of the evaluator config, :func:`load_extra_grasps`).

For each object cloud shard of ``splits`` and each ``view_stride``-th view in it: plan on the view's cloud with the
view's table plane (:meth:`GraspSampler6DoF.plan`: decode ``plan.num_decode`` latents, drop the colliding ones,
refine the best), keep the ``num_top`` best-scored clear grasps (what the planner would execute) and ``num_random``
others drawn uniformly among the remaining clear ones, and run the physics protocol of the dataset's
``config.yaml`` on them with the object in the view's stable pose (``dataset_gen.sim.labels.physics_labels``).

Output folder ``out``:

* ``config.yaml``: this job's config;
* ``cloud/<name>.npz``, one per source cloud shard of the same name: ``grasp_view`` (N,) int32, the view's row
  in the source shard; ``grasp_pose`` (N, 4, 4) float32 ``T_cam_grasp`` (the source view's camera frame, m);
  ``grasp_width`` (N,) float32 m; ``grasp_score`` (N,) float32 the evaluator's score when mined; ``grasp_rank``
  (N,) int32 position in the plan (0: the grasp the planner would execute); ``grasp_refined`` (N,) bool;
  ``label/physics/*`` (N,) float32, the dataset's physics label keys;
* ``index.json``: the config hash, the two checkpoints' sha256, and per source shard path the on-policy shard's
  path, sha256 and count, and the source shard's sha256 (a reader refuses grasps mined from another version of
  the shard).

Deterministic: each source shard draws from ``default_rng([seed, object_index, shard number])``, so the bytes do
not depend on ``workers`` or on the order shards finish. Resumable: ``index.json`` is rewritten after every shard;
a rerun into the same folder with the same config and checkpoint files skips the shards it lists (another config or
other checkpoint bytes are refused).
"""

from __future__ import annotations

import json
import logging
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from dataset_gen.config import config_hash, from_dict, load_yaml, save_config, to_dict, without_fields
from dataset_gen.job.executors import EXECUTORS
from dataset_gen.job.storage import (
    DatasetReader,
    ShardRecord,
    atomic_write_json,
    open_dataset,
    read_shard,
    sha256_file,
    write_shard,
)
from dataset_gen.objects import object_from_arrays
from dataset_gen.sim.decompose import DECOMPOSITION_FORMAT, DecompositionError, as_recorded, resumed_format
from dataset_gen.sim.labels import physics_labels
from dataset_gen.sim.physics import PhysicsConfig, PhysicsWorld
from models.common import set_threads
from models.config import DataRef
from models.registry import make_task_parser, run_task_cli
from models.sixdof.collision import CollisionCheckConfig
from models.sixdof.refine import RefineConfig
from models.sixdof.sampler import GraspSampler6DoF, PlanConfig, Scene

log = logging.getLogger(__name__)

__all__ = ["Config", "OnPolicyError", "mine", "load_extra_grasps", "approach_collided", "INDEX", "FORMAT",
           "make_parser", "main"]

INDEX = "index.json"
FORMAT = "graspq-onpolicy-1"


class OnPolicyError(ValueError):
    """The job or a reader of its output cannot go on (names the folder, file or field)."""


@dataclass(frozen=True)
class Config:
    """Whole config of an on-policy mining job.

    Attributes:
        kind: Always "onpolicy".
        out: Output folder.
        seed: Seed of every draw.
        data: The cloud dataset whose views are planned on (its ``config.yaml`` gives the physics protocol).
        splits: Object splits of its manifest to mine.
        max_objects: At most this many objects per split (0: all), the lowest indices first.
        vae_checkpoint: ``kind: vae`` checkpoint that proposes.
        evaluator_checkpoint: ``kind: evaluator`` checkpoint that ranks the proposals.
        view_stride: Every ``view_stride``-th view of each shard is planned on (1: all).
        num_top: Best-scored clear grasps of each plan that are checked (the planner executes the first).
        num_random: Other clear grasps of each plan checked, drawn uniformly (the rest of the candidate pool).
        plan: The planner's order (its collision test sees the view's cloud and table plane).
        refine: Refinement of the plan's best clear grasps.
        physics: Changes to the dataset's physics protocol for the mined grasps (``PhysicsConfig`` keys, nested
            sections merged key by key), e.g. ``{mode: table}`` to label them as the closed-loop benchmarks execute
            (the object resting in the view's stable pose on the table). Empty: the dataset's own protocol.
        workers: Processes (one pybullet world and one sampler each).
        threads: torch threads per process.
    """

    kind: Literal["onpolicy"] = "onpolicy"
    out: str = "data/onpolicy"
    seed: int = 0
    data: DataRef = field(default_factory=lambda: DataRef(root="data/default"))
    splits: tuple[str, ...] = ("train", "val")
    max_objects: int = 0
    vae_checkpoint: str = "runs/vae/checkpoints/best.ckpt"
    evaluator_checkpoint: str = "runs/evaluator/checkpoints/best.ckpt"
    view_stride: int = 2
    num_top: int = 4
    num_random: int = 12
    plan: PlanConfig = field(default_factory=PlanConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    physics: dict[str, Any] = field(default_factory=dict)
    workers: int = 1
    threads: int = 1

    def __post_init__(self) -> None:
        if self.view_stride < 1 or self.num_top < 0 or self.num_random < 0 or self.num_top + self.num_random < 1:
            raise ValueError(f"onpolicy: view_stride >= 1 and num_top + num_random >= 1 expected, got {self}")
        if self.workers < 1 or self.threads < 1 or self.max_objects < 0:
            raise ValueError(f"onpolicy: workers >= 1, threads >= 1, max_objects >= 0 expected, got {self}")


# --- choosing what to check (pure) -------------------------------------------------------------


def choose_checked(num_clear: int, num_top: int, num_random: int, rng: np.random.Generator) -> np.ndarray:
    """Positions (sorted) in a best-first plan of ``num_clear`` grasps to physics-check: the first ``num_top``
    and ``num_random`` drawn without replacement from the rest (all of them when fewer)."""
    top = np.arange(min(num_top, num_clear))
    rest = np.arange(len(top), num_clear)
    extra = np.sort(rng.choice(rest, size=min(num_random, len(rest)), replace=False)) if len(rest) else rest
    return np.concatenate([top, extra]).astype(np.int64)


def shard_seed(seed: int, shard: ShardRecord) -> list[int]:
    """The entropy of one source shard's draws: ``[seed, object_index, shard number]`` (``obj_XXXXX_NNN.npz``)."""
    stem = Path(shard.path).stem
    try:
        number = int(stem.rsplit("_", 1)[-1])
    except ValueError:
        number = 0
    return [int(seed), int(shard.object_index), number]


# --- one shard (work unit) ---------------------------------------------------------------------

_CACHE: dict[str, Any] = {}


def _worker_parts(cfg: Config, physics: Any) -> tuple[Any, Any]:
    """One sampler and one pybullet world (for the evaluator's gripper) per process, reused across shards."""
    key = config_hash(to_dict(cfg)) + config_hash(physics)
    if _CACHE.get("key") != key:
        set_threads(cfg.threads)
        _CACHE.clear()
        sampler = GraspSampler6DoF.from_checkpoints(cfg.vae_checkpoint, cfg.evaluator_checkpoint, refine=cfg.refine)
        _CACHE.update(key=key, sampler=sampler, world=PhysicsWorld(physics, sampler.evaluator.cfg.gripper))
    return _CACHE["sampler"], _CACHE["world"]


def mine_shard(cfg: Config, root: str, shard: dict, object_shard: dict, physics_raw: dict) -> dict:
    """Plan on, and physics-check, one source cloud shard's views; write its on-policy shard.

    Returns:
        JSON-able record: ``path`` (the source shard's, also the mined shard's), ``sha256``, ``count``,
        ``source_sha256``, ``object_index``, ``seconds``.
    """
    t0 = time.perf_counter()
    rec, orec = ShardRecord(**shard), ShardRecord(**object_shard)
    reader = DatasetReader(root)
    physics = from_dict(PhysicsConfig, physics_raw, where=f"{root}/config.yaml physics")
    obj = object_from_arrays(reader.read(orec), f"object {rec.object_index}")
    sampler, world = _worker_parts(cfg, physics)
    gripper = sampler.evaluator.cfg.gripper
    data = reader.read(rec)
    rng = np.random.default_rng(shard_seed(cfg.seed, rec))
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("view", "T", "width", "score", "rank", "refined", "pose")}
    for row in range(0, len(data["points"]), cfg.view_stride):
        pts = data["points"][row].astype(np.float64)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        plan_seed = int(rng.integers(2**31 - 1))
        if len(pts) < sampler.min_points:
            continue
        pose = min(int(data["view_pose_index"][row]) if "view_pose_index" in data else 0, len(obj.stable_poses) - 1)
        T_cam_obj = data["T_cam_obj"][row].astype(np.float64)
        scene = Scene.on_table(pts, T_cam_obj, obj.stable_poses[pose])
        res = sampler.plan(pts, cfg.plan, plan_seed, scene=scene, gripper=gripper)
        pick = choose_checked(len(res.T_cam_grasp), cfg.num_top, cfg.num_random, rng)
        out["view"].append(np.full(len(pick), row, np.int32))
        out["T"].append(res.T_cam_grasp[pick])
        out["width"].append(res.width[pick])
        out["score"].append(res.score[pick])
        out["rank"].append(pick.astype(np.int32))
        out["refined"].append(res.refined[pick])
        out["pose"].append(np.full(len(pick), pose, np.int64))
    cat = {k: np.concatenate(v) if v else np.zeros((0, 4, 4) if k == "T" else 0) for k, v in out.items()}
    T_cam = cat["T"].reshape(-1, 4, 4)
    T_obj = np.linalg.inv(data["T_cam_obj"][cat["view"].astype(np.int64)].astype(np.float64)) @ T_cam
    width = np.clip(cat["width"], gripper.min_opening, gripper.max_opening)
    arrays: dict[str, np.ndarray] = {
        "grasp_view": cat["view"].astype(np.int32), "grasp_pose": T_cam.astype(np.float32),
        "grasp_width": cat["width"].astype(np.float32), "grasp_score": cat["score"].astype(np.float32),
        "grasp_rank": cat["rank"].astype(np.int32), "grasp_refined": cat["refined"].astype(bool)}
    if len(T_cam):
        poses = np.asarray(obj.stable_poses)[cat["pose"].astype(np.int64)]
        phys = physics_labels(obj, T_obj, width, gripper, physics, rng, world, T_table_obj=poses)
        arrays.update({f"label/{k}": np.asarray(v, np.float32) for k, v in phys.items()})
    sha = write_shard(Path(cfg.out) / rec.path, arrays)  # the same relative path as its source shard
    return {"path": rec.path, "sha256": sha, "count": len(T_cam), "source_sha256": rec.sha256,
            "object_index": rec.object_index, "seconds": time.perf_counter() - t0}


# --- the job -----------------------------------------------------------------------------------


def _physics_of(root: Path) -> dict:
    path = root / "config.yaml"
    if not path.is_file():
        raise OnPolicyError(f"{root}: no config.yaml (the dataset's physics protocol labels the mined grasps)")
    raw = load_yaml(path).get("physics")
    if not isinstance(raw, dict):
        raise OnPolicyError(f"{path}: expected a 'physics' section (the protocol that labelled the dataset)")
    if isinstance(raw.get("decomposition"), dict):  # labelled before the shape-fidelity test: its legacy shapes

        raw = {**raw, "decomposition": as_recorded(raw["decomposition"])}
    return raw


def _merged(base: dict, changes: dict) -> dict:
    """``base`` with ``changes`` applied, nested mappings merged key by key."""
    out = dict(base)
    for k, v in changes.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def mining_physics(root: Path, changes: dict) -> dict:
    """The protocol that labels the mined grasps: the dataset's, with ``changes`` (checked as a PhysicsConfig)."""
    raw = _merged(_physics_of(root), changes)
    from_dict(PhysicsConfig, raw, where=f"{root}/config.yaml physics + physics")
    return raw


def _units(reader: DatasetReader, cfg: Config) -> list[tuple[ShardRecord, ShardRecord]]:
    split_of = reader.manifest.split_of()
    objects = {s.object_index: s for s in reader.shards("object")}
    units = []
    for split in cfg.splits:
        chosen = sorted(i for i, s in split_of.items() if s == split)
        if not chosen:
            raise OnPolicyError(f"{reader.root}: no object in split {split!r} "
                                f"(splits: {sorted(set(split_of.values()))})")
        if cfg.max_objects:
            chosen = chosen[: cfg.max_objects]
        keep = set(chosen)
        for s in reader.shards("cloud", split):
            if s.object_index in keep:
                if s.object_index not in objects:
                    raise OnPolicyError(f"{reader.root}: object {s.object_index} has no object file")
                units.append((s, objects[s.object_index]))
    return units


def _load_index(out: Path, cfg: Config, checkpoints: dict[str, str]) -> dict:
    """The folder's index (a fresh one when there is none); refuses one of another config or other checkpoints."""
    path = out / INDEX
    full = to_dict(cfg) | {"workers": 0, "out": ""}
    want = config_hash(full)
    if not path.is_file():
        return {"format": FORMAT, "config_hash": want, "data": cfg.data.root, "checkpoints": checkpoints,
                "decomposition_format": DECOMPOSITION_FORMAT, "shards": {}}
    try:
        index = json.loads(path.read_text())
    except ValueError as exc:
        raise OnPolicyError(f"{path}: not JSON ({exc})") from None
    # folders mined before CollisionCheckConfig.structure_margin hashed the config without it (the miner has no
    # structure points, so the field changes nothing it mines): accepted at its default only
    legacy = config_hash(without_fields(full, {"structure_margin": CollisionCheckConfig.structure_margin}))
    if index.get("config_hash") not in (want, legacy):
        raise OnPolicyError(f"{out}: holds on-policy grasps of another config (config_hash {index.get('config_hash')}"
                            f", this config {want}); use a new out folder")
    if index.get("checkpoints") != checkpoints:
        raise OnPolicyError(f"{out}: was mined with other checkpoint files (sha256 {index.get('checkpoints')}, now "
                            f"{checkpoints}); use a new out folder")
    try:  # the physics of its shards: mixing two shapes of an object is refused
        fmt = resumed_format(index.get("decomposition_format"), bool(index.get("shards")), str(out),
                             "on-policy folders")
    except DecompositionError as exc:
        raise OnPolicyError(f"{out}: {exc}; use a new out folder") from None
    if fmt is not None:
        index["decomposition_format"] = fmt
    return index


def mine(cfg: Config) -> str:
    """Run the job (resuming what ``out`` already holds) and return the path of ``index.json``."""
    if not cfg.data.root:
        raise OnPolicyError("data.root: expected a dataset folder, got none")
    for name in ("vae_checkpoint", "evaluator_checkpoint"):
        if not Path(getattr(cfg, name)).is_file():
            raise OnPolicyError(f"{name}: no file {getattr(cfg, name)!r}")
    root = Path(cfg.data.root)
    reader = open_dataset(root)
    physics_raw = mining_physics(root, cfg.physics)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)

    index = _load_index(out, cfg, {k: sha256_file(getattr(cfg, f"{k}_checkpoint")) for k in ("vae", "evaluator")})
    save_config(cfg, out / "config.yaml")
    units = [(s, o) for s, o in _units(reader, cfg) if index["shards"].get(s.path, {}).get("source_sha256") != s.sha256]
    done0, split_of = len(index["shards"]), reader.manifest.split_of()
    log.info("on-policy: %d shard(s) to mine, %d already in %s", len(units), done0, out)
    calls = [(cfg, str(root), s.to_json(), o.to_json(), physics_raw) for s, o in units]
    t0 = time.perf_counter()
    for k, rec in enumerate(EXECUTORS["local"](mine_shard, calls, cfg.workers), 1):
        index["shards"][rec["path"]] = rec | {"split": split_of.get(rec["object_index"])}
        atomic_write_json(out / INDEX, index)
        rate = k / max(time.perf_counter() - t0, 1e-9)
        print(f"\ron-policy: {k}/{len(calls)} shards ({rate * 60:.1f}/min, eta {(len(calls) - k) / rate / 60:.1f} min)",
              end="", file=sys.stderr, flush=True)
    if calls:
        print(file=sys.stderr)
    atomic_write_json(out / INDEX, index)
    n = sum(r["count"] for r in index["shards"].values())
    log.info("on-policy: %d grasps in %d shards", n, len(index["shards"]))
    return str(out / INDEX)


# --- reading -----------------------------------------------------------------------------------


def load_extra_grasps(folder: str | Path, shard: ShardRecord) -> dict[str, np.ndarray] | None:
    """The on-policy grasps mined from one source cloud shard (its arrays), or None when the folder has none.

    Raises:
        OnPolicyError: No ``index.json`` in the folder, a record whose file is not inside the folder, or grasps
            mined from another version of the shard.
    """
    folder = Path(folder)
    path = folder / INDEX
    if not path.is_file():
        raise OnPolicyError(f"{folder} has no {INDEX} (it is not python -m models.sixdof.onpolicy output)")
    try:
        index = json.loads(path.read_text())
    except ValueError as exc:
        raise OnPolicyError(f"{path}: not JSON ({exc})") from None
    if index.get("format") != FORMAT:
        raise OnPolicyError(f"{path}: format {index.get('format')!r}, expected {FORMAT!r}")
    rec = index.get("shards", {}).get(shard.path)
    if rec is None:
        return None
    rel = rec.get("path") if isinstance(rec, dict) else None
    if not isinstance(rel, str) or Path(rel).is_absolute() or ".." in Path(rel).parts or not isinstance(
            rec.get("sha256"), str):
        raise OnPolicyError(f"{path}: shards[{shard.path!r}] must name a file inside {folder} and its sha256, "
                            f"got {rec!r:.80}")
    if rec.get("source_sha256") != shard.sha256:
        raise OnPolicyError(f"{folder / rec['path']}: mined from another version of {shard.path} (source sha256 "
                            f"{str(rec.get('source_sha256'))[:12]}, the dataset's {shard.sha256[:12]})")
    return read_shard(folder / rec["path"], rec["sha256"])


def approach_collided(mined: dict[str, np.ndarray]) -> np.ndarray:
    """(N,) bool: the mined grasps whose nominal physics trial collided on the approach (a certain failure for the
    planner that picks them; their success rates are NaN). All False when the shard has no such column."""
    hit = mined.get("label/physics/approach_collision")
    return np.zeros(len(mined["grasp_view"]), dtype=bool) if hit is None else np.asarray(hit) == 1


def make_parser():
    return make_task_parser("python -m models.sixdof.onpolicy", __doc__.split("\n")[0])


def main(argv: Sequence[str] | None = None) -> int:
    args = None if argv is None else list(argv)
    return run_task_cli({"onpolicy": "models.sixdof.onpolicy"}, "mine", make_parser(), args)


if __name__ == "__main__":
    sys.exit(main())
