"""The grasp-database oracle of the clutter benchmark: per-object grasps ranked by the grasp-force label and clearance.

Closed-loop benchmark stage: :mod:`models.benchmark.clutter` asks it for a grasp at each step. Like the Columbia
grasp database / Berenson et al. it knows every object and its pose. It samples each object's antipodal grasps once
(:mod:`dataset_gen.sample.antipodal`, object frame) and finds their pad contacts once (neither depends on the pose).
Its label is the one that predicts the physics check, ``analytic/gfo_nominal`` (docs/labels.md): the largest
multiple ``s`` of the protocol's loads (weight, lift and shake inertia: :attr:`dataset_gen.sim.protocol.Protocol.loads`
of the benchmark's protocol) that the pads resist with the force its trials press with, noise-free, with the object's
own mass and friction, for gravity as it points in the object's frame at its *current* pose. Labels are cached per
(object, pose key): the key is the nearest of near-uniform directions (:func:`gravity_key`) to that gravity, so two
poses share labels only when their gravity directions are within ``gravity_quantum`` of each other (a yaw about
the vertical never changes the key), and each is labelled at the key's own direction.

At each step every untried grasp of every object is scored ``hold + min(s, label_cap) / label_cap x clearance``,
where ``hold`` is 1 when ``s >= 1`` (it holds the loads) and 0 otherwise, so every grasp that holds them ranks
before every grasp that does not, and clearance is the longest collision-free distance the open gripper can travel
back along its approach (a frustum around the gripper's boxes, widening by ``cone_angle``) before it meets a
neighbour or the table, capped at ``clearance_range`` and divided by it. Grasps with less than ``min_clearance``
are never chosen. It tries them in that order: a grasp it has returned in the current round is not returned again.

In a ``bin`` or ``tray`` scene (:attr:`SceneInfo.walls <models.benchmark.clutter_policy.SceneInfo.walls>`) a grasp
whose swept open gripper meets a container wall, from the trial's pre-grasp pose (``physics.pregrasp_offset`` back
along the approach) to the grasp, is dropped before the ranking: the dataset's wall test
(:func:`dataset_gen.sim.container.swept_gripper_hits`, as :mod:`dataset_gen.job.scene_stage` labels wall hits
failures), with the gripper boxes inflated by ``wall_margin``. Without walls nothing is tested and the choice is the
open table's.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dataset_gen.analytic.collision import CollisionChecker, surface_points
from dataset_gen.analytic.gfo import GfoConfig, nominal_capacity
from dataset_gen.analytic.labels import LABEL_KEYS, AnalyticLabelConfig, analytic_labels
from dataset_gen.analytic.patches import pad_patches
from dataset_gen.analytic.robust import RobustConfig
from dataset_gen.config import ConfigError
from dataset_gen.gripper import GripperSpec
from dataset_gen.objects import GraspableObject
from dataset_gen.sample.antipodal import SamplerConfig, sample_antipodal_grasps
from dataset_gen.sim.config import PhysicsConfig
from dataset_gen.sim.container import swept_gripper_hits
from dataset_gen.sim.protocol import Protocol
from models.benchmark.clutter_policy import ClutterGrasp

log = logging.getLogger(__name__)

__all__ = ["OracleConfig", "GraspDatabaseOracle", "approach_clearance", "table_clearance", "gravity_key",
           "gravity_sites"]

_GFO_NOMINAL = "analytic/gfo_nominal"


@dataclass(frozen=True)
class OracleConfig:
    """The grasp-database oracle.

    Attributes:
        sampler: Antipodal mesh sampler of each object's grasps (object frame, no table). Every collision-free
            approach of a contact pair is kept (``approaches_per_pair = num_approaches``), so objects lying flat
            still have grasps from above.
        labels: Analytic labels computed on them. For ``analytic/gfo_nominal`` only ``gfo`` (its pad patches,
            soft fingers and cap; the loads come from the benchmark's physics), ``torsion_radius`` and
            ``collision`` matter: the oracle computes the nominal load capacity itself from the cached pads,
            exactly as :func:`~dataset_gen.analytic.labels.analytic_labels` does. Any other label is computed by
            ``analytic_labels`` with these settings at each pose (the default turns off everything else; one robust
            sample is the fewest ``gfo.noise`` accepts).
        label: Which label ranks them (a key of ``dataset_gen.analytic.labels.LABEL_KEYS``).
        label_cap: The label enters the score as ``min(label, label_cap) / label_cap``. 10, the load capacity's
            own cap: physics success keeps rising with it well past 2 (single-object trials, docs/clutter.md),
            so saturating early would hand the choice among strong grasps to the clearance.
        hold_threshold: Grasps whose label is below this (load capacity < 1: they cannot hold the loads) rank after
            every grasp at or above it (-inf: no tiers).
        gravity_quantum: Pose key resolution, rad: poses whose gravity directions (object frame) are further apart
            than this never share labels; nearer ones share them unless a key boundary lies between them.
        approach_shifts: Each sampled grasp is also kept backed off along its approach by these distances, m, and
            labelled on its own (contacts re-found): mesh grasps sit at the contacts' mid-height, so on objects
            lying flat their fingertips would reach into the table; backed off they grasp higher.
        min_clearance: Grasps that cannot back off this far along the approach are never chosen, m (the physics
            check's pre-grasp offset is 0.05 m).
        clearance_range: Clearance counted up to this, m (the clearance score is ``min(c, range) / range``).
        cone_angle: Half-angle by which the swept gripper footprint widens per metre backed off, rad.
        point_spacing: Spacing of the neighbours' surface points the sweep is tested against, m.
        table_margin: The gripper's boxes may reach this far below the table top at the grasp, m.
        wall_margin: In a container, the swept gripper's boxes are inflated by this on every side before the wall
            test, m (0: the dataset's own test, ``analytic.collision.margin``'s default).
    """

    sampler: SamplerConfig = field(default_factory=lambda: SamplerConfig(num_grasps=320, approaches_per_pair=8,
                                                                          max_attempts=6000))
    labels: AnalyticLabelConfig = field(default_factory=lambda: AnalyticLabelConfig(
        norms=(), robust=None, friction_grid=(), volume=False, gfo=GfoConfig(noise=RobustConfig(num_samples=1)),
        com_line=False, task_epsilon=False, collision=None))
    label: str = _GFO_NOMINAL
    label_cap: float = 10.0
    hold_threshold: float = 1.0
    gravity_quantum: float = 0.1745  # 10 deg
    approach_shifts: tuple[float, ...] = (0.0, 0.01, 0.02)
    min_clearance: float = 0.05
    clearance_range: float = 0.10
    cone_angle: float = 0.1
    point_spacing: float = 0.004
    table_margin: float = 0.0
    wall_margin: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.min_clearance <= self.clearance_range or self.clearance_range <= 0:
            raise ConfigError(f"oracle: expected 0 <= min_clearance <= clearance_range and clearance_range > 0, got "
                              f"{self.min_clearance}, {self.clearance_range}")
        if not 0 <= self.cone_angle < math.pi / 2:
            raise ConfigError(f"oracle.cone_angle: expected in [0, pi/2), got {self.cone_angle}")
        if not self.approach_shifts or min(self.approach_shifts) < 0:
            raise ConfigError(f"oracle.approach_shifts: expected non-negative distances, got {self.approach_shifts}")
        if not (math.isfinite(self.wall_margin) and self.wall_margin >= 0):
            raise ConfigError(f"oracle.wall_margin: expected a finite number >= 0, got {self.wall_margin}")
        if not self.point_spacing > 0:
            raise ConfigError(f"oracle.point_spacing: expected > 0, got {self.point_spacing}")
        if not (math.isfinite(self.label_cap) and self.label_cap > 0):
            raise ConfigError(f"oracle.label_cap: expected a finite number > 0, got {self.label_cap}")
        if math.isnan(self.hold_threshold):
            raise ConfigError("oracle.hold_threshold: expected a number (-inf: no tiers), got nan")
        if not 0.01 <= self.gravity_quantum <= math.pi:
            raise ConfigError(f"oracle.gravity_quantum: expected in [0.01, pi] rad, got {self.gravity_quantum}")


_COVER = 2.8  # covering radius of n Fibonacci-sphere points ~ 2.72 / sqrt(n) rad (measured, 200k random directions)


def gravity_sites(quantum: float) -> np.ndarray:
    """(n, 3) near-uniform unit directions (Fibonacci sphere) such that every direction lies within ``quantum / 2``
    of its nearest one; two directions with the same nearest site are then at most ``quantum`` apart."""
    n = max(2, int(math.ceil((2.0 * _COVER / quantum) ** 2)))
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def gravity_key(T_world_obj: np.ndarray, sites: np.ndarray) -> int:
    """Pose key of an object: the index of the site nearest to world -z expressed in the object frame."""
    g = -np.asarray(T_world_obj, dtype=float)[2, :3]  # R^T (0, 0, -1): minus row 2 of R_world_obj
    return int(np.argmax(sites @ (g / np.linalg.norm(g))))


def approach_clearance(T_world_grasp: np.ndarray, points: np.ndarray, gripper: GripperSpec, *,
                       cone_angle: float = 0.0, max_distance: float = 0.1) -> np.ndarray:
    """How far each open gripper can back off along its approach before one of its boxes meets a point.

    The gripper at a grasp, moved back by ``d`` along -z (its approach axis), occupies its collision boxes
    (jaws fully open) translated by ``-d z``; their x / y half-sizes grow by ``d tan(cone_angle)``. A point hit at
    ``d = 0`` gives 0.

    Args:
        T_world_grasp: (N, 4, 4) grasp poses.
        points: (M, 3) obstacle points, same frame.
        gripper: The gripper.
        cone_angle: Widening half-angle of the swept footprint, rad.
        max_distance: Clearances are capped here, m.

    Returns:
        (N,) clearance, m, in [0, max_distance].
    """
    T = np.asarray(T_world_grasp, dtype=float).reshape(-1, 4, 4)
    out = np.full(len(T), float(max_distance))
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(P) == 0 or len(T) == 0:
        return out
    extents, centers = gripper.collision_boxes()
    tan = math.tan(cone_angle)
    for i in range(len(T)):
        R, t = T[i, :3, :3], T[i, :3, 3]
        p = (P - t) @ R  # points in the grasp frame
        best = float(max_distance)
        for half, c in zip(extents / 2.0, centers):
            rel = p - c
            lo, hi = -half[2] - rel[:, 2], half[2] - rel[:, 2]  # the box covers the point for d in [lo, hi]
            d = np.maximum(lo, 0.0)
            hit = (hi >= 0.0) & (lo <= best)
            hit &= (np.abs(rel[:, 0]) <= half[0] + d * tan) & (np.abs(rel[:, 1]) <= half[1] + d * tan)
            if hit.any():
                best = min(best, float(d[hit].min()))
        out[i] = best
    return out


def table_clearance(T_world_grasp: np.ndarray, gripper: GripperSpec, *, margin: float = 0.0,
                    max_distance: float = 0.1) -> np.ndarray:
    """How far each open gripper can back off along its approach before a box corner goes below the table.

    Args:
        T_world_grasp: (N, 4, 4) grasp poses in the table frame (table top z = 0).
        gripper: The gripper.
        margin: Corners may reach this far below z = 0, m.
        max_distance: Clearances are capped here, m.

    Returns:
        (N,) clearance, m, in [0, max_distance] (0: the gripper already reaches into the table at the grasp).
    """
    T = np.asarray(T_world_grasp, dtype=float).reshape(-1, 4, 4)
    extents, centers = gripper.collision_boxes()
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    corners = (centers[:, None, :] + signs[None] * extents[:, None, :] / 2.0).reshape(-1, 3)  # grasp frame
    z = np.einsum("nj,kj->nk", T[:, 2, :3], corners) + T[:, 2, 3:4]  # (N, 24) world z at the grasp
    zmin = z.min(axis=1) + margin
    az = T[:, 2, 2]  # moving back by d changes every corner's z by -d az
    out = np.full(len(T), float(max_distance))
    out[zmin < 0.0] = 0.0
    rising = (zmin >= 0.0) & (az > 1e-12)
    out[rising] = np.minimum(zmin[rising] / az[rising], max_distance)
    return out


@dataclass(frozen=True, eq=False)
class _Entry:
    T_obj_grasp: np.ndarray  # (G, 4, 4)
    width: np.ndarray  # (G,)
    label: np.ndarray  # (G,) NaN where the contacts failed (in the per-object cache: NaN, labels are per pose)
    points: np.ndarray  # (P, 3) surface points, object frame
    patches: Any = None  # PadPatches of the grasps (the gfo_nominal path), else None
    usable: Any = None  # (G,) bool: not in collision with the object (labels.collision), else None


class GraspDatabaseOracle:
    """The grasp-database oracle (module docstring); a clutter policy with a per-round memory.

    Args:
        cfg: Oracle settings.
        gripper: The gripper.
        seed: Seed of the per-object sampling and labelling (mixed with a hash of the object id).
        physics: The benchmark's physics config: with ``gripper`` it gives the :class:`Protocol` (grip force and
            loads) the grasp-force label asks about, the one the trials run (default ``PhysicsConfig(mode="table")``).

    Attributes:
        cache: Per object id: its grasps, pads and surface points (pose-independent).
        labels: Per (object id, pose key): the label of every grasp of the object.
        tried: (uid, grasp index) returned in the current round.
        label_time_s: Total time spent labelling, s; ``call_label_time_s`` the part spent inside ``__call__``
            (poses that changed during a round: that part is inside the benchmark's planning time).
    """

    def __init__(self, cfg: OracleConfig, gripper: GripperSpec, seed: int = 0,
                 physics: PhysicsConfig | None = None) -> None:
        if cfg.label not in LABEL_KEYS:
            raise ConfigError(f"oracle.label: expected one of {list(LABEL_KEYS)}, got {cfg.label!r}")
        if cfg.label.startswith("analytic/gfo_") and cfg.labels.gfo is None:
            raise ConfigError(f"oracle.label: {cfg.label!r} needs oracle.labels.gfo")
        self.cfg, self.gripper, self.seed = cfg, gripper, int(seed)
        self.physics = physics if physics is not None else PhysicsConfig(mode="table")
        self.protocol = Protocol.of(self.physics, gripper)
        self.sites = gravity_sites(cfg.gravity_quantum)
        self.cache: dict[str, _Entry] = {}
        self.labels: dict[tuple[str, int], np.ndarray] = {}
        self.tried: set[tuple[int, int]] = set()
        self.last_error = ""
        self.label_time_s = 0.0
        self.call_label_time_s = 0.0
        self._in_call = False

    def _object_key(self, obj: GraspableObject) -> int:
        return int(hashlib.sha256(obj.id.encode()).hexdigest()[:8], 16)

    def grasps(self, obj: GraspableObject) -> _Entry:
        """The object's grasps, pads and surface points (computed on first use, then cached for the run)."""
        if obj.id in self.cache:
            return self.cache[obj.id]

        t0 = time.perf_counter()
        rng = np.random.default_rng([self.seed, 11, self._object_key(obj)])
        batch = sample_antipodal_grasps(obj, self.gripper, self.cfg.sampler, rng)
        T_obj_grasp = np.asarray(batch.T_obj_grasp, dtype=float).reshape(-1, 4, 4)
        back = np.repeat(np.eye(4)[None], len(self.cfg.approach_shifts), axis=0)
        back[:, 2, 3] = -np.asarray(self.cfg.approach_shifts, dtype=float)
        T_obj_grasp = np.concatenate([T_obj_grasp @ B for B in back])
        width = np.tile(np.asarray(batch.width, dtype=float), len(back))
        patches = usable = None
        if self.cfg.label == _GFO_NOMINAL and len(T_obj_grasp):
            patches = pad_patches(obj, T_obj_grasp, self.gripper, self.cfg.labels.gfo.patch)
            if self.cfg.labels.collision is not None:
                hit = CollisionChecker(obj, self.gripper, self.cfg.labels.collision).object_collisions(T_obj_grasp)
                usable = ~np.asarray(hit, dtype=bool)
        pts = surface_points(obj.mesh, self.cfg.point_spacing)
        entry = _Entry(T_obj_grasp, width, np.full(len(T_obj_grasp), np.nan), pts, patches, usable)
        self.cache[obj.id] = entry
        log.debug("oracle: %s: %d grasps sampled and their pads found in %.2f s", obj.id, len(T_obj_grasp),
                  time.perf_counter() - t0)
        return entry

    def label_at(self, obj: GraspableObject, T_world_obj: Any = None) -> np.ndarray:
        """The label of each of the object's grasps at the pose ``T_world_obj`` (default: upright; cached per
        pose key, computed at the key's gravity direction)."""
        e = self.grasps(obj)
        key = gravity_key(np.eye(4) if T_world_obj is None else T_world_obj, self.sites)
        if (obj.id, key) in self.labels:
            return self.labels[(obj.id, key)]
        t0 = time.perf_counter()
        gravity = self.sites[key]
        if len(e.T_obj_grasp) == 0:
            label = np.zeros(0)
        elif self.cfg.label == _GFO_NOMINAL:
            label = self._gfo_nominal(obj, e, gravity)
        else:
            rng = np.random.default_rng([self.seed, 12, self._object_key(obj), key])
            labels = analytic_labels(obj, e.T_obj_grasp, self.gripper, self.cfg.labels, rng, gravity=gravity,
                                     loads=self.protocol.loads, friction=self.protocol.effective_mu(obj))
            if self.cfg.label not in labels:
                raise ConfigError(f"oracle.label: {self.cfg.label!r} is not computed by oracle.labels "
                                  f"(computed: {sorted(labels)})")
            label = np.asarray(labels[self.cfg.label], dtype=float)
        self.labels[(obj.id, key)] = label
        dt = time.perf_counter() - t0
        self.label_time_s += dt
        if self._in_call:
            self.call_label_time_s += dt
        hold = int(np.sum(label >= self.cfg.hold_threshold)) if len(label) else 0
        log.info("oracle: labelled %s at gravity key %d (%d grasps, %d hold) in %.2f s%s", obj.id, key, len(label),
                 hold, dt, " (during a step: inside its planning time)" if self._in_call else "")
        return label

    def _gfo_nominal(self, obj: GraspableObject, e: _Entry, gravity: np.ndarray) -> np.ndarray:
        """``analytic/gfo_nominal`` of ``analytic_labels(obj, T, gripper, labels, rng, gravity=gravity,
        loads=protocol.loads, friction=protocol.effective_mu(obj))``, from the cached pads: the label code's own
        nominal term (:func:`~dataset_gen.analytic.gfo.nominal_capacity`), without the robust samples."""
        lab = self.cfg.labels
        s = nominal_capacity(obj, e.T_obj_grasp, e.patches, gravity, self.protocol.loads,
                             friction=self.protocol.effective_mu(obj), torsion_radius=lab.torsion_radius,
                             soft_fingers=lab.gfo.soft_fingers, cap=lab.gfo.cap)
        s = np.where(e.patches.valid, s, np.nan).astype(np.float32).astype(float)  # float32 like the dataset's
        if e.usable is not None:
            s = np.where(e.usable, s, np.nan)
        return s

    def entry(self, obj: GraspableObject, T_world_obj: Any = None) -> _Entry:
        """The object's grasps with their labels at the pose ``T_world_obj`` (default: upright)."""
        return dataclasses.replace(self.grasps(obj), label=self.label_at(obj, T_world_obj))

    def start_round(self, info) -> None:
        """Forget the grasps tried in the last round and label the scene's objects at their poses (not timed)."""
        self.tried = set()
        for _, obj, T_world_obj in info.objects:
            self.label_at(obj, T_world_obj)

    def observe(self, info) -> None:
        """Label the objects at their current poses without forgetting what was tried (for a caller that runs it
        before each step, outside the planning timer; otherwise ``__call__`` labels poses it has not seen)."""
        for _, obj, T_world_obj in info.objects:
            self.label_at(obj, T_world_obj)

    def __call__(self, depth, K, mask, info):
        """Best untried grasp of any object by the score of the module docstring, or None (grasps through one of
        ``info.walls`` are never chosen)."""
        cfg = self.cfg
        walls = tuple(getattr(info, "walls", ()))  # a caller's scene description without walls: an open table
        n_wall = 0
        world_pts = {uid: self.grasps(obj).points @ T[:3, :3].T + T[:3, 3] for uid, obj, T in info.objects}
        # Candidates: untried, labelled, clear of the table; their upper bound is the score at table clearance.
        cand_uid, cand_g, tiers, labels, tables, poses, widths = [], [], [], [], [], [], []
        for uid, obj, T_world_obj in info.objects:
            e = self.grasps(obj)
            if len(e.T_obj_grasp) == 0:
                continue
            self._in_call = True
            try:
                label = self.label_at(obj, T_world_obj)
            finally:
                self._in_call = False
            T_world_grasp = T_world_obj @ e.T_obj_grasp
            clear = table_clearance(T_world_grasp, self.gripper, margin=cfg.table_margin,
                                    max_distance=cfg.clearance_range)
            ok = (clear >= cfg.min_clearance) & np.isfinite(label)
            ok &= np.array([(uid, g) not in self.tried for g in range(len(ok))], dtype=bool)
            if walls:
                sel = np.flatnonzero(ok)
                hit = swept_gripper_hits(T_world_grasp[sel], self.gripper, walls, self.physics.pregrasp_offset,
                                         cfg.wall_margin)
                ok[sel[hit]] = False
                n_wall += int(hit.sum())
            idx = np.flatnonzero(ok)
            cand_uid.append(np.full(len(idx), uid))
            cand_g.append(idx)
            tiers.append((label[idx] >= cfg.hold_threshold).astype(float))
            labels.append(np.clip(label[idx], 0.0, cfg.label_cap) / cfg.label_cap)
            tables.append(clear[idx])
            poses.append(T_world_grasp[idx])
            widths.append(e.width[idx])
        best: tuple[float, int, int, np.ndarray, float] | None = None
        if cand_uid:
            uids, gs, tier, lab, tcl = (np.concatenate(x) for x in (cand_uid, cand_g, tiers, labels, tables))
            ub = tier + lab * tcl / cfg.clearance_range
            T_all, W_all = np.concatenate(poses), np.concatenate(widths)
            order = np.argsort(-ub, kind="stable")
            chunk = 32
            # Branch and bound: neighbour clearance only lowers a score, so stop once no bound beats the best.
            for start in range(0, len(order), chunk):
                block = order[start:start + chunk]
                if best is not None and ub[block[0]] <= best[0]:
                    break
                for uid in np.unique(uids[block]):
                    sel = block[uids[block] == uid]
                    others = [p for u, p in world_pts.items() if u != uid]
                    near = (approach_clearance(T_all[sel], np.concatenate(others), self.gripper,
                                               cone_angle=cfg.cone_angle, max_distance=cfg.clearance_range)
                            if others else np.full(len(sel), cfg.clearance_range))
                    clear = np.minimum(tcl[sel], near)
                    score = np.where(clear >= cfg.min_clearance,
                                     tier[sel] + lab[sel] * clear / cfg.clearance_range, -np.inf)
                    for k in np.argsort(-score, kind="stable")[:1]:
                        if np.isfinite(score[k]) and (best is None or score[k] > best[0]):
                            i = sel[k]
                            best = (float(score[k]), int(uid), int(gs[i]), T_all[i], float(W_all[i]))
        if best is None:
            self.last_error = (f"no untried grasp with >= {cfg.min_clearance} m approach clearance on the "
                               f"{len(info.objects)} objects left"
                               + (f"; {n_wall} others go through a container wall" if n_wall else ""))
            return None
        score, uid, g, T_world_grasp, width = best
        self.tried.add((uid, g))
        return ClutterGrasp(T_world_grasp=T_world_grasp, width=width, quality=score, target_uid=uid)
