"""The planar jaw check's palm test: ``python bench/bench_palm_sweep.py [--grasps N] [--repeats R]``.

Renders a 3 x 12 x 4 cm box on a table (640 x 480, fx = fy = 525, 0.6 m straight above) and times, in the same
process, the palm test of :func:`models.planning.image_sampler.jaw_check` on ``--grasps`` grasps spread over the
box (random centres and angles): the swept-column test (``_palm_sweep_hits``: 4 mm samples over the palm's footprint
grown by 4 mm, 4 depths from the palm face to the pregrasp top; compiled, and as array operations) against the test
it replaced (13 x 5 samples of the bare footprint projected at the grasp depth, kept here as the baseline), and the
whole ``jaw_check``; and the nearest-pixel lookup every jaw and palm test reads the image with (``_sample_line``:
one gather of clipped indices) against the boolean-indexed lookup it replaced. Prints ms per call (the minimum of
``--repeats``), us per grasp and the ratio.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable, Sequence

import cv2
import numpy as np
import trimesh

from dataset_gen.gripper import GripperSpec, make_gripper
from dataset_gen.observe.render import CameraConfig, render_depth, sphere_view
from dataset_gen.observe.views import PlanarGrasps
from models.planning import image_sampler as sampler


def footprint_13x5(img: np.ndarray, K: np.ndarray, grasps: PlanarGrasps, gripper: GripperSpec,
                   cfg: sampler.ImageSamplerConfig) -> np.ndarray:
    """The palm test before 2026-12-24 (the baseline): 13 x 5 samples of the footprint at the grasp depth."""
    ext, _ = gripper.collision_boxes()
    sx = np.linspace(-ext[2, 0] / 2, ext[2, 0] / 2, 13)
    sy = np.linspace(-ext[2, 1] / 2, ext[2, 1] / 2, 5)
    z = grasps.depth[:, None, None]
    ca, sa = np.cos(grasps.angle)[:, None, None], np.sin(grasps.angle)[:, None, None]
    du = (sx[None, None, :] * ca - sy[None, :, None] * sa) * K[0, 0] / z
    dv = (sx[None, None, :] * sa + sy[None, :, None] * ca) * K[1, 1] / z
    h, w = img.shape
    ui, vi = np.rint(grasps.u[:, None, None] + du).astype(int), np.rint(grasps.v[:, None, None] + dv).astype(int)
    inside = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    look = np.where(inside, img[np.clip(vi, 0, h - 1), np.clip(ui, 0, w - 1)], np.inf)
    return (look < z + gripper.palm_z + cfg.finger_clearance).any(axis=(1, 2))


def lookup_boolean_indexed(img: np.ndarray, u: np.ndarray, v: np.ndarray, fill: float) -> np.ndarray:
    """``_sample_line`` before 2026-12-24 (the baseline): the pixels inside the image gathered by a boolean index."""
    h, w = img.shape
    ui, vi = np.rint(u).astype(np.int64), np.rint(v).astype(np.int64)
    inside = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    out = np.full(u.shape, fill, dtype=float)
    out[inside] = img[vi[inside], ui[inside]]
    return out


def scene(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, PlanarGrasps]:
    """The rendered box, its intrinsics and ``n`` grasps on it (1 cm below its top)."""
    cam = CameraConfig(width=640, height=480, fx=525.0, fy=525.0)
    box = trimesh.creation.box(extents=(0.03, 0.12, 0.04))
    box.apply_translation((0, 0, 0.02))
    camera = cam.camera(sphere_view(0.6, 0.0, 0.0, 0.0))
    depth, seg = render_depth([(box, 2)], camera)
    vv, uu = np.nonzero(seg == 2)
    i = rng.integers(0, len(uu), n)
    g = PlanarGrasps(u=uu[i].astype(float), v=vv[i].astype(float), angle=rng.uniform(-math.pi / 2, math.pi / 2, n),
                     depth=depth[vv[i], uu[i]].astype(float) + 0.01, width=np.full(n, np.nan))
    return depth, camera.K, g


def best_ms(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * min(times)


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--grasps", type=int, default=350, help="grasps per call (a plan's candidates and CEM samples)")
    p.add_argument("--repeats", type=int, default=20, help="calls timed; the minimum is printed")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    gripper, cfg = make_gripper("panda"), sampler.ImageSamplerConfig()
    depth, K, grasps = scene(args.grasps, np.random.default_rng(0))
    raw = sampler.obstacle_image(depth, K, cfg)
    img = cv2.erode(raw, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    old = best_ms(lambda: footprint_13x5(img, K, grasps, gripper, cfg), args.repeats)
    new = best_ms(lambda: sampler._palm_sweep_hits(img, K, grasps, gripper, cfg), args.repeats)
    arr = best_ms(lambda: sampler._palm_sweep_hits_numpy(img, K, grasps, gripper, cfg), args.repeats)
    whole = best_ms(lambda: sampler.jaw_check(depth, K, grasps, gripper, cfg, obstacles=raw), args.repeats)
    n = args.grasps
    rng = np.random.default_rng(1)  # a jaw check's (N, 3 lines, 64 samples) lookup, some samples off the image
    u, v = rng.uniform(-20, 660, (n, 3, 64)), rng.uniform(-20, 500, (n, 3, 64))
    if not np.array_equal(sampler._sample_line(img, u, v, np.inf), lookup_boolean_indexed(img, u, v, np.inf)):
        raise SystemExit("bench_palm_sweep: _sample_line differs from the boolean-indexed lookup")
    look_old = best_ms(lambda: lookup_boolean_indexed(img, u, v, np.inf), args.repeats)
    look_new = best_ms(lambda: sampler._sample_line(img, u, v, np.inf), args.repeats)
    print(f"palm test, {n} grasps, min of {args.repeats} calls, same process:")
    print(f"  13 x 5 at the grasp depth (baseline): {old:7.2f} ms  ({1000 * old / n:6.1f} us / grasp)")
    print(f"  swept column, array operations:       {arr:7.2f} ms  ({1000 * arr / n:6.1f} us / grasp)  "
          f"x{arr / max(old, 1e-9):.1f}")
    print(f"  swept column, compiled (jaw_check's): {new:7.2f} ms  ({1000 * new / n:6.1f} us / grasp)  "
          f"x{new / max(old, 1e-9):.1f}; compiled / array operations x{new / max(arr, 1e-9):.2f}")
    print(f"  whole jaw_check (the sweep only for grasps its line checks pass): {whole:7.2f} ms")
    print(f"nearest-pixel lookup, {n} x 3 x 64 samples: boolean-indexed (baseline) {look_old:6.2f} ms, "
          f"flat gather (_sample_line) {look_new:6.2f} ms  x{look_new / max(look_old, 1e-9):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
