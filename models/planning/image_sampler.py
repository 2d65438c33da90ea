"""Planar antipodal grasp candidates from a depth image (Dex-Net 2.0 style), and the geometry they need.

Pipeline, all pure numpy/OpenCV on one depth image (float32 metres, HxW, 0/NaN = no reading) and its 3x3 K:

1. :func:`fit_table_plane` - RANSAC + least squares plane through back-projected depth points;
   :func:`segment_object` - the largest connected blob of pixels higher than ``height_threshold`` above it
   (or a given mask). Both live in :mod:`models.planning.table` (re-exported here);
   :mod:`models.planning.segmentation` finds every object of a cluttered scene.
2. :func:`object_edge_pixels` - object pixels on a depth discontinuity or on the mask outline, with the outward
   image-plane normal (direction of increasing depth / leaving the object).
3. :func:`sample_image_antipodal_grasps` - pairs of edge pixels whose normals oppose within the friction cone and whose
   metric separation fits the gripper; centre = midpoint, angle = pair direction, depth = top of the object
   under the axis + a sampled offset, capped so the fingertips stay above the table.
4. :func:`jaw_check` - walks the closing line at the grasp depth on :func:`obstacle_image` (every object in view,
   denoised, table free): the contact width is the extent of the surface the open jaws would close on, and a grasp
   whose fingers would land on the object or a neighbour is infeasible.

Image grasp convention (DESIGN.md): centre (u, v) px, angle of the closing axis from +u towards +v in
[-pi/2, pi/2), depth of the grasp centre along camera z (m), width = jaw opening needed (m); the batch type is
:class:`dataset_gen.observe.views.PlanarGrasps` and pixels <-> rays go through :mod:`dataset_gen.camera` (skew
included).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from dataset_gen.analytic.wrench import DEFAULT_FRICTION
from dataset_gen.camera import back_project
from dataset_gen.gripper import GripperSpec
from dataset_gen.observe.views import PlanarGrasps
from models.planning.table import (
    Plane,
    Segmentation,
    SegmentationConfig,
    fit_table_plane,
    plane_depth,
    plane_heights,
    segment_object,
)

__all__ = [
    "ImageSamplerConfig",
    "SegmentationConfig",
    "Plane",
    "Segmentation",
    "EdgePixels",
    "fit_table_plane",
    "plane_depth",
    "plane_heights",
    "segment_object",
    "object_edge_pixels",
    "sample_image_antipodal_grasps",
    "jaw_check",
    "obstacle_image",
    "fingertip_depth_cap",
    "wrap_angle",
]


IMAGE_FRICTION_WIDENING = 1.6
"""The image sampler's friction cone is the labels' ``DEFAULT_FRICTION`` widened by this factor (0.5 -> 0.8, Dex-Net
2.0's 0.6-0.8): normals estimated from noisy depth edges scatter, so a cone as narrow as the labels' would drop
grasps the label calls good; the GQ-CNN, not the cone, decides (docs/metrics.md: the friction chain)."""


@dataclass(frozen=True)
class ImageSamplerConfig:
    """Antipodal depth-image sampler settings (defaults follow Dex-Net 2.0's image sampler).

    Attributes:
        friction: Friction coefficient defining the cone the contact normals must fall into (default
            ``DEFAULT_FRICTION * IMAGE_FRICTION_WIDENING``).
        pairing: ``ray``: each edge pixel pairs with the partner best aligned with its inward normal (near
            perpendicular grasps, like a mesh antipodal sampler's ray cast); ``uniform``: any pair in the cone.
        depth_grad_threshold: Depth change per pixel that makes an edge, m/px.
        smooth_sigma: Gaussian sigma (px) applied before differentiating.
        max_edge_pixels: Edge pixels kept (random subset) for the pair search.
        num_pairs: Antipodal pairs kept (random subset of the valid ones).
        depth_samples_per_pair: Grasp depths sampled per pair.
        min_depth_offset: Smallest grasp depth below the top of the object under the axis, m.
        max_depth_offset: Largest grasp depth below the top of the object, m.
        table_clearance: Fingertips must stay this far above the table plane, m.
        min_width: Smallest contact separation, m.
        width_margin: Contact separation must be at most ``max_opening - width_margin``, m.
        jaw_samples: Samples along the closing line in :func:`jaw_check`.
        open_margin: The jaws open to ``width + open_margin`` before descending (as the physics check does), m.
        finger_clearance: The open fingers must pass at least this far from every occupied sample, m (covers
            pixel quantisation and the simulator's convex pieces).
        obstacle_dilation: The jaw check sees the nearest surface within this many pixels (a min filter).
        approach_offset: The palm is checked swept this far back along the camera axis from the grasp (the physics
            check's ``pregrasp_offset``: the hand starts there), m; 0 checks the grasp pose only.
        palm_spacing: Spacing of the palm footprint's samples in that check, m (below a wall's thickness).
        sweep_levels: Depths at which the swept palm's column is sampled, evenly from the palm face at the grasp up
            to the palm's top at the pregrasp pose (at least those two). Walls and objects reach down through the
            lowest; a thin overhang lying wholly between two levels far off the optical axis can be missed by about
            ``offset x level spacing / depth`` (6 mm at 15 cm off-axis with 4 levels over 9 cm).
        roi_margin: Pixels around the object's bounding box searched for edges.
        denoise_px: Median filter (3 or 5 px; 0 or 1: off) applied to the jaw check's obstacle image, so that single
            noisy readings (sensor noise of a few mm) do not block the fingers.
        table_tolerance: With a table plane, pixels less than this above it are table (free space for the jaw
            check: the fingertip cap already keeps the tips ``table_clearance`` above the plane), m.
    """

    friction: float = round(DEFAULT_FRICTION * IMAGE_FRICTION_WIDENING, 6)
    pairing: Literal["ray", "uniform"] = "ray"
    depth_grad_threshold: float = 0.0025
    smooth_sigma: float = 1.0
    max_edge_pixels: int = 300
    num_pairs: int = 100
    depth_samples_per_pair: int = 2
    min_depth_offset: float = 0.008
    max_depth_offset: float = 0.035
    table_clearance: float = 0.003
    min_width: float = 0.004
    width_margin: float = 0.004
    jaw_samples: int = 64
    open_margin: float = 0.01
    finger_clearance: float = 0.004
    obstacle_dilation: int = 1
    approach_offset: float = 0.05
    palm_spacing: float = 0.004
    sweep_levels: int = 4
    roi_margin: int = 6
    denoise_px: int = 3
    table_tolerance: float = 0.004

    def __post_init__(self) -> None:
        if self.approach_offset < 0 or self.palm_spacing <= 0 or self.sweep_levels < 2:
            raise ValueError(f"sampler: approach_offset >= 0, palm_spacing > 0 and sweep_levels >= 2 (the palm face "
                             f"and the palm's top at the pregrasp pose) expected, got {self.approach_offset}, "
                             f"{self.palm_spacing}, {self.sweep_levels}")


@dataclass(frozen=True)
class EdgePixels:
    """Edge pixels of the object with their outward image-plane unit normals.

    Attributes:
        uv: (E, 2) pixel coordinates (u, v).
        normal: (E, 2) outward normal (du, dv), unit length.
        depth: (E,) depth at the pixel, m.
    """

    uv: np.ndarray
    normal: np.ndarray
    depth: np.ndarray


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Planar grasp angles modulo pi, into [-pi/2, pi/2) (a parallel-jaw grasp is symmetric under pi)."""
    return (np.asarray(angle, dtype=float) + np.pi / 2) % np.pi - np.pi / 2


def _roi(mask: np.ndarray, margin: int) -> tuple[slice, slice]:
    x, y, bw, bh = cv2.boundingRect(mask.astype(np.uint8))
    h, w = mask.shape
    return (slice(max(y - margin, 0), min(y + bh + margin, h)), slice(max(x - margin, 0), min(x + bw + margin, w)))


def object_edge_pixels(depth: np.ndarray, mask: np.ndarray, cfg: ImageSamplerConfig = ImageSamplerConfig(),
                       background_depth: float | None = None) -> EdgePixels:
    """Object pixels on a depth edge or on the mask outline, with outward normals.

    The normal is the direction of increasing smoothed depth where the depth gradient exceeds
    ``cfg.depth_grad_threshold`` (a silhouette: the background lies farther away), else the outward normal of the
    smoothed mask (an object meeting the table without a depth step).

    Args:
        depth: (H, W) depth, m (0/NaN = no reading, filled with ``background_depth`` before differentiating).
        mask: (H, W) bool object mask (non-empty).
        cfg: Sampler settings.
        background_depth: Depth given to missing readings (default: the largest valid depth near the object).

    Returns:
        Edge pixels in full-image coordinates.
    """
    rs, cs = _roi(mask, cfg.roi_margin + 3)
    d = np.asarray(depth[rs, cs], dtype=np.float32)
    m = mask[rs, cs]
    valid = np.isfinite(d) & (d > 0)
    fill = background_depth if background_depth is not None else (float(d[valid].max()) if valid.any() else 1.0)
    d = np.where(valid, d, np.float32(fill))
    if cfg.smooth_sigma > 0:
        d = cv2.GaussianBlur(d, (0, 0), cfg.smooth_sigma)
    gu = cv2.Sobel(d, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gv = cv2.Sobel(d, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    mf = cv2.GaussianBlur(m.astype(np.float32), (0, 0), 1.0)
    mu = -cv2.Sobel(mf, cv2.CV_32F, 1, 0, ksize=3)
    mv = -cv2.Sobel(mf, cv2.CV_32F, 0, 1, ksize=3)
    gmag = np.hypot(gu, gv)
    interior = cv2.erode(m.astype(np.uint8), np.ones((3, 3), np.uint8), borderValue=0).astype(bool)
    outline = m & ~interior
    steep = gmag > cfg.depth_grad_threshold
    edge = m & (steep | outline)
    use_depth = steep & edge
    nu = np.where(use_depth, gu, mu)
    nv = np.where(use_depth, gv, mv)
    nn = np.hypot(nu, nv)
    edge &= nn > 1e-9
    vv, uu = np.nonzero(edge)
    normal = np.stack([nu[vv, uu], nv[vv, uu]], axis=1) / nn[vv, uu, None]
    return EdgePixels(uv=np.stack([uu + cs.start, vv + rs.start], axis=1).astype(float), normal=normal.astype(float),
                      depth=np.asarray(depth[vv + rs.start, uu + cs.start], dtype=float))


def _sample_line(img: np.ndarray, u: np.ndarray, v: np.ndarray, fill: float) -> np.ndarray:
    """Nearest-pixel lookup of ``img`` at float coordinates (any shape); ``fill`` outside the image."""
    h, w = img.shape
    ru, rv = np.rint(u), np.rint(v)
    inside = (ru >= 0) & (ru <= w - 1) & (rv >= 0) & (rv <= h - 1)  # NaN and inf are outside
    ui = np.where(inside, ru, 0).astype(np.intp)  # one gather, then the fill: no boolean indexing (about 2x)
    vi = np.where(inside, rv, 0).astype(np.intp)
    if img.flags.c_contiguous:  # a flat take (no copy of the image)
        vi *= w
        vi += ui
        vals = img.reshape(-1).take(vi)
    else:
        vals = img[vi, ui]
    return np.where(inside, vals.astype(float), fill)


def _metric_to_pixels(dx: np.ndarray, dy: np.ndarray, z: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel offsets (du, dv) of camera-frame offsets (dx, dy) m in a plane at depth z m (skew included)."""
    return dx * K[0, 0] / z + dy * K[0, 1] / z, dy * K[1, 1] / z


def obstacle_image(depth: np.ndarray, K: np.ndarray, cfg: ImageSamplerConfig = ImageSamplerConfig(),
                   plane: Plane | None = None) -> np.ndarray:
    """(H, W) float32 depth of everything the fingers may hit, m (inf = free): every object in view, not the table.

    Missing readings are free; the image is median-filtered (``cfg.denoise_px``) and, with a plane, pixels less than
    ``cfg.table_tolerance`` above it are free (the table is kept clear by :func:`fingertip_depth_cap` instead).
    """
    d = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
    if cfg.denoise_px in (3, 5):
        d = np.where(d > 0, cv2.medianBlur(d, cfg.denoise_px), np.float32(0.0))
    if plane is not None:
        with np.errstate(invalid="ignore"):
            d = np.where(plane_heights(d, K, plane) >= cfg.table_tolerance, d, np.float32(0.0))
    return np.where(d > 0, d, np.float32(np.inf))


def jaw_check(depth: np.ndarray, K: np.ndarray, grasps: PlanarGrasps, gripper: GripperSpec,
              cfg: ImageSamplerConfig = ImageSamplerConfig(), plane: Plane | None = None,
              obstacles: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Contact width and feasibility of planar grasps by walking the closing line at the grasp depth.

    A pixel is *occupied* when its surface lies closer to the camera than the fingertips
    (``depth_img < depth + gripper.tip_z``). Every pixel of the image counts (neighbouring objects too, not only the
    target's mask), on :func:`obstacle_image` (denoised; table pixels free when the plane is given). Along three
    lines (the centre line and the two finger edges, ``+-finger_width/2``) across the full open span plus a finger
    thickness, the occupied extent must lie inside the open jaws (else a finger lands on the object) and the centre
    line must meet the surface on both sides of the grasp centre (to one sample: the centre lies between the
    contacts, as an antipodal pair's midpoint does; CEM's samples may drift off it). No surface may lie in the palm's
    column from the grasp back to the pregrasp pose (``approach_offset``; :func:`_palm_sweep_hits`).

    Args:
        depth: (H, W) depth image, m (0/NaN = no reading, treated as free).
        K: (3, 3) intrinsics.
        grasps: N planar grasps.
        gripper: Gripper (max_opening, tip_z, finger_width, finger_thickness).
        cfg: ``jaw_samples``, ``width_margin``, ``denoise_px``, ``table_tolerance``.
        plane: Table plane (optional): its pixels are free space.
        obstacles: A precomputed ``obstacle_image(depth, K, cfg, plane)`` (skips recomputing it).

    Returns:
        width: (N,) the jaw width the grasp needs, m (NaN where infeasible): the symmetric contact width on the
            centre line, raised where needed so that the opening ``width + open_margin`` passes
            ``finger_clearance`` from every (dilated) occupied sample of the finger footprint; infeasible if that
            opening exceeds ``max_opening``.
        feasible: (N,) bool.
    """
    n = len(grasps)
    if n == 0:
        return np.zeros(0), np.zeros(0, dtype=bool)
    raw = obstacle_image(depth, K, cfg, plane) if obstacles is None else obstacles
    img = raw
    if cfg.obstacle_dilation > 0:  # nearest surface within r px: obstacles grow by r px in every direction
        k = 2 * cfg.obstacle_dilation + 1
        img = cv2.erode(raw, np.ones((k, k), np.uint8), borderType=cv2.BORDER_REPLICATE)
    half = gripper.max_opening / 2 + gripper.finger_thickness
    s = np.linspace(-half, half, cfg.jaw_samples)  # (S,) along the closing axis, m
    t = np.array([0.0, -gripper.finger_width / 2, gripper.finger_width / 2])  # (L,) across it, m
    z = grasps.depth[:, None, None]
    ca, sa = np.cos(grasps.angle)[:, None, None], np.sin(grasps.angle)[:, None, None]
    # metric offsets at the grasp depth -> pixels
    du, dv = _metric_to_pixels(s[None, None, :] * ca - t[None, :, None] * sa,
                               s[None, None, :] * sa + t[None, :, None] * ca, z, K)
    look = _sample_line(img, grasps.u[:, None, None] + du, grasps.v[:, None, None] + dv, np.inf)
    occupied = look < (z + gripper.tip_z)  # (N, L, S)
    s_b = np.broadcast_to(s, occupied.shape)
    lo = np.where(occupied, s_b, np.inf).min(axis=(1, 2))
    hi = np.where(occupied, s_b, -np.inf).max(axis=(1, 2))
    centre_hit = occupied[:, 0, :].any(axis=1)  # (with hit0 below: the undilated line, same up to the dilation)
    open_half = gripper.max_opening / 2 - cfg.width_margin / 2
    feasible = centre_hit & (lo > -open_half) & (hi < open_half)
    step = s[1] - s[0]
    # the contact width from the undilated centre line
    hit0 = _sample_line(raw, grasps.u[:, None] + du[:, 0], grasps.v[:, None] + dv[:, 0], np.inf) < z[:, 0] + \
        gripper.tip_z
    c_lo = np.where(hit0, s_b[:, 0], np.inf).min(axis=1)
    c_hi = np.where(hit0, s_b[:, 0], -np.inf).max(axis=1)
    contact = 2 * np.maximum(np.abs(c_lo), np.abs(c_hi)) + step  # symmetric contact width on the centre line
    feasible &= (c_lo <= step) & (c_hi >= -step)  # the centre lies between the contacts (to a sample), not beside them
    clear = 2 * np.maximum(np.abs(lo), np.abs(hi)) + step  # opening that clears the whole finger footprint
    width = np.maximum(contact, clear + 2 * cfg.finger_clearance - cfg.open_margin)
    feasible &= width + cfg.open_margin <= gripper.max_opening + 1e-9
    sel = np.flatnonzero(feasible)  # the sweep costs ~12 us a grasp: only for those the lines let through
    feasible[sel] = ~_palm_sweep_hits(img, K, grasps[sel], gripper, cfg)
    width = np.where(feasible, width, np.nan)
    return np.minimum(width, gripper.max_opening), feasible


def _palm_sweep_hits(img: np.ndarray, K: np.ndarray, grasps: PlanarGrasps, gripper: GripperSpec,
                     cfg: ImageSamplerConfig) -> np.ndarray:
    """(N,) bool: the palm, swept from the grasp back ``approach_offset`` along the camera axis, meets a surface.

    The palm's column (its footprint grown by ``finger_clearance``, from the palm face at the grasp up to the
    palm's top at the pregrasp pose) is sampled every ``palm_spacing`` across and at ``sweep_levels`` depths; a
    column point at depth ``zeta`` is blocked when its pixel sees a surface nearer than ``zeta + finger_clearance``
    (the point is inside something, or hidden: not known to be free). Each point is projected from its own depth
    (``dataset_gen.camera.project``'s pinhole, skew included), so that a wall beside the object cannot slip out of
    the footprint by perspective or by the camera's tilt. Arithmetic in float32; the loop is compiled with numba
    and stops at a grasp's first blocked point (about 12 us for a grasp that reaches every level, against about
    49 us for :func:`_palm_sweep_hits_numpy`, the same test as array operations, which the tests compare it with;
    ``bench/bench_palm_sweep.py``). The first call compiles the loop (a few seconds) or loads it from numba's cache.
    """
    if len(grasps) == 0:
        return np.zeros(0, dtype=bool)
    a = _palm_sweep_args(img, K, grasps, gripper, cfg)
    return _compiled_palm_sweep()(*a)


def _palm_sweep_args(img: np.ndarray, K: np.ndarray, grasps: PlanarGrasps, gripper: GripperSpec,
                     cfg: ImageSamplerConfig) -> tuple:
    """The arrays both palm sweeps read: image, grid, each grasp's centre, angle and palm face, levels, K."""
    ext, _ = gripper.collision_boxes()
    half_x, half_y = ext[2, 0] / 2 + cfg.finger_clearance, ext[2, 1] / 2 + cfg.finger_clearance
    f = np.float32
    sx = np.linspace(-half_x, half_x, int(np.ceil(2 * half_x / cfg.palm_spacing)) + 1, dtype=f)
    sy = np.linspace(-half_y, half_y, int(np.ceil(2 * half_y / cfg.palm_spacing)) + 1, dtype=f)
    rx, ry = back_project(grasps.u, grasps.v, K)
    cx, cy = f(rx * grasps.depth), f(ry * grasps.depth)  # (N,) grasp centre, camera frame, m
    ca, sa = f(np.cos(grasps.angle)), f(np.sin(grasps.angle))
    face = np.asarray(grasps.depth + gripper.palm_z, dtype=np.float64)  # (N,) the palm face at the grasp, m
    rises = np.linspace(0.0, gripper.palm_depth + cfg.approach_offset, cfg.sweep_levels)
    k = np.array([K[0, 0], K[0, 1], K[1, 1], K[0, 2], K[1, 2]], dtype=f)
    return (np.ascontiguousarray(img, dtype=f), sx, sy, cx, cy, ca, sa, face, rises, k, f(cfg.finger_clearance))


def _palm_sweep_hits_numpy(img: np.ndarray, K: np.ndarray, grasps: PlanarGrasps, gripper: GripperSpec,
                           cfg: ImageSamplerConfig) -> np.ndarray:
    """:func:`_palm_sweep_hits` as array operations, level by level for the grasps still clear (the reference)."""
    img, sx, sy, cx, cy, ca, sa, face, rises, k, clear = _palm_sweep_args(img, K, grasps, gripper, cfg)
    c3 = [x[:, None, None] for x in (cx, cy, ca, sa)]
    px = c3[0] + sx[None, None, :] * c3[2] - sy[None, :, None] * c3[3]  # (N, Y, X) column x, y, camera frame, m
    py = c3[1] + sx[None, None, :] * c3[3] + sy[None, :, None] * c3[2]
    ax, ay = k[0] * px + k[1] * py, k[2] * py  # (u - cx, v - cy) times depth
    hit = np.zeros(len(cx), dtype=bool)
    for rise in rises:
        live = np.flatnonzero(~hit)
        if not len(live):
            break
        zeta = np.float32(np.maximum(face[live] - rise, 1e-3))[:, None, None]  # nearer the camera as the palm rises
        look = _sample_line(img, ax[live] / zeta + k[3], ay[live] / zeta + k[4], np.inf)
        hit[live] = (look < zeta + clear).any(axis=(1, 2))
    return hit


@functools.cache
def _compiled_palm_sweep():
    import numba  # deferred: numba (heavy, JIT-compiled on first use, then loaded from its cache)

    return numba.njit(cache=True, nogil=True)(_palm_sweep_loop)


def _palm_sweep_loop(img, sx, sy, cx, cy, ca, sa, face, rises, k, clear):  # pragma: no cover (run compiled)
    """The loop of :func:`_palm_sweep_hits`: float32 in the order of the array version, nearest pixel rounded
    half to even (``np.rint``), a grasp's first blocked point ends its test."""
    h, w = img.shape
    n = cx.shape[0]
    hit = np.zeros(n, dtype=np.bool_)
    wmax, hmax = np.float32(w - 1), np.float32(h - 1)
    for g in range(n):
        blocked = False
        for level in range(rises.shape[0]):
            zeta = np.float32(max(face[g] - rises[level], 1e-3))
            limit = zeta + clear
            for j in range(sy.shape[0]):
                for i in range(sx.shape[0]):
                    px = cx[g] + sx[i] * ca[g] - sy[j] * sa[g]
                    py = cy[g] + sx[i] * sa[g] + sy[j] * ca[g]
                    u = np.rint((k[0] * px + k[1] * py) / zeta + k[3])
                    v = np.rint((k[2] * py) / zeta + k[4])
                    if u >= 0 and u <= wmax and v >= 0 and v <= hmax and img[int(v), int(u)] < limit:
                        blocked = True
                        break
                if blocked:
                    break
            if blocked:
                break
        hit[g] = blocked
    return hit


def _pair_matrix(edges: EdgePixels, K: np.ndarray, gripper: GripperSpec, cfg: ImageSamplerConfig
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(E, E) alignment ``-n_i . a_ij`` (-inf where (i, j) is no antipodal pair), axes (E, E, 2), widths (E, E) m.

    (i, j) is a pair when both normals lie in the friction cone about the axis ``a_ij`` from i to j
    (``-n_i . a >= cos(atan(mu))`` and ``n_j . a >= cos(atan(mu))``, normals outward) and the metric separation
    (at the contacts' mean depth) lies in ``[min_width, max_opening - width_margin]``.
    """
    uv, nrm, z = (np.asarray(a, dtype=np.float32) for a in (edges.uv, edges.normal, edges.depth))  # float32: 2x faster
    du = uv[None, :, 0] - uv[:, None, 0]  # (E, E): from i to j
    dv = uv[None, :, 1] - uv[:, None, 1]
    dist = np.maximum(np.hypot(du, dv), np.float32(1e-9))
    au, av = du / dist, dv / dist
    cos_cone = np.float32(np.cos(np.arctan(cfg.friction)))
    align_i = -(au * nrm[:, None, 0] + av * nrm[:, None, 1])
    ok = (align_i >= cos_cone) & (au * nrm[None, :, 0] + av * nrm[None, :, 1] >= cos_cone) & (dist > 1.0)
    dy = dv / np.float32(K[1, 1])
    width = np.hypot((du - np.float32(K[0, 1]) * dy) / np.float32(K[0, 0]), dy) * (0.5 * (z[:, None] + z[None, :]))
    ok &= (width >= cfg.min_width) & (width <= gripper.max_opening - cfg.width_margin)
    return np.where(ok, align_i, -np.inf), np.stack([au, av], axis=-1), width


def _pairs_ray(edges: EdgePixels, K: np.ndarray, gripper: GripperSpec, cfg: ImageSamplerConfig
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For each edge pixel, the antipodal partner best aligned with its inward normal (a ray cast across the
    object, as mesh antipodal samplers do); each unordered pair once."""
    score, axis, width = _pair_matrix(edges, K, gripper, cfg)
    j = np.argmax(score, axis=1)
    i = np.flatnonzero(np.isfinite(score[np.arange(len(j)), j]))
    j = j[i]
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    _, first = np.unique(lo * len(edges.uv) + hi, return_index=True)
    i, j = lo[first], hi[first]
    return i, j, axis[i, j].astype(float), width[i, j].astype(float)


def _pairs_uniform(edges: EdgePixels, K: np.ndarray, gripper: GripperSpec, cfg: ImageSamplerConfig
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every antipodal pair (i < j), as Dex-Net 2.0's image sampler draws them uniformly."""
    score, axis, width = _pair_matrix(edges, K, gripper, cfg)
    i, j = np.nonzero(np.isfinite(np.triu(score, k=1)))
    return i, j, axis[i, j].astype(float), width[i, j].astype(float)


_PAIRINGS = {"ray": _pairs_ray, "uniform": _pairs_uniform}


def sample_image_antipodal_grasps(depth: np.ndarray, K: np.ndarray, mask: np.ndarray, gripper: GripperSpec,
                                  rng: np.random.Generator, cfg: ImageSamplerConfig = ImageSamplerConfig(),
                                  plane: Plane | None = None, obstacles: np.ndarray | None = None) -> PlanarGrasps:
    """Antipodal planar grasp candidates on the object's depth edges.

    Args:
        depth: (H, W) depth image, m (0/NaN = no reading).
        K: (3, 3) intrinsics.
        mask: (H, W) bool object mask.
        gripper: Gripper (max_opening bounds the contact separation).
        rng: Random generator (edge subset, pair subset, depth offsets).
        cfg: Sampler settings.
        plane: Table plane; when given, grasp depths are capped so the fingertips stay above it.
        obstacles: A precomputed ``obstacle_image(depth, K, cfg, plane)`` for the jaw check (every object in view).

    Returns:
        Candidates that passed the friction-cone, width, table and jaw checks (possibly none).
    """
    empty = PlanarGrasps.empty()
    if not mask.any():
        return empty
    bg = None
    if plane is not None:  # missing readings near the object are treated as table (the deepest bbox corner)
        x, y, w, h = cv2.boundingRect(mask.astype(np.uint8))
        corners = np.array([[x, y], [x + w, y], [x, y + h], [x + w, y + h]], dtype=float)
        rays = np.stack([*back_project(corners[:, 0], corners[:, 1], K), np.ones(4)], 1)
        bg = float(np.max(plane_depth(plane, rays)))
        bg = bg if np.isfinite(bg) else None
    edges = object_edge_pixels(depth, mask, cfg, background_depth=bg)
    e = len(edges.uv)
    if e < 2:
        return empty
    if e > cfg.max_edge_pixels:
        keep = rng.choice(e, size=cfg.max_edge_pixels, replace=False)
        edges = EdgePixels(edges.uv[keep], edges.normal[keep], edges.depth[keep])
        e = cfg.max_edge_pixels
    i, j, axis, width = _PAIRINGS[cfg.pairing](edges, K, gripper, cfg)
    if len(i) == 0:
        return empty
    if len(i) > cfg.num_pairs:
        keep = rng.choice(len(i), size=cfg.num_pairs, replace=False)
        i, j, axis, width = i[keep], j[keep], axis[keep], width[keep]
    p0, p1 = edges.uv[i], edges.uv[j]
    centre = 0.5 * (p0 + p1)
    angle = wrap_angle(np.arctan2(axis[:, 1], axis[:, 0]))
    # top of the object under the closing axis (smallest valid depth along the contact segment)
    f = np.linspace(0.0, 1.0, 16)
    lu = p0[:, None, 0] + f[None] * (p1 - p0)[:, None, 0]
    lv = p0[:, None, 1] + f[None] * (p1 - p0)[:, None, 1]
    line = _sample_line(depth, lu, lv, np.inf)  # (looked up at the samples only: no full-image copies per object)
    line = np.where(np.isfinite(line) & (line > 0) & (_sample_line(mask, lu, lv, 0.0) > 0), line, np.inf)
    top = np.minimum(line.min(axis=1), np.minimum(edges.depth[i], edges.depth[j]))
    k = cfg.depth_samples_per_pair
    rep = np.repeat(np.arange(len(i)), k)
    offs = rng.uniform(cfg.min_depth_offset, cfg.max_depth_offset, size=len(rep))
    g_depth = top[rep] + offs
    keep = np.isfinite(g_depth)
    if plane is not None:
        cap = fingertip_depth_cap(centre[rep], angle[rep], K, plane, gripper, cfg)
        keep &= cap > top[rep] + cfg.table_clearance
        g_depth = np.minimum(g_depth, cap)
    grasps = PlanarGrasps(u=centre[rep, 0], v=centre[rep, 1], angle=angle[rep], depth=g_depth, width=width[rep])
    grasps = grasps[np.nonzero(keep)[0]]
    jaw_width, feasible = jaw_check(depth, K, grasps, gripper, cfg, plane=plane, obstacles=obstacles)
    return grasps[np.nonzero(feasible)[0]].replace(width=jaw_width[feasible])


def fingertip_depth_cap(centre: np.ndarray, angle: np.ndarray, K: np.ndarray, plane: Plane,
                         gripper: GripperSpec, cfg: ImageSamplerConfig) -> np.ndarray:
    """Largest grasp depth that keeps both fingertips ``table_clearance`` above the plane, (N,) m.

    The grasp centre moves along its pixel ray ``r`` (centre = depth * r); the fingertips sit ``tip_z`` beyond it
    along camera z (the planar approach) and ``+-max_opening/2`` along the closing axis ``a``. A tip's height
    ``depth * (n.r) + offset +- (w/2)(n.a) + tip_z n_z`` is linear in depth, so the cap is solved exactly.
    """
    ray = np.stack([*back_project(centre[:, 0], centre[:, 1], K), np.ones(len(centre))], axis=1)
    axis = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=1)
    n = plane.normal
    slope = ray @ n  # < 0 when the ray meets the table in front of the camera
    lateral = np.abs(axis @ n) * gripper.max_opening / 2
    rest = plane.offset - lateral + gripper.tip_z * n[2] - cfg.table_clearance
    with np.errstate(divide="ignore", invalid="ignore"):
        cap = rest / -slope
    return np.where(slope < 0, cap, np.inf)
