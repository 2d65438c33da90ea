"""The dataset generation job: objects -> grasps -> labels -> observations -> sharded datasets.

Two stages, each a set of independent work units (one per object), and an optional third (one unit per scene):

1. ``label``: load the object, sample antipodal grasps, compute analytic and physics labels in the object
   frame, write ``objects/obj_<i>.npz``.
2. ``render`` (``job.render_stage``): for each stable pose and camera view, render depth + segmentation, write
   GQ-CNN crops (``image/``) and partial clouds with camera-frame 6-DoF grasps (``cloud/``).
3. ``scenes`` (``job.scene_stage``, when ``scenes.count`` > 0): cluttered scenes of labelled objects, settled in
   pybullet and rendered; their crops and scene clouds carry the objects' labels, grasps that hit a neighbour
   are negatives.

``config_hash`` covers the whole config (without the ``scenes`` section while it asks for no scenes, so adding
scenes to a finished dataset with ``--resume`` reuses stages 1-2 and runs stage 3 only; scene records carry a
hash of their own section, without ``count``, so raising the count adds scenes).

Executors (in process, process pool, Ray) are in ``job.executors``; file names and seeds in ``job.layout``.

Each unit's random stream derives from the global seed and the object id only, so any number of workers
(or a Ray cluster) produces byte-identical shards. Finished units are recorded in the manifest as soon as
they finish (atomic writes), so an interrupted job loses nothing already written and ``--resume`` skips it.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import os
import time
from collections.abc import Collection, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from tqdm import tqdm

from dataset_gen import __version__
from dataset_gen.analytic.labels import analytic_labels
from dataset_gen.config import ConfigError, config_hash, save_config, to_dict, without_fields
from dataset_gen.environment import record_environment
from dataset_gen.grasps import GraspBatch, concatenate
from dataset_gen.job.config import (  # re-exported: the job's config
    CloudDatasetConfig,
    DatasetConfig,
    ImageDatasetConfig,
    PhysicsLabelConfig,
    SceneDatasetConfig,
)
from dataset_gen.job.executors import EXECUTORS
from dataset_gen.job.layout import STREAMS, JobError, object_file, object_seed
from dataset_gen.job.layout import stage_rngs as _stage_rngs
from dataset_gen.job.render_stage import render_object
from dataset_gen.job.scene_stage import render_scene, scene_members
from dataset_gen.job.storage import Manifest, ShardRecord, StorageError, read_shard, sha256_file, write_shard
from dataset_gen.objects import (
    GraspableObject,
    ObjectLoadError,
    ObjectSpec,
    enumerate_objects,
    load_object,
    object_to_arrays,
    split_objects,
)
from dataset_gen.sample.aligned import table_aligned_grasps
from dataset_gen.sample.antipodal import sample_antipodal_grasps
from dataset_gen.sim.decompose import DECOMPOSITION_FORMAT, DecompositionError, resumed_format
from dataset_gen.sim.physics import PhysicsWorld, physics_labels
from dataset_gen.sim.protocol import Protocol

log = logging.getLogger(__name__)

__all__ = ["DatasetConfig", "ImageDatasetConfig", "CloudDatasetConfig", "PhysicsLabelConfig", "SceneDatasetConfig",
           "run_job", "JobError", "object_seed"]


def grasp_rest_poses(cfg: DatasetConfig, obj: GraspableObject, aligned_pose: np.ndarray) -> np.ndarray:
    """The object's pose in the world of each grasp's physics trial, (N, 4, 4) ``T_table_obj``.

    Top-down grasps of a stable pose are simulated in that pose (gravity along its table normal); the 6-DoF
    sampler's grasps (``aligned_pose`` -1) have none: floating mode keeps the mesh frame (gravity along its -z),
    table mode uses the most probable stable pose.
    """
    default = np.eye(4) if cfg.physics.mode == "floating" else obj.stable_poses[0]
    return np.stack([obj.stable_poses[k] if k >= 0 else default for k in aligned_pose] or [default])[
        : len(aligned_pose)]


def trial_gravity(cfg: DatasetConfig, obj: GraspableObject, aligned_pose: np.ndarray) -> np.ndarray:
    """(N, 3) unit gravity of each grasp's physics trial in the object frame: world -z, ``- R_table_obj^T e_z`` of
    :func:`grasp_rest_poses` (the direction the grasp-force labels load the object along)."""
    return -grasp_rest_poses(cfg, obj, aligned_pose)[:, 2, :3]


def job_analytic_labels(cfg: DatasetConfig, obj: GraspableObject, grasps: GraspBatch, aligned_pose: np.ndarray,
                        rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The analytic labels of one object's grasps as the dataset stores them: the grasp-force labels ask the
    physics protocol's question (its grip force and loads, the object's own friction, and for each grasp the
    gravity of its physics trial, in the object frame)."""
    gravity = trial_gravity(cfg, obj, aligned_pose)
    protocol = Protocol.of(cfg.physics, cfg.gripper)
    return analytic_labels(obj, grasps, cfg.gripper, cfg.analytic, rng, gravity=gravity, loads=protocol.loads,
                           friction=protocol.effective_mu(obj))


def label_object(cfg: DatasetConfig, index: int, spec: ObjectSpec, root: str) -> dict[str, Any]:
    """Work unit of stage 1: sample and label one object's grasps; write its object file.

    Returns:
        A JSON-able result: shard record, object summary, label stats inputs and timings.
    """
    timings: dict[str, float] = {}
    rngs = _stage_rngs(cfg.seed, spec.id, STREAMS)
    t0 = time.perf_counter()
    try:
        obj = load_object(spec, cfg.objects, cfg.gripper)
    except ObjectLoadError as exc:
        if not cfg.objects.skip_bad:
            raise
        return {"index": index, "status": "skipped", "reason": str(exc)}
    timings["load"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    grasps = sample_antipodal_grasps(obj, cfg.gripper, cfg.sampling, rngs["sample"])
    aligned, aligned_pose = table_aligned_grasps(obj, cfg.gripper, cfg.aligned, rngs["aligned"])
    grasps = concatenate([grasps, aligned])
    aligned_pose = np.concatenate([np.full(len(grasps) - len(aligned), -1, np.int32), aligned_pose])
    timings["sample"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    labels = job_analytic_labels(cfg, obj, grasps, aligned_pose, rngs["analytic"])
    timings["analytic"] = time.perf_counter() - t0

    n = len(grasps)
    physics_trials = 0
    if cfg.physics_labels.enabled and n:
        t0 = time.perf_counter()
        sel = np.flatnonzero(grasps.valid)
        if cfg.physics_labels.max_grasps > 0:
            sel = sel[: cfg.physics_labels.max_grasps]
        world = _worker_world(cfg)
        poses = grasp_rest_poses(cfg, obj, aligned_pose[sel])
        phys = physics_labels(obj, grasps.T_obj_grasp[sel], grasps.width[sel], cfg.gripper, cfg.physics,
                              rngs["physics"], world=world, T_table_obj=poses[: len(sel)])
        for key, values in phys.items():
            full = np.full(n, np.nan, dtype=np.float32)
            full[sel] = values
            labels[key] = full
        physics_trials = int(len(sel) * (1 + cfg.physics.num_trials))  # nominal + perturbed
        timings["physics"] = time.perf_counter() - t0

    arrays = dict(grasps.to_arrays())
    arrays["grasps/aligned_pose"] = aligned_pose  # stable pose a top-down grasp was made for; -1: 6-DoF sampler
    arrays.update(object_to_arrays(obj))
    for key, values in labels.items():
        arrays[f"grasps/qualities/{key}"] = np.asarray(values, dtype=np.float32)
    rel = object_file(index)
    sha = write_shard(Path(root) / rel, arrays)
    return {
        "index": index, "status": "labelled", "summary": obj.summary(), "num_grasps": n,
        "physics_trials": physics_trials,
        "shard": ShardRecord(rel, "object", index, n, sha).to_json(), "timings": timings,
    }


_WORLD: dict[str, Any] = {}


def _worker_world(cfg: DatasetConfig):
    """One pybullet world per worker process, reused across objects."""
    key = config_hash(cfg.physics) + config_hash(cfg.gripper)
    if key not in _WORLD:
        _WORLD.clear()
        _WORLD[key] = PhysicsWorld(cfg.physics, cfg.gripper)
    return _WORLD[key]


# ---------------------------------------------------------------------------------------------
# The job
# ---------------------------------------------------------------------------------------------


@dataclass
class JobState:
    """What the manifest says has been done (rebuilt from it on resume)."""

    labelled: dict[int, dict] = field(default_factory=dict)
    rendered: dict[int, dict] = field(default_factory=dict)
    skipped: dict[int, str] = field(default_factory=dict)
    scenes: dict[int, dict] = field(default_factory=dict)
    decomposition_format: int | None = DECOMPOSITION_FORMAT  # None: begun before datasets recorded it


LEGACY_DEFAULTS: dict[str, Any] = {"stratified": False, "max_outside": None, "outside_quantile": 0.99,
                                   "fine_resolutions": [1_000_000], "gaussian_prob": 1.0, "gaussian_grid": "bicubic",
                                   "triangulation": None, "skew": 0.0,  # these four: NoiseConfig, CameraConfig
                                   "working_force": 20.0,  # GripperSpec (the headline protocol's force)
                                   "noise_mix": [],  # DatasetConfig: no sensor mixture
                                   "clean_depth": False}  # CloudDatasetConfig: clouds from the noisy depth
"""Config fields added after datasets were made with them absent, at the value that reproduces the old output
(``RobustConfig.stratified``: plain Monte Carlo draws; ``DecompositionConfig.max_outside: null``: the legacy convex
decomposition, whose ``outside_quantile`` and ``fine_resolutions`` then do nothing). A dataset whose manifest hash was
computed without some of them (it was made before they existed) still resumes, and still counts as finished, under a
config that sets them to these values."""


def _holds(value: Any, key: str, legacy: Any) -> bool:
    """Whether some mapping inside ``value`` holds ``key`` at its ``legacy`` value."""
    if isinstance(value, dict):
        return any((k == key and v == legacy) or _holds(v, key, legacy) for k, v in value.items())
    if isinstance(value, list):
        return any(_holds(v, key, legacy) for v in value)
    return False


def dataset_hashes(cfg: DatasetConfig, legacy: bool | Collection[str] = False) -> tuple[str, str, str]:
    """``(config_hash, base_hash, scenes_hash)`` of a dataset config (module docstring).

    ``base_hash`` covers everything but ``scenes`` (stages 1-2); ``scenes_hash`` the base and the scenes section
    without its ``count``; ``config_hash`` is the base hash while ``scenes.count`` is 0, else the whole config's.
    With ``legacy`` (True: every field of :data:`LEGACY_DEFAULTS`; or the names of some) the fields that hold their
    legacy value are left out, as the manifests written before they existed hashed the config.
    """
    keys = tuple(LEGACY_DEFAULTS) if legacy is True else tuple(legacy or ())
    return _hashes(to_dict(cfg), keys)


def _hashes(full: dict[str, Any], legacy: Collection[str]) -> tuple[str, str, str]:
    """:func:`dataset_hashes` of a config's dict form, the ``legacy`` fields at their legacy value left out."""
    if legacy:
        full = without_fields(full, {k: LEGACY_DEFAULTS[k] for k in legacy})
    base = config_hash({k: v for k, v in full.items() if k != "scenes"})
    scenes = config_hash({"base": base, **{k: v for k, v in full["scenes"].items() if k != "count"}})
    return (base if full["scenes"]["count"] == 0 else config_hash(full)), base, scenes


def accepted_hashes(cfg: DatasetConfig) -> list[tuple[str, str, str]]:
    """The :func:`dataset_hashes` a dataset of ``cfg`` may record: today's first, then each legacy form (the
    fields of :data:`LEGACY_DEFAULTS` came at different times, so every subset of them is tried), without repeats."""
    full = to_dict(cfg)
    names = tuple(k for k in LEGACY_DEFAULTS if _holds(full, k, LEGACY_DEFAULTS[k]))  # the others change nothing
    out = [_hashes(full, ())]
    for r in range(1, len(names) + 1):
        for keys in itertools.combinations(names, r):
            h = _hashes(full, keys)
            if h not in out:
                out.append(h)
    return out


def _check_output(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write_probe_{os.getpid()}"
        probe.write_bytes(b"ok")
        probe.unlink()
    except OSError as exc:
        raise JobError(f"output directory {out} is not writable: {exc.strerror or exc}") from None


def _load_state(out: Path, cfg: DatasetConfig, resume: bool) -> JobState:
    manifest_path = out / "manifest.json"
    if not manifest_path.exists():
        return JobState()
    if not resume:
        if any(out.iterdir()):
            raise JobError(f"{out} already holds a dataset; pass --resume to continue it or choose a new --out")
        return JobState()
    try:
        m = Manifest.load(out)
    except StorageError as exc:
        raise JobError(f"cannot resume: {exc}") from None
    for tmp in out.rglob(".*.tmp"):  # half-written files of a killed run (never referenced by the manifest)
        tmp.unlink(missing_ok=True)
    job = m.stats.get("job", {})
    recorded = job.get("base_config_hash", m.config_hash)
    accepted = accepted_hashes(cfg)  # today's hashes first
    match = [h for h in accepted if h[1] == recorded]
    if not match:
        raise JobError(f"cannot resume {out}: it was made with another config (hash {m.config_hash[:12]} != "
                       f"{accepted[0][0][:12]}); use a new --out")
    scenes_hash, current_scenes_hash = match[0][2], accepted[0][2]
    state = JobState()
    try:
        state.decomposition_format = resumed_format(job.get("decomposition_format"), bool(job.get("labelled")),
                                                    str(out), "datasets")
    except DecompositionError as exc:
        raise JobError(f"cannot resume {out}: {exc}; finish it with the code that began it, or use a new --out"
                       ) from None
    for rec in job.get("labelled", []):
        p = out / rec["shard"]["path"]
        if p.is_file() and sha256_file(p) == rec["shard"]["sha256"]:
            state.labelled[rec["index"]] = rec
    for rec in job.get("rendered", []):
        ok = rec["index"] in state.labelled and all(
            (out / s["path"]).is_file() and sha256_file(out / s["path"]) == s["sha256"] for s in rec["shards"])
        if ok:
            state.rendered[rec["index"]] = rec
    state.skipped = {int(k): v for k, v in job.get("skipped", {}).items()}
    for rec in job.get("scenes", []):  # scenes of another scenes section are made anew
        if rec.get("scenes_hash") == scenes_hash and rec["index"] < cfg.scenes.count and all(
                (out / s["path"]).is_file() and sha256_file(out / s["path"]) == s["sha256"] for s in rec["shards"]):
            state.scenes[rec["index"]] = {**rec, "scenes_hash": current_scenes_hash}  # today's form from now on
    return state


def _label_stats(out: Path, state: JobState, thresholds: dict[str, float]) -> dict[str, Any]:
    values: dict[str, list[np.ndarray]] = {}
    for rec in state.labelled.values():
        data = read_shard(out / rec["shard"]["path"], rec["shard"]["sha256"])
        for k, v in data.items():
            if k.startswith("grasps/qualities/"):
                values.setdefault(k[len("grasps/qualities/"):], []).append(np.asarray(v, dtype=np.float64))
    stats = {}
    for k, parts in sorted(values.items()):
        v = np.concatenate(parts) if parts else np.zeros(0)
        finite = v[np.isfinite(v)]
        s = {"count": int(v.size), "nan": int(v.size - finite.size)}
        if finite.size:
            s.update(mean=float(finite.mean()), std=float(finite.std()), min=float(finite.min()),
                     max=float(finite.max()), median=float(np.median(finite)))
        if k in thresholds and finite.size:
            s["threshold"] = thresholds[k]
            s["positive_rate"] = float((finite > thresholds[k]).mean() if k != "physics/success_rate"
                                       else (finite >= thresholds[k]).mean())
        stats[k] = s
    return stats


def _write_manifest(out: Path, cfg: DatasetConfig, specs: list[ObjectSpec], split: dict[str, str],
                    state: JobState, timing: dict[str, Any], final: bool) -> Manifest:
    cfg_hash, base_hash, _ = dataset_hashes(cfg)
    objects = []
    for i, spec in enumerate(specs):
        entry: dict[str, Any] = {"index": i, "id": spec.id, "split": split[spec.id]}
        if i in state.skipped:
            entry.update(status="skipped", reason=state.skipped[i])
        elif i in state.rendered:
            entry.update(status="done", **state.labelled[i]["summary"])
        elif i in state.labelled:
            entry.update(status="labelled", **state.labelled[i]["summary"])
        else:
            entry["status"] = "pending"
        objects.append(entry)
    shards = [ShardRecord(**state.labelled[i]["shard"]) for i in sorted(state.labelled)]
    for i in sorted(state.rendered):
        shards.extend(ShardRecord(**s) for s in state.rendered[i]["shards"])
    for i in sorted(state.scenes):
        shards.extend(ShardRecord(**s) for s in state.scenes[i]["shards"])
    counts = {
        "objects": len(specs), "objects_done": len(state.rendered), "objects_skipped": len(state.skipped),
        "grasps": int(sum(r["num_grasps"] for r in state.labelled.values())),
        "views": int(sum(r["num_views"] for r in state.rendered.values())),
        "image_records": int(sum(s.count for s in shards if s.kind == "image")),
        "cloud_grasps": int(sum(s.count for s in shards if s.kind == "cloud")),
        "physics_trials": int(sum(r.get("physics_trials", 0) for r in state.labelled.values())),
        "scenes": len(state.scenes),
        "scene_image_records": int(sum(s.count for s in shards if s.kind == "image" and s.scene is not None)),
        "scene_cloud_grasps": int(sum(s.count for s in shards if s.kind == "cloud" and s.scene is not None)),
        "scene_neighbour_collisions": int(sum(r.get("neighbour_collisions", 0) for r in state.scenes.values())),
        "split_objects": {s: sum(1 for o in objects if o["split"] == s and o["status"] == "done")
                          for s in ("train", "val", "test")},
    }
    stats: dict[str, Any] = {
        "counts": counts,
        "job": {"base_config_hash": base_hash, "decomposition_format": state.decomposition_format,
                "labelled": [state.labelled[i] for i in sorted(state.labelled)],
                "rendered": [state.rendered[i] for i in sorted(state.rendered)],
                "skipped": {str(k): v for k, v in sorted(state.skipped.items())},
                "scenes": [state.scenes[i] for i in sorted(state.scenes)]},
    }
    if final:
        stats["labels"] = _label_stats(out, state, cfg.summary_thresholds)
    manifest = Manifest(config=to_dict(cfg), config_hash=cfg_hash, version=__version__, objects=objects,
                        shards=shards, stats=stats, timing=timing)
    manifest.save(out)
    return manifest


def _sum_timings(records: Iterable[dict]) -> dict[str, float]:
    total: dict[str, float] = {}
    for r in records:
        for k, v in r.get("timings", {}).items():
            total[k] = total.get(k, 0.0) + float(v)
    return total


def run_job(cfg: DatasetConfig, out: str | Path, *, workers: int = 1, resume: bool = False,
            backend: Literal["local", "ray"] = "local", progress: bool = True) -> Manifest:
    """Run (or resume) the dataset job; returns the final manifest.

    Raises:
        JobError: Unwritable output folder, an existing dataset without ``--resume``, a config mismatch on resume,
            or an unknown backend.
        ObjectLoadError: An object failed to load and ``objects.skip_bad`` is off.
    """
    if backend not in EXECUTORS:
        raise JobError(f"unknown backend {backend!r}; expected one of {sorted(EXECUTORS)}")
    if workers < 1:
        raise JobError(f"--workers must be >= 1, got {workers}")
    out = Path(out)
    _check_output(out)
    specs = enumerate_objects(cfg.objects)
    if not specs:
        raise ConfigError("objects: the object set is empty")
    split = split_objects([s.id for s in specs], cfg.objects.split, cfg.objects.seed)
    state = _load_state(out, cfg, resume)
    save_config(cfg, out / "config.yaml")
    record_environment(out)  # which machine's kernels made these shards (results are per machine, docs/conventions.md)
    mapper = EXECUTORS[backend]
    t_start = time.perf_counter()
    stage_wall: dict[str, float] = {}

    def checkpoint(final: bool = False) -> Manifest:
        stages = {"label": list(state.labelled.values()), "render": list(state.rendered.values()),
                  "scenes": list(state.scenes.values())}
        units = [u for v in stages.values() for u in v]
        timing = {"stage_wall_s": dict(stage_wall), "worker_s": _sum_timings(units),
                  "worker_cpu_s": {k: sum(float(u.get("cpu_s", 0.0)) for u in v) for k, v in stages.items()},
                  "units": len(units), "units_without_cpu_s": sum("cpu_s" not in u for u in units),
                  "total_wall_s": time.perf_counter() - t_start, "workers": workers, "backend": backend}
        return _write_manifest(out, cfg, specs, split, state, timing, final)

    checkpoint()  # a manifest from the start: a job killed before its first unit finishes can still --resume
    todo = [(cfg, i, s, str(out)) for i, s in enumerate(specs) if i not in state.labelled and i not in state.skipped]
    t0 = time.perf_counter()
    log.info("stage label: %d objects to label (%d already done)", len(todo), len(state.labelled))
    with tqdm(total=len(todo), desc="label  (grasps + analytic + physics)", unit="obj", disable=not progress) as bar:
        for res in mapper(label_object, todo, workers):
            if res["status"] == "skipped":
                state.skipped[res["index"]] = res["reason"]
                log.warning("skipped object %s: %s", specs[res["index"]].id, res["reason"])
            else:
                state.labelled[res["index"]] = res
            checkpoint()
            bar.update(1)
    stage_wall["label"] = time.perf_counter() - t0

    todo = [(cfg, i, specs[i].id, state.labelled[i]["shard"]["sha256"], str(out))
            for i in sorted(state.labelled) if i not in state.rendered]
    t0 = time.perf_counter()
    log.info("stage render: %d objects to render", len(todo))
    with tqdm(total=len(todo), desc="render (views + crops + clouds)", unit="obj", disable=not progress) as bar:
        for res in mapper(render_object, todo, workers):
            state.rendered[res["index"]] = res
            checkpoint()
            bar.update(1)
    stage_wall["render"] = time.perf_counter() - t0

    if cfg.scenes.count:
        _, _, scenes_hash = dataset_hashes(cfg)
        by_split: dict[str, list[int]] = {}
        for i in sorted(state.rendered):
            by_split.setdefault(split[specs[i].id], []).append(i)
        todo = []
        for k in range(cfg.scenes.count):
            if k in state.scenes:
                continue
            sp, idx = scene_members(cfg.seed, k, by_split, cfg.scenes.objects_per_scene)
            members = [(i, specs[i].id, state.labelled[i]["shard"]["sha256"]) for i in idx]
            todo.append((cfg, k, members, sp, str(out)))
        t0 = time.perf_counter()
        log.info("stage scenes: %d scenes to build (%d already done)", len(todo), len(state.scenes))
        with tqdm(total=len(todo), desc="scenes (settle + render)", unit="scene", disable=not progress) as bar:
            for res in mapper(render_scene, todo, workers):
                state.scenes[res["index"]] = {**res, "scenes_hash": scenes_hash}
                checkpoint()
                bar.update(1)
        stage_wall["scenes"] = time.perf_counter() - t0
    return checkpoint(final=True)


def summary_lines(manifest: Manifest) -> list[str]:
    """Human-readable closing summary of a manifest."""
    c = manifest.stats.get("counts", {})
    t = manifest.timing
    lines = [
        f"objects: {c.get('objects_done', 0)} done / {c.get('objects', 0)} ({c.get('objects_skipped', 0)} skipped); "
        f"split {c.get('split_objects', {})}",
        f"grasps labelled: {c.get('grasps', 0)}; physics trials: {c.get('physics_trials', 0)}; "
        f"views: {c.get('views', 0)}; image records: {c.get('image_records', 0)}; "
        f"cloud grasps: {c.get('cloud_grasps', 0)}",
    ]
    if c.get("scenes"):
        lines.append(f"clutter scenes: {c['scenes']}; their crops: {c.get('scene_image_records', 0)}; their cloud "
                     f"grasps: {c.get('scene_cloud_grasps', 0)}; grasps hitting a neighbour (negatives): "
                     f"{c.get('scene_neighbour_collisions', 0)}")
    for k, s in manifest.stats.get("labels", {}).items():
        pr = f", positive rate {s['positive_rate']:.3f} (> {s['threshold']:g})" if "positive_rate" in s else ""
        mean = f"mean {s['mean']:.4g}" if "mean" in s else "no finite values"
        lines.append(f"  {k}: {mean}, NaN {s['nan']}/{s['count']}{pr}")
    ws = t.get("worker_s", {})
    stage = t.get("stage_wall_s", {})
    lines.append("time per stage (wall s): " + ", ".join(f"{k} {v:.1f}" for k, v in stage.items())
                 + f"; total {t.get('total_wall_s', 0):.1f} s with {t.get('workers')} worker(s)")
    if ws:
        lines.append("worker time (s): " + ", ".join(f"{k} {v:.1f}" for k, v in sorted(ws.items())))
    if isinstance(t.get("worker_cpu_s"), dict):
        lines.append("worker CPU per stage (s): " + ", ".join(f"{k} {v:.1f}" for k, v in t["worker_cpu_s"].items())
                     + (f" ({t['units_without_cpu_s']} units not timed)" if t.get("units_without_cpu_s") else ""))
    rates = []
    if ws.get("analytic"):
        rates.append(f"grasps labelled/s {c.get('grasps', 0) / (ws['sample'] + ws['analytic']):.1f}")
    if ws.get("physics"):
        rates.append(f"physics trials/s {c.get('physics_trials', 0) / ws['physics']:.1f}")
    if ws.get("render"):
        rates.append(f"views rendered/s {c.get('views', 0) / ws['render']:.1f}")
    if ws.get("crop"):
        rates.append(f"crops/s {c.get('image_records', 0) / ws['crop']:.0f}")
    if rates:
        lines.append("throughput per worker: " + ", ".join(rates))
    return lines


def replace_config(cfg: DatasetConfig, **changes: Any) -> DatasetConfig:
    """A copy of ``cfg`` with top-level fields replaced."""
    return dataclasses.replace(cfg, **changes)
