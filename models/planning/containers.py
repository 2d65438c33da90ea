"""Bin and tray walls on the support plane's footprint grid: the container part of the scene model.

:func:`models.planning.scene_model.build_scene_model` calls :func:`container_walls` on each large component above
the support. Pure numpy / OpenCV; camera frame OpenCV, metres; the footprint grid has cells of ``cell_size`` m on the
support plane (:func:`plane_basis` e1, e2).
"""

from __future__ import annotations

import cv2
import numpy as np

from dataset_gen.camera import back_project
from models.planning.table import Plane

__all__ = ["plane_basis", "container_walls"]


def plane_basis(plane: Plane) -> np.ndarray:
    """(3, 3) rows e1, e2, n: an orthonormal frame of the plane (n its normal, e1 the camera x projected on it)."""
    n = plane.normal / np.linalg.norm(plane.normal)
    e1 = np.array([1.0, 0.0, 0.0]) - n[0] * n
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.array([0.0, 1.0, 0.0]) - n[1] * n
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(n, e1), n])


def _feet(depth: np.ndarray, K: np.ndarray, plane: Plane, vv: np.ndarray, uu: np.ndarray) -> np.ndarray:
    """(M, 2) coordinates on the support plane (``plane_basis`` e1, e2), m, of the pixels' surface points."""
    z = depth[vv, uu].astype(float)
    x, y = back_project(uu.astype(float), vv.astype(float), K)
    p = np.stack([x * z, y * z, z], axis=1)
    return p @ plane_basis(plane)[:2].T


def container_walls(depth: np.ndarray, K: np.ndarray, plane: Plane, comp: np.ndarray, heights: np.ndarray,
                    support_px: np.ndarray, *, cell_size: float, min_area: float, min_rim: float, min_low: float,
                    wall_band: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(wall (H, W) bool, inside (H, W) bool: pixels whose feet lie in the footprint) of a container, or None.

    ``comp`` is one component above the support; ``support_px`` the support's pixels (their feet fill the inside);
    the thresholds are ``SceneModelConfig``'s ``cell`` (as ``cell_size``), ``container_min_area``,
    ``container_min_rim``, ``container_min_low`` and ``wall_band``.
    """
    vv, uu = np.nonzero(comp)
    feet = _feet(depth, K, plane, vv, uu)
    lo = feet.min(axis=0)
    span = feet.max(axis=0) - lo
    if span[0] * span[1] < min_area:
        return None
    shape = tuple(int(s) for s in np.ceil(span / cell_size).astype(int) + 3)
    if shape[0] * shape[1] > 4_000_000:  # a footprint of 8 x 8 m: no bin
        return None
    cell = np.floor((feet - lo) / cell_size).astype(int) + 1
    occ = np.zeros(shape, np.uint8)
    occ[cell[:, 0], cell[:, 1]] = 1
    top = np.zeros(shape, np.float32)
    np.maximum.at(top, (cell[:, 0], cell[:, 1]), heights[vv, uu])
    occ = cv2.morphologyEx(occ, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT,
                           borderValue=0)
    occ[0], occ[-1], occ[:, 0], occ[:, -1] = 0, 0, 0, 0  # the padding stays outside
    flood = occ.copy()
    cv2.floodFill(flood, np.zeros((shape[0] + 2, shape[1] + 2), np.uint8), (0, 0), 2)
    filled = flood != 2  # the component and what it encloses
    area = filled.sum() * cell_size ** 2
    if area < min_area:
        return None
    band_cells = wall_band / cell_size
    dist = cv2.distanceTransform(filled.astype(np.uint8), cv2.DIST_L2, 3)
    outline = filled & (dist <= 1.5)
    rim = float(np.median(top[outline & (occ > 0)])) if (outline & (occ > 0)).any() else 0.0
    if rim < min_rim:
        return None
    inside = filled & (dist > band_cells)
    if inside.sum() * cell_size ** 2 < 0.25 * min_area:
        return None
    low = inside & ((occ == 0) | (top < 0.5 * rim))  # support seen through, or low objects
    if low.sum() < min_low * inside.sum():
        return None
    if (top[outline] >= 0.5 * rim).mean() < 0.7:  # the walls go (nearly) all round
        return None
    seeds = filled & (dist <= band_cells) & (occ > 0) & (top >= 0.5 * rim)
    wall_cells = _grow_walls(occ > 0, seeds, top)
    wall_cells &= ~_terraces(wall_cells & ~seeds, top, cell_size)
    wall = np.zeros(comp.shape, dtype=bool)
    is_wall = wall_cells[cell[:, 0], cell[:, 1]]
    wall[vv[is_wall], uu[is_wall]] = True
    sv, su = np.nonzero(support_px)
    inside_px = comp & ~wall
    if len(sv):
        sc = np.floor((_feet(depth, K, plane, sv, su) - lo) / cell_size).astype(int) + 1
        ok = (sc[:, 0] >= 0) & (sc[:, 0] < shape[0]) & (sc[:, 1] >= 0) & (sc[:, 1] < shape[1])
        hit = np.zeros(len(sv), dtype=bool)
        hit[ok] = inside[sc[ok, 0], sc[ok, 1]]
        inside_px[sv[hit], su[hit]] = True
    return wall, inside_px


def _grow_walls(occ: np.ndarray, wall: np.ndarray, top: np.ndarray, step: float = 0.015, rise: float = 0.003,
                rounds: int = 80) -> np.ndarray:
    """The wall cells of a footprint grid grown inwards over a continuous surface (a tray's sloped inner wall).

    A cell of ``occ`` next to a wall cell joins the wall when it lies less than ``step`` below it and at most ``rise``
    above it (``top``: the highest point of each cell, m): a slope continues the rim cell by cell, while an object
    standing beside a vertical wall meets it with a jump (its top against the rim) and one on a tray's floor rises
    from the slope's foot. Not separated here: an object leaning on a slope with its top level with the slope where
    they touch (requiring the slope to fall 1 mm per cell lost the tray's own lower slope; :func:`_terraces` takes
    such level tops back), and an object touching a bin's wall with its top near the rim. The seeds are the band's
    cells at least half the rim high, not the floor inside the band. (G0, G1) bool grids; at most ``rounds`` cells
    inwards.
    """
    wall = wall.copy()
    free = occ & ~wall
    g0, g1 = wall.shape
    for _ in range(rounds):
        new = np.zeros_like(wall)
        for du in (-1, 0, 1):
            for dv in (-1, 0, 1):
                if du == dv == 0:
                    continue
                a0, a1 = slice(max(du, 0), g0 + min(du, 0)), slice(max(dv, 0), g1 + min(dv, 0))  # cell
                b0, b1 = slice(max(-du, 0), g0 + min(-du, 0)), slice(max(-dv, 0), g1 + min(-dv, 0))  # its neighbour
                drop = top[b0, b1] - top[a0, a1]  # how much lower the cell is than its wall neighbour
                new[a0, a1] |= free[a0, a1] & wall[b0, b1] & (drop > -rise) & (drop < step)
        if not new.any():
            break
        wall |= new
        free &= ~new
    return wall


def _terraces(grown: np.ndarray, top: np.ndarray, cell: float, max_slope: float = 0.35,
              min_height: float = 0.015, reach: float = 0.02, rise: float = 0.003) -> np.ndarray:
    """The cells of a grown wall that belong to an object, not to the slope: an object leaning on a tray's slope with
    its top level with the slope where they touch is reached by the growth, but a slope falls (about 1.5 m per m on
    pybullet_data's tray) where an object's top is nearly level.

    Level cells: ``top`` (m) falls less than ``max_slope`` m per m (Sobel, 3 x 3 cells of ``cell`` m) and lies
    ``min_height`` m or more above the support (the slope's rounded foot stays wall), opened with a 3 x 3 square (a
    ridge along the slope, one or two cells wide, stays wall); then the grown cells within ``reach`` m of them and at
    most ``rise`` m above their highest neighbour there (the object's sides falling to the floor, not the slope above
    it). (G0, G1) bool.
    """
    t = top.astype(np.float32)
    gx = cv2.Sobel(t, cv2.CV_32F, 1, 0, ksize=3) / (8 * cell)
    gy = cv2.Sobel(t, cv2.CV_32F, 0, 1, ksize=3) / (8 * cell)
    level = grown & (np.hypot(gx, gy) < max_slope) & (t >= min_height)
    level = cv2.morphologyEx(level.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)
    if not level.any():
        return level
    r = max(int(round(reach / cell)), 1)
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    near = cv2.dilate(level.astype(np.uint8), disk).astype(bool)
    ceiling = cv2.dilate(np.where(level, t, np.float32(0)), disk)
    return level | (near & grown & (t <= ceiling + rise))
