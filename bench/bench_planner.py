"""Planner speed on 640 x 480 images: ``python bench/bench_planner.py [--gqcnn CKPT] [--vae CKPT --evaluator CKPT]``.

Renders scenes of real objects on the table (dataset_gen.observe.render), then times ``GraspPlanner.plan`` per image and
prints p50 / p95 (ms), plus ratios against baselines run in the same process, interleaved with the shipped planner
call by call (:func:`time_interleaved`: each scene planned by every variant in turn, so that the VM's drifting
speed falls on all alike):

* planar: the shipped planner (antipodal sampling + batched GQ-CNN + CEM) vs the same without CEM, vs scoring each
  candidate with its own GQ-CNN call (per-candidate scoring), vs a traced GQ-CNN, and at the other thread count;
* clutter: the shipped planar planner on 5-object packed scenes (dataset_gen.sim.scene, random_urdfs from 100: the
  tuning range) vs the single-object scenes above, in the same process (ratio of p95);
* 6-DoF: the shipped planner (VAE + evaluator + refinement) vs no refinement and vs the old order (refine all, then
  filter), and vs the networks' max pools as ``Tensor.max`` in planning too (before ``pointnet.max_pool`` took amax
  without gradients); in clutter (unless --skip-clutter), sampling each segmented object's cloud vs one cloud of the
  scene, the objects' networks and refinement batched (shipped) vs called object by object, and the max pools.

Without checkpoints, randomly initialised models of the default architectures are used (same cost per call).
Targets on 2 cores, one torch thread (issue 30): planar <= 0.1 s p95 in 5-object clutter, 6-DoF <= 0.4 s p95; the
shipped 6-DoF planner is also timed at the other thread count (2 threads, or 1 with ``--threads`` above 1). The
planar clutter figure is printed beside the same planner with the palm sweep as array operations (as it ran before
2026-12-24; the rest of the planner as now), in the same process.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import resource
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import torch

from dataset_gen.gripper import GripperSpec
from dataset_gen.objects import ObjectSetConfig, ObjectSourceConfig, enumerate_objects, load_object, load_object_set
from dataset_gen.observe.noise import NoiseConfig
from dataset_gen.observe.render import CameraConfig, render_depth, sample_views
from dataset_gen.sim.config import PhysicsConfig
from dataset_gen.sim.scene import ClutterScene
from models.gqcnn.net import GQCNN, GQCNNConfig
from models.planning import image_sampler
from models.planning.planner import GraspPlanner, PlannerConfig, gqcnn_scorer
from models.planning.types import PlanningError
from models.sixdof import pointnet
from models.sixdof.evaluator import EvaluatorModelConfig
from models.sixdof.train_evaluator import Config as ECfg
from models.sixdof.train_evaluator import EvaluatorModule
from models.sixdof.train_vae import Config as VCfg
from models.sixdof.train_vae import VAEModule
from models.sixdof.vae import VAEModelConfig


def scenes(n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` (depth, K) renders: random_urdfs 0-5 and a box, random stable pose and Dex-Net view, 640 x 480."""
    cfg = ObjectSetConfig(sources=(ObjectSourceConfig(kind="random_urdfs", ids=(0, 1, 2, 3, 4, 5)),
                                   ObjectSourceConfig(kind="primitive", shape="box", size=(0.03, 0.05, 0.08))))
    objs = load_object_set(cfg)
    cam = CameraConfig()
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        obj = objs[i % len(objs)]
        T = obj.stable_poses[rng.integers(len(obj.stable_poses))]
        mesh = obj.mesh.copy()
        mesh.apply_transform(T)
        view = sample_views(cam, 1, rng, target=(T @ np.append(obj.center_mass, 1))[:3])[0]
        depth, _ = render_depth([(mesh, 2)], cam.camera(view))
        out.append((depth, cam.K))
    return out


def clutter_scenes(n: int, objects: int, first_id: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` (depth, K) renders of packed clutter scenes of ``objects`` random_urdfs each (ids from ``first_id``,
    inside 000-849), settled in pybullet, the dataset's camera (640 x 480, 0.65-0.75 m, 0-10 deg elevation)."""
    ids = tuple(range(first_id, first_id + n * objects))
    if first_id < 0 or ids[-1] > 849:
        raise SystemExit("bench_planner: clutter objects must stay inside the tuning range 000-849")
    cfg = ObjectSetConfig(sources=(ObjectSourceConfig(kind="random_urdfs", ids=ids),), skip_bad=True)
    gripper = GripperSpec()
    objs = [load_object(spec, cfg, gripper) for spec in enumerate_objects(cfg)]
    out = []
    with ClutterScene(PhysicsConfig(mode="table"), gripper) as scene:
        for i in range(n):
            scene.generate("packed", objs[i * objects:(i + 1) * objects], np.random.default_rng([seed, i]))
            view = scene.render(CameraConfig(), NoiseConfig(), np.random.default_rng([seed, i, 1]))
            out.append((view.depth, view.K))
    return out


QUALITY: dict[int, list[float]] = {}
CPU: dict[int, np.ndarray] = {}  # process CPU seconds per call: what an unshared core would take (1 torch thread)


def _one_call(planner: GraspPlanner, depth: np.ndarray, K: np.ndarray) -> tuple[float, float, float]:
    """(wall s, process CPU s, best quality or NaN) of one ``plan`` call; a PlanningError (no grasp) counts."""
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        g = planner.plan(depth, K, top_k=5)
        q = float(g.quality[0]) if len(g) else np.nan
    except PlanningError:
        q = np.nan
    return time.perf_counter() - t0, time.process_time() - c0, q


def _keep(rows: list[tuple[float, float, float]]) -> np.ndarray:
    out = np.array([r[0] for r in rows])
    QUALITY[id(out)] = [r[2] for r in rows]
    CPU[id(out)] = np.array([r[1] for r in rows])
    return out


def time_plans(planner: GraspPlanner, data: list, repeats: int) -> np.ndarray:
    """Seconds per ``plan`` call (one warm-up call first); a PlanningError (no grasp) counts as a call.

    The best grasp's quality of each call is kept in ``QUALITY[id(result)]`` for :func:`report`.
    """
    return time_interleaved({"": planner}, data, repeats)[""]


Variant = GraspPlanner | tuple[GraspPlanner, Callable[[], contextlib.AbstractContextManager]]


def time_interleaved(variants: dict[str, Variant], data: list, repeats: int) -> dict[str, np.ndarray]:
    """:func:`time_plans` of several planners at once, interleaved: every scene of every repeat is planned by each
    variant in turn (the order reversed on every other scene), so that the VM's drifting speed falls on all alike.

    A variant is a planner, or ``(planner, context)`` with ``context()`` a context manager entered around each of
    its calls (a module function swapped for a baseline's, another thread count). One warm-up call each.
    """
    named = {k: v if isinstance(v, tuple) else (v, contextlib.nullcontext) for k, v in variants.items()}
    for planner, context in named.values():
        with context():
            _one_call(planner, *data[0])
    rows: dict[str, list] = {k: [] for k in named}
    order = list(named)
    for i, (depth, K) in enumerate(d for _ in range(repeats) for d in data):
        for k in (order if i % 2 == 0 else order[::-1]):
            planner, context = named[k]
            with context():
                rows[k].append(_one_call(planner, depth, K))
    return {k: _keep(v) for k, v in rows.items()}


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """``n`` torch threads inside, the previous count after."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def report(name: str, t: np.ndarray, shipped: np.ndarray | None = None) -> float:
    p50, p95 = np.percentile(t, [50, 95])
    ratio = f"  (this / shipped p50 = {p50 / np.percentile(shipped, 50):.2f})" if shipped is not None else ""
    q = np.array(QUALITY.get(id(t), []), dtype=float)
    qs = f"  best quality {np.nanmean(q):.3f}" if len(q) and np.isfinite(q).any() else ""
    c = CPU.get(id(t))
    cs = f"  [cpu p50 {1000 * np.percentile(c, 50):.0f} / p95 {1000 * np.percentile(c, 95):.0f} ms]" if c is not None \
        else ""
    print(f"  {name:<40} p50 {1000 * p50:7.1f} ms   p95 {1000 * p95:7.1f} ms{ratio}{qs}{cs}")
    return p95


def per_candidate(scorer):
    """A scorer that calls the model once per candidate (the naive loop)."""
    return lambda crops, depths: np.concatenate([scorer(crops[i:i + 1], depths[i:i + 1]) for i in range(len(crops))])


def planar(args, data) -> None:
    if args.gqcnn:
        planner = GraspPlanner.from_checkpoint(args.gqcnn, config=PlannerConfig())
        model = GQCNN.from_checkpoint(args.gqcnn)
        src = args.gqcnn
    else:
        torch.manual_seed(0)
        model = GQCNN(GQCNNConfig()).eval()
        planner = GraspPlanner("planar", scorer=gqcnn_scorer(model))
        src = "random-init GQCNNConfig()"
    print(f"planar planner ({src}; {planner.config.sampler.num_pairs} pairs x "
          f"{planner.config.sampler.depth_samples_per_pair} depths, CEM {planner.config.cem.num_iters} x "
          f"{planner.config.cem.num_samples}):")
    nocem = GraspPlanner("planar", scorer=planner.scorer, crop=planner.crop,
                         config=dataclasses.replace(planner.config, use_cem=False))
    traced = GraspPlanner("planar", scorer=gqcnn_scorer(model, jit=True), crop=planner.crop, config=planner.config)
    other = 2 if torch.get_num_threads() == 1 else 1
    ts = time_interleaved({"shipped": planner, "nocem": nocem, "traced": traced,
                           "other": (planner, lambda: torch_threads(other))}, data, args.repeats)
    t = ts["shipped"]
    p95 = report("shipped (GQ-CNN + CEM)", t)
    report("baseline: no CEM", ts["nocem"], t)
    report("variant: traced GQ-CNN (jit=True)", ts["traced"], t)
    naive = GraspPlanner("planar", scorer=per_candidate(gqcnn_scorer(model, jit=False)), crop=planner.crop,
                         config=planner.config)
    report("baseline: per-candidate scoring (3 scenes, after)", time_plans(naive, data[:3], 1), t)
    report(f"shipped at {other} torch thread(s)", ts["other"], t)
    print(f"  single object, p95 {1000 * p95:.0f} ms (the target is set in clutter, below)")


def clutter(args, data) -> list:
    if args.gqcnn:
        planner = GraspPlanner.from_checkpoint(args.gqcnn, config=PlannerConfig())
    else:
        torch.manual_seed(0)
        planner = GraspPlanner("planar", scorer=gqcnn_scorer(GQCNN(GQCNNConfig()).eval()))
    t0 = time.perf_counter()
    cl = clutter_scenes(args.clutter_scenes, args.clutter_objects, args.first_id, seed=0)
    print(f"clutter: {len(cl)} packed scenes of {args.clutter_objects} random_urdfs from {args.first_id:03d} "
          f"(built in {time.perf_counter() - t0:.0f} s); shipped planar planner:")
    single = time_plans(planner, data, args.repeats)
    report("single object (the scenes above)", single)
    ts = time_interleaved({"shipped": planner, "numpy": (planner, numpy_palm_sweep)}, cl, args.repeats)
    many = ts["shipped"]
    p95 = report(f"{args.clutter_objects}-object clutter", many, single)
    report("baseline: the palm sweep as array operations", ts["numpy"], many)
    print(f"  clutter / single p95 = {p95 / np.percentile(single, 95):.2f} (cpu: "
          f"{np.percentile(CPU[id(many)], 95) / np.percentile(CPU[id(single)], 95):.2f}); load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cpus")
    print(f"  target p95 <= 100 ms in clutter: {'met' if p95 <= 0.1 else 'NOT met'}")
    return cl


@contextlib.contextmanager
def numpy_palm_sweep() -> Iterator[None]:
    """The planar sampler's palm sweep as array operations (as before 2026-12-24; the same answers, tested)."""
    compiled = image_sampler._palm_sweep_hits
    image_sampler._palm_sweep_hits = image_sampler._palm_sweep_hits_numpy
    try:
        yield
    finally:
        image_sampler._palm_sweep_hits = compiled


@contextlib.contextmanager
def max_pools_everywhere() -> Iterator[None]:
    """The networks' max pools as ``Tensor.max`` without gradients too (commits 164eb7e-2367029; since then
    ``pointnet.max_pool`` is ``amax`` when no gradient flows back, several times faster)."""
    shipped = pointnet.max_pool
    pointnet.max_pool = lambda x, dim: x.max(dim=dim).values
    try:
        yield
    finally:
        pointnet.max_pool = shipped


def six_dof(args, data, cl: list | None = None) -> None:
    if args.vae and args.evaluator:
        planner = GraspPlanner.from_checkpoint(args.vae, args.evaluator)
        src = f"{args.vae} + {args.evaluator}"
    else:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/ is not installed: read the checkout's
        from tests.models.planning.test_planner import _save_module_checkpoint  # deferred: a test helper (random init)

        torch.manual_seed(0)
        tmp = Path(tempfile.mkdtemp())
        _save_module_checkpoint(VAEModule(VCfg(), VAEModelConfig()), tmp / "vae.ckpt")
        _save_module_checkpoint(EvaluatorModule(ECfg(), EvaluatorModelConfig()), tmp / "ev.ckpt")
        planner = GraspPlanner.from_checkpoint(tmp / "vae.ckpt", tmp / "ev.ckpt",
                                               config=PlannerConfig(table_clearance=-1.0))
        src = "random-init default VAE + evaluator"
    cfg = planner.config
    print(f"6-DoF planner ({src}; {planner.cloud_points} points, {cfg.num_samples_6dof} samples decoded, "
          f"collisions dropped, the clear top {cfg.refine_top_k_6dof} refined {cfg.refine_steps} steps):")
    base = GraspPlanner("6dof", cloud_sampler=planner.cloud_sampler, cloud_points=planner.cloud_points,
                        gripper=planner.gripper, config=dataclasses.replace(cfg, refine_steps=0))
    sampler = planner.cloud_sampler

    class OldOrder:  # only ``sample``: the planner refines all samples, then drops the colliding ones
        def sample(self, points, num_samples=200, rng=None, refine_steps=None):
            return sampler.sample(points, num_samples, rng=rng, refine_steps=refine_steps)

    old = GraspPlanner("6dof", cloud_sampler=OldOrder(), cloud_points=planner.cloud_points, gripper=planner.gripper,
                       config=cfg)
    other = 2 if torch.get_num_threads() == 1 else 1
    ts = time_interleaved({"shipped": planner, "base": base, "old": old, "max": (planner, max_pools_everywhere),
                           "other": (planner, lambda: torch_threads(other))}, data, args.repeats)
    t = ts["shipped"]
    p95 = report("shipped (VAE + evaluator + refinement)", t)
    report("baseline: no refinement", ts["base"], t)
    report(f"old order: refine all {cfg.num_samples_6dof}, then filter", ts["old"], t)
    report("baseline: Tensor.max pools in planning too", ts["max"], t)
    print(f"  target p95 <= 400 ms: {'met' if p95 <= 0.4 else 'NOT met'}")
    at_other = {"single object": report(f"shipped at {other} torch thread(s)", ts["other"], t)}
    if cl:
        one = GraspPlanner("6dof", cloud_sampler=planner.cloud_sampler, cloud_points=planner.cloud_points,
                           gripper=planner.gripper, config=dataclasses.replace(cfg, per_object_6dof=False))

        class PerObject:  # only ``propose`` / ``finish``: each object's networks and refinement called on their own
            propose, finish = sampler.propose, sampler.finish

        sep = GraspPlanner("6dof", cloud_sampler=PerObject(), cloud_points=planner.cloud_points,
                           gripper=planner.gripper, config=cfg)
        ts = time_interleaved({"shipped": planner, "one": one, "sep": sep, "max": (planner, max_pools_everywhere),
                               "other": (planner, lambda: torch_threads(other))}, cl, args.repeats)
        many = ts["shipped"]
        p95c = report(f"{args.clutter_objects}-object clutter, each object's cloud sampled (shipped)", many)
        report("baseline: one cloud of the whole scene", ts["one"], many)
        report("baseline: objects not batched", ts["sep"], many)
        report("baseline: Tensor.max pools in planning too", ts["max"], many)
        at_other["clutter"] = report(f"shipped at {other} torch thread(s), {args.clutter_objects}-object clutter",
                                     ts["other"], many)
        print(f"  target p95 <= 400 ms in clutter: {'met' if p95c <= 0.4 else 'NOT met'}")
    print(f"  target p95 <= 400 ms at {other} thread(s): " + ", ".join(
        f"{k} {'met' if v <= 0.4 else 'NOT met'}" for k, v in at_other.items()))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--gqcnn", help="gqcnn checkpoint (default: a random-init default GQ-CNN)")
    p.add_argument("--vae", help="vae checkpoint (with --evaluator)")
    p.add_argument("--evaluator", help="evaluator checkpoint (with --vae)")
    p.add_argument("--scenes", type=int, default=8)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (1: what a busy machine needs; the shipped planners also run at the other)")
    p.add_argument("--skip-6dof", action="store_true")
    p.add_argument("--skip-planar", action="store_true", help="skip the single-object planar variants")
    p.add_argument("--skip-clutter", action="store_true")
    p.add_argument("--clutter-scenes", type=int, default=4)
    p.add_argument("--clutter-objects", type=int, default=5)
    p.add_argument("--first-id", type=int, default=100, help="first random_urdfs id of the clutter objects (<= 849)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    data = scenes(args.scenes, seed=0)
    print(f"{len(data)} scenes of 640 x 480, torch threads {torch.get_num_threads()}, "
          f"{args.repeats} repeats")
    if not args.skip_planar:
        planar(args, data)
    cl = clutter(args, data) if not args.skip_clutter else None
    if not args.skip_6dof:
        six_dof(args, data, cl)
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
