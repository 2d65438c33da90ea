"""A scene model for planning without a mask: the support surface, containers, the robot / border, the objects.

Planning stage 1 when no mask, ROI or workspace is given (:func:`models.planning.segmentation.segment_objects` is
used otherwise). Pure numpy / OpenCV on one depth image (float32 metres along camera z, (H, W), 0 = no reading) and
its 3x3 K; camera frame OpenCV (x right, y down, z forward), metres. Every pixel gets one :class:`SceneClass`:

- ``SUPPORT``: the table, tray or bin floor the objects stand on: the dominant RANSAC plane among those whose normal
  lies within ``max_tilt_deg`` of the camera-frame ``up`` (the gravity prior), or the given ``table`` plane; pixels
  within ``height_threshold`` of it. ``BELOW``: pixels below it (the floor beyond a table's edge, outside a bin).
- ``CONTAINER``: bin and tray walls. A component above the support whose footprint on the support plane (its
  pixels' feet, rasterised at ``cell`` m) encloses at least ``container_min_area`` m^2, whose outline rises at least
  ``container_min_rim`` m and whose inside lies lower than its rim is a container: its pixels whose feet lie within
  ``wall_band`` m of the footprint's outline and at least half the rim's height are wall, and so is the surface that
  continues them inwards without a height step (a tray's sloped wall) unless it turns level there (an object's top
  leaning on the slope; :mod:`models.planning.containers`); what else is inside is split off as objects.
  When the container's floor lies above the support (a bin on a table), the support is refitted to the floor once
  (the container found below is kept there).
- ``ROBOT``: structure that is not graspable: pixels more than ``max_object_height`` above the support (coming
  towards the camera), and the parts of components touching the image border (``border_px``), split from what they
  touch at depth jumps of ``robot_split_jump`` m (an arm reaching in; an object cut by the frame); not with
  ``SegmentationConfig(drop_border=False)``.
- ``OBJECT``: the remaining components of at least ``min_object_pixels`` px standing on the support (inside the
  container when there is one). ``OTHER``: above the support but no target (too small, outside the container).
- ``UNKNOWN``: no reading.

Containers, walls, the robot and ``OTHER`` are never grasp targets but are obstacles for the fingers. For the finger
clearance, holes are not free: :func:`fill_unknown` fills every hole (missing pixels not connected to the image
border, which are out of range) at the highest surface on its boundary, so a shadow beside an object is as high as
the object; for the GQ-CNN crops every missing pixel is inpainted (:func:`dataset_gen.observe.crop.inpaint_depth`).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import cv2
import numpy as np

from dataset_gen.camera import back_project
from dataset_gen.observe.noise import depth_edges
from models.planning.containers import container_walls, plane_basis
from models.planning.table import Plane, SegmentationConfig, plane_heights
from models.planning.types import PlanningError

__all__ = ["SceneClass", "SceneModelConfig", "SceneModel", "fit_support_plane", "fill_unknown", "inpaint_holes",
           "build_scene_model", "plane_basis", "cloud_image"]


class SceneClass(IntEnum):
    """What a pixel is (:class:`SceneModel` ``classes``)."""

    UNKNOWN = 0
    SUPPORT = 1
    BELOW = 2
    OBJECT = 3
    CONTAINER = 4
    ROBOT = 5
    OTHER = 6


@dataclass(frozen=True)
class SceneModelConfig:
    """Scene model settings (lengths in metres, camera frame).

    Attributes:
        enabled: Use the scene model when no mask, ROI or workspace is given (off: the plain table segmentation).
        up: Camera-frame direction of "up" (against gravity), e.g. from the robot's calibration; None: the prior
            ``(0, -1, -1) / sqrt(2)`` (a camera looking down at the scene, overhead to 45 degrees from level).
        max_tilt_deg: Support plane normals further than this from ``up`` are no support (walls, furniture sides).
        table: A known support plane ``(nx, ny, nz, offset)``: ``n . p + offset = 0`` in the camera frame (the
            table pose); no plane is fitted then.
        height_threshold: Pixels higher than this above the support stand on it, m (None: the segmentation's).
        max_object_height: Pixels higher than this above the support are robot, not objects, m.
        border_px: Components with a pixel this close to the image border are border structure (robot), px.
        robot_split_jump: Border components are cut at depth jumps larger than this, m; the parts not touching the
            border are objects again.
        cell: Footprint raster cell on the support plane, m.
        container_min_area: Smallest footprint a container encloses, m^2 (a 22 x 22 cm bin: bowls stay objects).
        container_min_rim: Its outline must rise at least this above the support, m (a tray's lip).
        container_min_low: At least this fraction of the inside (beyond ``wall_band``) lies lower than half the rim.
        wall_band: Feet within this of the footprint's outline are wall, m.
        refit_floor: Refit the support to a container's floor when it lies above the support (the fitted or given
            one: a bin standing on a known table).
        inpaint_crops: Inpaint missing pixels of the GQ-CNN crops.
    """

    enabled: bool = True
    up: tuple[float, float, float] | None = None
    max_tilt_deg: float = 60.0
    table: tuple[float, float, float, float] | None = None
    height_threshold: float | None = None
    max_object_height: float = 0.35
    border_px: int = 2
    robot_split_jump: float = 0.02
    cell: float = 0.004
    container_min_area: float = 0.05
    container_min_rim: float = 0.015
    container_min_low: float = 0.3
    wall_band: float = 0.025
    refit_floor: bool = True
    inpaint_crops: bool = True

    def __post_init__(self) -> None:
        if self.up is not None and (len(self.up) != 3 or not np.all(np.isfinite(self.up))
                                    or np.linalg.norm(self.up) < 1e-9):
            raise PlanningError(f"scene.up: expected a non-zero finite 3-vector, got {self.up}")
        if self.table is not None and (len(self.table) != 4 or not np.all(np.isfinite(self.table))
                                       or np.linalg.norm(self.table[:3]) < 1e-9):
            raise PlanningError(f"scene.table: expected (nx, ny, nz, offset) with a non-zero normal, got {self.table}")
        if not 0 < self.max_tilt_deg <= 90:
            raise PlanningError(f"scene.max_tilt_deg: expected (0, 90], got {self.max_tilt_deg}")
        if min(self.cell, self.wall_band, self.container_min_area, self.max_object_height) <= 0:
            raise PlanningError("scene: cell, wall_band, container_min_area and max_object_height must be > 0")

    def up_vector(self) -> np.ndarray:
        """(3,) unit camera-frame up."""
        u = np.asarray(self.up if self.up is not None else (0.0, -1.0, -1.0), dtype=float)
        return u / np.linalg.norm(u)

    def table_plane(self) -> Plane | None:
        """The given support plane (normal towards the camera), or None."""
        if self.table is None:
            return None
        n, off = np.asarray(self.table[:3], dtype=float), float(self.table[3])
        s = np.linalg.norm(n)
        n, off = n / s, off / s
        if off < 0:
            n, off = -n, -off
        return Plane(normal=n, offset=off, inlier_fraction=float("nan"))


@dataclass(frozen=True)
class SceneModel:
    """One depth image explained (see the module docstring).

    Attributes:
        classes: (H, W) uint8 :class:`SceneClass` of every pixel.
        labels: (H, W) int32 objects, 0 = none, i + 1 = object i (largest first).
        areas: (N,) int pixel count of each object.
        support: The support plane (camera frame; None: none found, and nothing is classified).
        depth: (H, W) float32 the depth it was built on, m (0 = no reading).
        filled: (H, W) float32 depth with holes filled for the planar finger clearance (:func:`fill_unknown`), m.
        heights: (H, W) float32 height above the support, m (NaN where no reading or no support).
        containers: How many containers were found.
        dropped_border: How many border (robot) components were dropped.
    """

    classes: np.ndarray
    labels: np.ndarray
    areas: np.ndarray
    support: Plane | None
    depth: np.ndarray
    filled: np.ndarray
    heights: np.ndarray
    containers: int = 0
    dropped_border: int = 0

    def mask_of(self, *kinds: SceneClass) -> np.ndarray:
        """(H, W) bool: pixels of any of these classes."""
        table = np.zeros(256, dtype=bool)
        table[[int(k) for k in kinds]] = True
        return table[self.classes]

    def surface(self) -> np.ndarray:
        """(H, W) float32 depth with holes inpainted (:func:`inpaint_holes`), m: what the 6-DoF shadow test reads
        (the space behind the continued surface is occupied). Filling holes at their highest boundary there left 4
        of 6 seeds without a clear 6-DoF grasp on the real white_bowl capture (1 of 6 without the scene model)."""
        return inpaint_holes(self.depth)

    @property
    def structure(self) -> np.ndarray:
        """(H, W) bool: obstacles that are no target (container, robot, other)."""
        return self.mask_of(SceneClass.CONTAINER, SceneClass.ROBOT, SceneClass.OTHER)


def fit_support_plane(points: np.ndarray, rng: np.random.Generator, seg: SegmentationConfig,
                      cfg: SceneModelConfig) -> Plane | None:
    """The support plane through camera-frame points with the gravity prior.

    RANSAC (``seg.ransac_iters`` hypotheses, ``seg.ransac_threshold`` inliers) over the hypotheses whose normal lies
    within ``cfg.max_tilt_deg`` of ``cfg.up_vector()`` (the draws of :func:`models.planning.table.fit_table_plane`,
    then 3x more when the prior rejected over half of them); the one with the most inliers is refined by least
    squares.

    Args:
        points: (P, 3) camera-frame points, m.
        rng: Random generator (hypotheses).
        seg: RANSAC settings.
        cfg: Gravity prior.

    Returns:
        The plane (normal towards the camera), or None when no admissible plane explains ``seg.min_plane_inliers``.
    """
    p = np.asarray(points, dtype=float)
    if len(p) < 3:
        return None
    up, cos_tilt = cfg.up_vector(), np.cos(np.radians(cfg.max_tilt_deg))
    normals, anchors = [], []
    for draws in (seg.ransac_iters, 3 * seg.ransac_iters):  # the draws of fit_table_plane; more when the prior
        idx = rng.integers(0, len(p), size=(draws, 3))       # rejects over half of them
        a, b, c = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n, axis=1)
        ok = norm > 1e-12
        n = n[ok] / norm[ok, None]
        n *= np.where(n @ up < 0, -1.0, 1.0)[:, None]
        keep = n @ up >= cos_tilt
        normals.append(n[keep])
        anchors.append(a[ok][keep])
        if sum(len(x) for x in normals) >= seg.ransac_iters // 2:
            break
    n, a = np.concatenate(normals)[: seg.ransac_iters], np.concatenate(anchors)[: seg.ransac_iters]
    if len(n) == 0:
        return None
    d = -np.einsum("ij,ij->i", n, a)
    # (P, hypotheses) residuals by broadcasting, as fit_table_plane (a tall-skinny BLAS matmul is slower when threads
    # contend)
    inliers = np.abs(p[:, :1] * n[:, 0] + p[:, 1:2] * n[:, 1] + p[:, 2:] * n[:, 2] + d) < seg.ransac_threshold
    mask = inliers[:, int(np.argmax(inliers.sum(axis=0)))]
    for _ in range(2):
        if mask.sum() < 3:
            return None
        cen = p[mask].mean(axis=0)
        normal = np.linalg.svd(p[mask] - cen, full_matrices=False)[2][2]
        offset = float(-normal @ cen)
        mask = np.abs(p @ normal + offset) < seg.ransac_threshold
    frac = float(mask.mean())
    if frac < seg.min_plane_inliers or abs(normal @ up) < cos_tilt:
        return None
    if offset < 0:
        normal, offset = -normal, -offset
    return Plane(normal=normal, offset=offset, inlier_fraction=frac)


def _holes(d: np.ndarray) -> tuple[np.ndarray, int, np.ndarray, np.ndarray] | None:
    """(missing, component count, component labels, holes) of a depth image, where holes are the missing regions
    (no reading: 0 or NaN) that do not touch the image border; None when there is none."""
    missing = ~(d > 0)
    if not missing.any() or missing.all():
        return None
    n, lab = cv2.connectedComponents(missing.astype(np.uint8), connectivity=8)
    edge = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
    keep = np.ones(n, dtype=bool)
    keep[0], keep[edge] = False, False
    hole = keep[lab]
    return (missing, n, lab, hole) if hole.any() else None


def fill_unknown(depth: np.ndarray) -> np.ndarray:
    """Missing pixels (0) filled for the finger clearance: an enclosed hole is unknown space, not free.

    A hole (an 8-connected region of missing pixels that does not touch the image border: a shadow beside an
    object, a dropout, a reflection) takes the smallest depth on its boundary (the highest surface around it, read
    through a 3 x 3 median against single flying pixels): whatever borders it may extend across it, so a finger is
    never placed in a hole beside an object. Missing regions touching the border are out of range or background and
    stay 0 (free, as for the plain segmentation); valid pixels are unchanged.

    Args:
        depth: (H, W) float32 depth, m, 0 = no reading.

    Returns:
        (H, W) float32 depth, 0 only in missing regions touching the border.
    """
    d = np.asarray(depth, dtype=np.float32)
    found = _holes(d)
    if found is None:
        return d.copy()
    missing, n, lab, hole = found
    x, y, w, h = cv2.boundingRect(hole.astype(np.uint8))  # the holes' window (+2 px: their rings, the median)
    win = (slice(max(y - 2, 0), min(y + h + 2, d.shape[0])), slice(max(x - 2, 0), min(x + w + 2, d.shape[1])))
    dw, hw, mw = d[win], hole[win], missing[win]
    ring = ~mw & cv2.dilate(hw.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    owner = cv2.dilate(np.where(hw, lab[win], 0).astype(np.float32), np.ones((3, 3), np.uint8)).astype(np.int64)
    smooth = np.where(mw, dw, cv2.medianBlur(np.ascontiguousarray(dw), 3))
    smooth = np.where(smooth > 0, smooth, dw)
    top = np.full(n, np.inf, np.float32)
    np.minimum.at(top, owner[ring], smooth[ring])
    out = d.copy()
    out[win] = np.where(hw, top[lab[win]], dw)
    return np.where(np.isfinite(out), out, np.float32(0.0)).astype(np.float32)


def inpaint_holes(depth: np.ndarray) -> np.ndarray:
    """Holes (missing regions not touching the border, as :func:`fill_unknown`) inpainted from the readings around
    them (OpenCV Navier-Stokes, radius 3 px): the surface continues across them. Other pixels unchanged, (H, W)
    float32 m."""
    d = np.asarray(depth, dtype=np.float32)
    found = _holes(d)
    if found is None:
        return d.copy()
    missing, _, _, hole = found
    x, y, w, h = cv2.boundingRect(hole.astype(np.uint8))
    x0, y0, x1, y1 = max(x - 4, 0), max(y - 4, 0), min(x + w + 4, d.shape[1]), min(y + h + 4, d.shape[0])
    win = np.where(missing, np.float32(0.0), d)[y0:y1, x0:x1]
    filled = cv2.inpaint(win, hole[y0:y1, x0:x1].astype(np.uint8), 3.0, cv2.INPAINT_NS)
    out = np.where(missing, np.float32(0.0), d)
    out[y0:y1, x0:x1] = np.where(hole[y0:y1, x0:x1], filled, win)
    return out


def cloud_image(points: np.ndarray, K: np.ndarray | None = None, image_size: tuple[int, int] | None = None,
                max_side: int = 640, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A depth image of a camera-frame cloud (z-buffer: the nearest point per pixel), for the scene model.

    Args:
        points: (N, 3) camera-frame points, m, all with z > 0.
        K: (3, 3) intrinsics of the camera the cloud came from (None: a virtual pinhole, fx = fy = f with one pixel
            per 1.1 median nearest-neighbour spacings of the points' normalised coordinates ``(x/z, y/z)`` (a cloud
            back-projected from an f = 600 px camera gets f = 545 px: no empty pixels between neighbours), at most
            ``max_side`` px a side, the cloud 2 px inside the border).
        image_size: (H, W) with ``K`` (None: just large enough for every projected point); points projecting
            outside are dropped.
        max_side: Largest virtual image side, px.
        rng: Random generator of the 2000 points the spacing is measured on (default: seed 0).

    Returns:
        depth (H, W) float32 m (0 = no point; single empty pixels with at least 5 filled neighbours take the nearest
        of them), K (3, 3) float64.
    """
    from scipy.spatial import cKDTree  # deferred: scipy.spatial only for a cloud without its camera's K

    p = np.asarray(points, dtype=float)
    a, b = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
    if K is None:
        ab = np.unique(np.stack([a, b], axis=1), axis=0)
        pick = (rng or np.random.default_rng(0)).choice(len(ab), size=min(2000, len(ab)), replace=False)
        spacing = float(np.median(cKDTree(ab).query(ab[pick], k=2)[0][:, 1])) if len(ab) > 1 else 1.0
        lo_a, lo_b = float(a.min()), float(b.min())
        span = max(float(a.max()) - lo_a, 1e-6), max(float(b.max()) - lo_b, 1e-6)
        f = min(1.0 / (1.1 * max(spacing, 1e-9)), (max_side - 5) / max(span))
        K = np.array([[f, 0.0, 2.0 - f * lo_a], [0.0, f, 2.0 - f * lo_b], [0.0, 0.0, 1.0]])
        image_size = (int(np.ceil(f * span[1])) + 5, int(np.ceil(f * span[0])) + 5)
    K = np.asarray(K, dtype=float)
    u = K[0, 0] * a + K[0, 1] * b + K[0, 2]
    v = K[1, 1] * b + K[1, 2]
    ui, vi = np.rint(u).astype(np.int64), np.rint(v).astype(np.int64)
    if image_size is None:
        image_size = (int(max(vi.max(), 0)) + 1, int(max(ui.max(), 0)) + 1)
    h, w = (int(x) for x in image_size)
    ok = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    flat, z = vi[ok] * w + ui[ok], p[ok, 2]
    order = np.argsort(z, kind="stable")
    first_px, first = np.unique(flat[order], return_index=True)  # the nearest point of each pixel
    depth = np.zeros(h * w, np.float32)
    depth[first_px] = z[order][first]
    depth = depth.reshape(h, w)
    valid = depth > 0
    count = cv2.filter2D(valid.astype(np.float32), -1, np.ones((3, 3), np.float32), borderType=cv2.BORDER_CONSTANT)
    near = cv2.erode(np.where(valid, depth, np.float32(np.inf)), np.ones((3, 3), np.uint8))
    gap = ~valid & (count >= 5) & np.isfinite(near)
    depth[gap] = near[gap]
    return depth, K


def _select(labels: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels whose label is one of ``ids`` (a lookup table: ``np.isin`` sorts the whole image)."""
    table = np.zeros(int(labels.max()) + 1, dtype=bool)
    table[ids] = True
    return table[labels]


def _components(mask: np.ndarray) -> tuple[int, np.ndarray]:
    n, lab = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    return n - 1, lab


def _refit_floor(depth: np.ndarray, K: np.ndarray, inside: np.ndarray, plane: Plane, rng: np.random.Generator,
                 seg: SegmentationConfig, cfg: SceneModelConfig, hthr: float) -> Plane | None:
    """The container's floor when it lies above the support: the dominant plane of the inside's pixels with a
    normal within 10 degrees of the support's, at least ``hthr`` above it and explaining 30 % of them."""
    vv, uu = np.nonzero(inside & (depth > 0))
    if len(vv) < 50:
        return None
    pick = rng.integers(0, len(vv), size=min(seg.plane_points, len(vv)))
    z = depth[vv[pick], uu[pick]].astype(float)
    x, y = back_project(uu[pick].astype(float), vv[pick].astype(float), K)
    pts = np.stack([x * z, y * z, z], axis=1)
    floor_cfg = SceneModelConfig(up=tuple(plane.normal), max_tilt_deg=10.0)
    floor = fit_support_plane(pts, rng, SegmentationConfig(ransac_iters=seg.ransac_iters,
                                                           ransac_threshold=seg.ransac_threshold,
                                                           min_plane_inliers=0.3), floor_cfg)
    if floor is None:
        return None
    on_floor = np.abs(floor.height(pts)) < seg.ransac_threshold
    lift = float(np.median(plane.height(pts[on_floor]))) if on_floor.any() else 0.0
    return floor if lift > hthr else None


def build_scene_model(depth: np.ndarray, K: np.ndarray, rng: np.random.Generator,
                      cfg: SceneModelConfig | None = None, seg: SegmentationConfig | None = None,
                      support: Plane | None = None) -> SceneModel:
    """Classify every pixel of a depth image (see the module docstring).

    Args:
        depth: (H, W) float32 depth, m, 0 = no reading (``check_inputs``' output).
        K: (3, 3) intrinsics.
        rng: Random generator (plane fits).
        cfg: Scene model settings (default ``SceneModelConfig()``).
        seg: Plane fit and object size settings (``plane_points``, RANSAC, ``min_object_pixels``,
            ``height_threshold``).
        support: A known support plane (else ``cfg.table``, else fitted).

    Returns:
        The scene model; with no support plane every valid pixel is ``OTHER`` and there is no object.
    """
    cfg, seg = cfg or SceneModelConfig(), seg or SegmentationConfig()
    d = np.asarray(depth, dtype=np.float32)
    valid = d > 0
    filled = fill_unknown(d)
    plane = support or cfg.table_plane()
    if plane is None:
        flat = np.flatnonzero(valid[::2, ::2])
        if len(flat) >= 3:
            pick = flat[rng.integers(0, len(flat), size=min(seg.plane_points, len(flat)))]
            vv, uu = np.divmod(pick, (d.shape[1] + 1) // 2)
            vv, uu = 2 * vv, 2 * uu
            z = d[vv, uu].astype(float)
            x, y = back_project(uu.astype(float), vv.astype(float), K)
            plane = fit_support_plane(np.stack([x * z, y * z, z], axis=1), rng, seg, cfg)
    classes = np.where(valid, np.uint8(SceneClass.OTHER), np.uint8(SceneClass.UNKNOWN))
    if plane is None:
        return SceneModel(classes=classes, labels=np.zeros(d.shape, np.int32), areas=np.zeros(0, int), support=None,
                          depth=d, filled=filled, heights=np.full(d.shape, np.nan, np.float32))
    hthr = seg.height_threshold if cfg.height_threshold is None else cfg.height_threshold
    return _classify(d, K, rng, cfg, seg, plane, hthr, filled, refit=cfg.refit_floor)


def _classify(d: np.ndarray, K: np.ndarray, rng: np.random.Generator, cfg: SceneModelConfig,
              seg: SegmentationConfig, plane: Plane, hthr: float, filled: np.ndarray, refit: bool,
              found_before: tuple[np.ndarray, np.ndarray] | None = None) -> SceneModel:
    """Every pixel's class on the support ``plane``; ``found_before``: the (wall, inside) pixels of the container
    found on the plane below (the table under a bin), kept on its refitted floor, where sensor dropouts along the
    walls' edges can break the walls apart once the floor no longer joins them."""
    valid = d > 0
    with np.errstate(invalid="ignore"):
        heights = plane_heights(d, K, plane)
        above = valid & (heights > hthr)
        below = valid & (heights < -hthr)
    classes = np.full(d.shape, np.uint8(SceneClass.UNKNOWN))
    classes[valid] = SceneClass.SUPPORT
    classes[below] = SceneClass.BELOW
    above = cv2.morphologyEx(above.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)
    classes[valid & (heights > hthr) & ~above] = SceneClass.OTHER  # specks
    with np.errstate(invalid="ignore"):
        high = above & (heights > cfg.max_object_height)
    classes[high] = SceneClass.ROBOT
    rest = above & ~high
    # containers are looked for in components joined across missing pixels: a PhoXi-like sensor drops most of a
    # thin wall's top edge, which alone joins the wall seen from outside to the floor seen inside
    n, lab = _components(rest | (cv2.dilate(rest.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool) & ~valid))
    containers, inside_all = 0, np.zeros(d.shape, dtype=bool)
    support_px = classes == SceneClass.SUPPORT
    walls = np.zeros(d.shape, dtype=bool)
    if n:
        areas = np.bincount(lab[rest], minlength=n + 1)[1:]
        for i in np.flatnonzero(areas >= 4 * seg.min_object_pixels):
            found = container_walls(d, K, plane, (lab == i + 1) & rest, heights, support_px, cell_size=cfg.cell,
                                    min_area=cfg.container_min_area, min_rim=cfg.container_min_rim,
                                    min_low=cfg.container_min_low, wall_band=cfg.wall_band)
            if found is None:
                continue
            wall, inside = found
            if refit:
                floor = _refit_floor(d, K, inside, plane, rng, seg, cfg, hthr)
                if floor is not None:
                    return _classify(d, K, rng, cfg, seg, floor, hthr, filled, refit=False,
                                     found_before=(wall, inside))
            containers += 1
            walls |= wall
            inside_all |= inside
    if found_before is not None and not containers:
        containers = 1
        walls |= found_before[0] & rest
        inside_all |= found_before[1]
    classes[walls] = SceneClass.CONTAINER
    rest &= ~walls
    # border structure: components touching the border, cut at depth jumps; the parts touching it are robot
    p = max(cfg.border_px, 1)
    edge = np.zeros(d.shape, dtype=bool)
    edge[:p], edge[-p:], edge[:, :p], edge[:, -p:] = True, True, True, True
    n, lab = _components(rest)
    touching = np.unique(lab[edge & rest])
    dropped = 0
    if len(touching) and seg.drop_border:
        border = _select(lab, touching[touching > 0])
        cut = np.zeros(d.shape, dtype=bool)
        if cfg.robot_split_jump > 0:  # depth jumps inside the border components' bounding box only
            x, y, w, h = cv2.boundingRect(border.astype(np.uint8))
            v0, v1, u0, u1 = max(y - 1, 0), min(y + h + 1, d.shape[0]), max(x - 1, 0), min(x + w + 1, d.shape[1])
            cut[v0:v1, u0:u1] = depth_edges(d[v0:v1, u0:u1], cfg.robot_split_jump)
        nb, lb = _components(border & ~cut)
        hit = np.unique(lb[edge & border & ~cut])
        robot = _select(lb, hit[hit > 0]) | (border & cut)  # the cut pixels go with the robot
        dropped = len(touching[touching > 0])
        classes[robot] = SceneClass.ROBOT
        rest &= ~robot
    objects = rest.copy()
    if containers:  # objects stand inside a container
        n, lab = _components(objects)
        if n:
            frac = np.bincount(lab[inside_all].ravel(), minlength=n + 1) / np.maximum(np.bincount(lab.ravel()), 1)
            objects = (frac[lab] >= 0.5) & objects
    n, lab = _components(objects)
    areas = np.bincount(lab.ravel(), minlength=n + 1)[1:] if n else np.zeros(0, int)
    order = [i for i in np.argsort(-areas, kind="stable") if areas[i] >= seg.min_object_pixels]
    remap = np.zeros(n + 1, dtype=np.int32)
    remap[np.asarray(order, dtype=int) + 1] = np.arange(1, len(order) + 1, dtype=np.int32)
    labels = remap[lab]
    classes[rest & (labels == 0)] = SceneClass.OTHER
    classes[labels > 0] = SceneClass.OBJECT
    return SceneModel(classes=classes, labels=labels, areas=areas[order].astype(int), support=plane, depth=d,
                      filled=filled, heights=heights, containers=containers, dropped_border=dropped)
