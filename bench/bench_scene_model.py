"""The scene model on synthetic bins, trays and tables: ``python bench/bench_scene_model.py [--scenes N] [--noise K]``.

Renders ``--scenes`` bin scenes (1-4 held-out objects, random_urdfs 850-999, in stable poses on the floor of a bin
of 1 cm walls 8-14 cm high, 32-40 x 26-30 cm inside), ``--scenes`` tray scenes (1-4 objects on the floor of
pybullet_data's tray, seen from 1.0-1.15 m) and ``--scenes`` table scenes (1-3 objects, an arm-like bar entering from
the image border in half of them) with ``dataset_gen.observe.render`` (640 x 480, fx = fy = 525, 0.75 to 0.95 m,
within 15 degrees of vertical, or ``--tilt``; depth noise ``--noise``), then plans on each with the shipped pretrained
policies (planar GQ-CNN, 6-DoF VAE + evaluator) with the mask of all objects and without a mask, and prints how
often the top grasp's centre lies on an object (its pixel is an object's, or its pose centre lies within 15 mm of
an object's points), on a wall / the arm, or no plan came back. It also times, in the same process, the planar
planner with the scene model against the same planner with ``scene.enabled = False`` (on the table scenes without
an arm, where both plan), and ``build_scene_model`` alone.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, replace

import numpy as np
import torch
import trimesh

from dataset_gen.camera import depth_to_points
from dataset_gen.config import ConfigError, load_config
from dataset_gen.objects import ObjectSetConfig, ObjectSourceConfig, load_object_set, pybullet_data_path
from dataset_gen.observe.noise import NoiseConfig, apply_depth_noise
from dataset_gen.observe.render import CameraConfig, render_depth, sphere_view
from models.planning.planner import GraspPlanner, PlannerConfig
from models.planning.scene_model import SceneModelConfig, build_scene_model
from models.planning.types import PlanningError

STRUCTURE = 50  # segment id of bin walls, bin floor, tray and arm
KINDS = ("bin", "tray", "table")
INPUTS = ("mask", "no-mask", "no-mask-off")
NOISE = {
    "none": NoiseConfig(),
    # structured light (Primesense-like, as tests/models/planning/test_clutter_planning.py): 1.5 mm correlated
    # noise, 1 % dropout, 30 % of depth-edge pixels dropped
    "primesense": NoiseConfig(gaussian_sigma=0.0015, gaussian_corr_length=4.0, dropout_prob=0.01,
                              edge_dropout_prob=0.3),
    # industrial structured light (PhoXi-like): 0.5 mm noise, sparse missing pixels, most at edges
    "phoxi": NoiseConfig(gaussian_sigma=0.0005, gaussian_corr_length=2.0, dropout_prob=0.02, edge_dropout_prob=0.6),
}


@dataclass(frozen=True)
class Scene:
    """One rendered scene: depth (H, W) m, K (3, 3), seg (H, W) (ids >= 2 and < 50 objects, 50 structure)."""

    kind: str
    depth: np.ndarray
    K: np.ndarray
    seg: np.ndarray
    arm: bool


def _box(size, centre) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=size, transform=trimesh.transformations.translation_matrix(centre))


def _bar(thick: float, start, end) -> trimesh.Trimesh:
    start, end = np.asarray(start, float), np.asarray(end, float)
    x = (end - start) / np.linalg.norm(end - start)
    z = np.array([0.0, 0.0, 1.0]) - x[2] * x
    z /= np.linalg.norm(z)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, (start + end) / 2
    return trimesh.creation.box(extents=(np.linalg.norm(end - start), thick, thick), transform=T)


def _placed(obj, rng: np.random.Generator, xy, base: float) -> trimesh.Trimesh:
    """The object in a stable pose drawn by its probability, random yaw, resting at height ``base`` over ``xy``."""
    T = obj.stable_poses[rng.choice(len(obj.stable_probs), p=obj.stable_probs)].copy()
    T = trimesh.transformations.rotation_matrix(rng.uniform(0, 2 * math.pi), (0, 0, 1)) @ T
    m = obj.mesh.copy()
    m.apply_transform(T)
    m.apply_translation((xy[0] - m.bounds.mean(0)[0], xy[1] - m.bounds.mean(0)[1], base - m.bounds[0, 2]))
    return m


def _spread(objs: list, rng: np.random.Generator, half: tuple[float, float], base: float) -> list[trimesh.Trimesh]:
    """Objects at random non-overlapping (bounding boxes 1 cm apart) positions in ``[-half, half]``."""
    out: list[trimesh.Trimesh] = []
    for obj in objs:
        for _ in range(50):
            m = _placed(obj, rng, rng.uniform(-np.asarray(half), np.asarray(half)), base)
            lo, hi = m.bounds[0, :2] - 0.005, m.bounds[1, :2] + 0.005
            if all(np.any(hi < o.bounds[0, :2]) or np.any(lo > o.bounds[1, :2]) for o in out):
                out.append(m)
                break
    return out


def make_scene(kind: str, objects: list, rng: np.random.Generator, noise: NoiseConfig,
               tilt_deg: tuple[float, float] = (0.0, 15.0)) -> Scene:
    """A bin or table scene of randomly drawn held-out objects (see the module docstring)."""
    structure: list[trimesh.Trimesh] = []
    arm = False
    if kind == "bin":
        ix, iy, hgt, wall = rng.uniform(0.32, 0.40), rng.uniform(0.26, 0.30), rng.uniform(0.08, 0.14), 0.01
        structure += [_box((ix + 2 * wall, iy + 2 * wall, 0.01), (0, 0, 0.005))]
        structure += [_box((wall, iy + 2 * wall, hgt), (s * (ix + wall) / 2, 0, hgt / 2)) for s in (-1, 1)]
        structure += [_box((ix, wall, hgt), (0, s * (iy + wall) / 2, hgt / 2)) for s in (-1, 1)]
        picks = rng.choice(len(objects), size=int(rng.integers(1, 5)), replace=False)
        meshes = _spread([objects[i] for i in picks], rng, (ix / 2 - 0.05, iy / 2 - 0.05), 0.01)
    elif kind == "tray":  # pybullet_data's tray (59 x 61 cm, 13 cm high, sloped walls, floor top 1 cm up)
        tray = trimesh.load(pybullet_data_path() / "tray" / "tray_textured4.obj", force="mesh")
        tray.apply_scale(0.5)  # as tray.urdf scales it
        tray.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(0, 2 * math.pi), (0, 0, 1)))
        tray.apply_translation((-tray.bounds.mean(0)[0], -tray.bounds.mean(0)[1], -tray.bounds[0, 2]))
        structure.append(tray)
        picks = rng.choice(len(objects), size=int(rng.integers(1, 5)), replace=False)
        meshes = _spread([objects[i] for i in picks], rng, (0.1, 0.1), 0.0099)
    else:
        picks = rng.choice(len(objects), size=int(rng.integers(1, 4)), replace=False)
        meshes = _spread([objects[i] for i in picks], rng, (0.1, 0.1), 0.0)
        if rng.random() < 0.5:  # an arm from outside the view to 15-20 cm from the centre, 12-20 cm up
            a = rng.uniform(0, 2 * math.pi)
            d = np.array([math.cos(a), math.sin(a)])
            end = (*(rng.uniform(0.15, 0.2) * d), rng.uniform(0.12, 0.2))
            structure.append(_bar(0.07, (*(0.9 * d), 0.35), end))
            arm = True
    cam = CameraConfig()
    radius = rng.uniform(1.0, 1.15) if kind == "tray" else rng.uniform(0.75, 0.95)
    tilt = rng.uniform(*np.radians(tilt_deg))  # the camera's angle from vertical (default within 15 degrees)
    T = sphere_view(radius, tilt, rng.uniform(0, 2 * math.pi), 0.0, target=(0.0, 0.0, 0.0))
    depth, seg = render_depth([(m, 2 + i) for i, m in enumerate(meshes)] + [(m, STRUCTURE) for m in structure],
                              cam.camera(T))
    depth = apply_depth_noise(depth, noise, rng)
    return Scene(kind=kind, depth=depth, K=cam.K, seg=seg, arm=arm)


def outcome(scene: Scene, planner: GraspPlanner, mask: bool) -> str:
    """"object", "structure", "table" or "no plan" for the top grasp."""
    objects = (scene.seg >= 2) & (scene.seg < STRUCTURE)
    try:
        g = planner.plan(scene.depth, scene.K, objects if mask else None, top_k=1)
    except PlanningError:
        return "no plan"
    h, w = scene.seg.shape
    sid = scene.seg[min(max(int(round(g.v[0])), 0), h - 1), min(max(int(round(g.u[0])), 0), w - 1)]
    pts = depth_to_points(scene.depth, scene.K, objects)
    near = len(pts) and float(np.min(np.linalg.norm(pts - g.pose[0, :3, 3], axis=1))) < 0.015
    if 2 <= sid < STRUCTURE or near:
        return "object"
    return "structure" if sid == STRUCTURE else "table"


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenes", type=int, default=20, help="scenes per kind (bin, tray, table)")
    p.add_argument("--first-object", type=int, default=850, help="first random_urdfs id (held out: 850-999)")
    p.add_argument("--num-objects", type=int, default=20, help="objects drawn from")
    p.add_argument("--noise", choices=sorted(NOISE), default="primesense")
    p.add_argument("--policies", default="planar,6dof")
    p.add_argument("--kinds", default=",".join(KINDS), help="scene kinds to plan on (all are rendered: same scenes)")
    p.add_argument("--inputs", default=",".join(INPUTS),
                   help=f"rows per kind, of {', '.join(INPUTS)} (no-mask-off: no mask, scene model off)")
    p.add_argument("--tilt", default="0,15", help="LO,HI: the camera's angle from vertical, degrees (drawn "
                   "uniformly; the training views are within 10 degrees, real tabletop captures are often oblique)")
    p.add_argument("--planner", nargs="*", default=[], metavar="KEY=VALUE",
                   help="PlannerConfig overrides for the planners whose outcomes are counted (e.g. "
                        "upright_view_6dof=null; the 'scene model off' row keeps them but turns the scene model off; "
                        "the timing section uses the defaults)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timing-reps", type=int, default=3, help="timed plans per table scene and variant")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    for flag, value, allowed in (("--kinds", args.kinds, KINDS), ("--inputs", args.inputs, INPUTS)):
        if not set(value.split(",")) <= set(allowed):
            parser.error(f"{flag}: expected a comma-separated subset of {', '.join(allowed)}, got {value!r}")
    try:
        tilt = tuple(float(x) for x in args.tilt.split(","))
        if len(tilt) != 2 or not 0 <= tilt[0] <= tilt[1] < 80:
            raise ValueError
    except ValueError:
        parser.error(f"--tilt: expected LO,HI degrees with 0 <= LO <= HI < 80, got {args.tilt!r}")
    torch.set_num_threads(1)
    rng = np.random.default_rng(args.seed)
    ids = tuple(range(args.first_object, args.first_object + args.num_objects))
    objects = load_object_set(ObjectSetConfig(sources=(ObjectSourceConfig(kind="random_urdfs", ids=ids),)))
    scenes = [make_scene(kind, objects, rng, NOISE[args.noise], tilt) for kind in KINDS for _ in range(args.scenes)]
    print(f"{len(scenes)} scenes ({args.scenes} each of {', '.join(KINDS)}; {sum(s.arm for s in scenes)} tables with "
          f"an arm), objects random_urdfs {ids[0]}-{ids[-1]}, noise {args.noise}, camera {tilt[0]:g}-{tilt[1]:g} "
          f"degrees from vertical{', planner ' + ' '.join(args.planner) if args.planner else ''}")
    print("| policy | scenes | input | on an object | on a wall / the arm | on the table | no plan |")
    print("|---|---|---|---|---|---|---|")
    try:
        base = load_config(PlannerConfig, None, args.planner)
    except ConfigError as exc:
        parser.error(f"--planner: {exc}")
    off = replace(base, scene=SceneModelConfig(enabled=False))
    for mode in args.policies.split(","):
        planner, plain = GraspPlanner.pretrained(mode, config=base), GraspPlanner.pretrained(mode, config=off)
        rows = {"mask": ("mask", planner, True), "no-mask": ("no mask", planner, False),
                "no-mask-off": ("no mask, scene model off", plain, False)}
        for kind in args.kinds.split(","):
            for name, p, mask in (rows[r] for r in args.inputs.split(",")):
                res = [outcome(s, p, mask) for s in scenes if s.kind == kind]
                print(f"| {mode} | {kind} | {name} | {res.count('object')} / {len(res)} | {res.count('structure')} | "
                      f"{res.count('table')} | {res.count('no plan')} |", flush=True)
    plain = GraspPlanner.pretrained("planar", config=PlannerConfig(scene=SceneModelConfig(enabled=False)))
    model = GraspPlanner.pretrained("planar")
    times: dict[str, list[tuple[float, float]]] = {"with the scene model": [], "scene model off": [],
                                                   "build_scene_model alone": []}
    calls = {"with the scene model": lambda s: model.plan(s.depth, s.K, top_k=1),
             "scene model off": lambda s: plain.plan(s.depth, s.K, top_k=1),
             "build_scene_model alone": lambda s: build_scene_model(s.depth, s.K, np.random.default_rng(0))}
    for s in (s for s in scenes if s.kind == "table" and not s.arm):
        for _ in range(args.timing_reps):
            for name, call in calls.items():
                t, c = time.perf_counter(), time.process_time()
                try:
                    call(s)
                except PlanningError:
                    pass
                times[name].append((1000 * (time.perf_counter() - t), 1000 * (time.process_time() - c)))
    for name, v in times.items():
        if v:
            w, c = np.asarray(v).T
            print(f"planar, {name}: wall p50 {np.median(w):.0f} / p95 {np.percentile(w, 95):.0f} ms, CPU p50 "
                  f"{np.median(c):.0f} / p95 {np.percentile(c, 95):.0f} ms ({len(v)} calls)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
