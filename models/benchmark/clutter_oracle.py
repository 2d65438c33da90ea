"""The grasp-database oracle of the clutter benchmark: per-object labelled grasps ranked by label and clearance.

Closed-loop benchmark stage: :mod:`models.benchmark.clutter` asks it for a grasp at each step. Like the Columbia
grasp database / Berenson et al. it knows every object and its pose; it samples each object's antipodal grasps
once (:mod:`dataset_gen.sample.antipodal`, object frame), labels them (:mod:`dataset_gen.analytic.labels`), and at
each step scores every grasp of every object by ``label x clearance``, where clearance is the longest
collision-free distance the open gripper can travel back along its approach (a frustum around the gripper's boxes,
widening by ``cone_angle``) before it meets a neighbour or the table, capped at ``clearance_range`` and divided
by it. Grasps with less than ``min_clearance`` are never chosen. It tries them in that order: a grasp it has
returned in the current round is not returned again.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

from dataset_gen.analytic.labels import AnalyticLabelConfig
from dataset_gen.analytic.robust import RobustConfig
from dataset_gen.config import ConfigError
from dataset_gen.gripper import GripperSpec
from dataset_gen.objects import GraspableObject
from dataset_gen.sample.antipodal import SamplerConfig

__all__ = ["OracleConfig", "GraspDatabaseOracle", "approach_clearance", "table_clearance"]


@dataclass(frozen=True)
class OracleConfig:
    """The grasp-database oracle.

    Attributes:
        sampler: Antipodal mesh sampler of each object's grasps (object frame, no table). Every collision-free
            approach of a contact pair is kept (``approaches_per_pair = num_approaches``), so objects lying flat
            still have grasps from above.
        labels: Analytic labels computed on them (by default only what ``label`` needs: the others cost time).
        label: Which label ranks them (a key of ``dataset_gen.analytic.labels.LABEL_KEYS``).
        approach_shifts: Each sampled grasp is also kept backed off along its approach by these distances, m, and
            labelled on its own (contacts re-found): mesh grasps sit at the contacts' mid-height, so on objects
            lying flat their fingertips would reach into the table; backed off they grasp higher.
        min_clearance: Grasps that cannot back off this far along the approach are never chosen, m (the physics
            check's pre-grasp offset is 0.05 m).
        clearance_range: Clearance counted up to this, m (the clearance score is ``min(c, range) / range``).
        cone_angle: Half-angle by which the swept gripper footprint widens per metre backed off, rad.
        point_spacing: Spacing of the neighbours' surface points the sweep is tested against, m.
        table_margin: The gripper's boxes may reach this far below the table top at the grasp, m.
    """

    sampler: SamplerConfig = field(default_factory=lambda: SamplerConfig(num_grasps=320, approaches_per_pair=8,
                                                                          max_attempts=6000))
    labels: AnalyticLabelConfig = field(default_factory=lambda: AnalyticLabelConfig(
        norms=("L1",), robust=RobustConfig(num_samples=5), friction_grid=(), volume=False, gfo=None,
        com_line=False, task_epsilon=False, collision=None))
    label: str = "analytic/robust_epsilon"
    approach_shifts: tuple[float, ...] = (0.0, 0.01, 0.02)
    min_clearance: float = 0.05
    clearance_range: float = 0.10
    cone_angle: float = 0.1
    point_spacing: float = 0.004
    table_margin: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.min_clearance <= self.clearance_range or self.clearance_range <= 0:
            raise ConfigError(f"oracle: expected 0 <= min_clearance <= clearance_range and clearance_range > 0, got "
                              f"{self.min_clearance}, {self.clearance_range}")
        if not 0 <= self.cone_angle < math.pi / 2:
            raise ConfigError(f"oracle.cone_angle: expected in [0, pi/2), got {self.cone_angle}")
        if not self.approach_shifts or min(self.approach_shifts) < 0:
            raise ConfigError(f"oracle.approach_shifts: expected non-negative distances, got {self.approach_shifts}")
        if not self.point_spacing > 0:
            raise ConfigError(f"oracle.point_spacing: expected > 0, got {self.point_spacing}")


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
    label: np.ndarray  # (G,) NaN where the contacts failed
    points: np.ndarray  # (P, 3) surface points, object frame


class GraspDatabaseOracle:
    """The grasp-database oracle (module docstring); a clutter policy with a per-round memory.

    Args:
        cfg: Oracle settings.
        gripper: The gripper.
        seed: Seed of the per-object sampling and labelling (mixed with a hash of the object id).
    """

    def __init__(self, cfg: OracleConfig, gripper: GripperSpec, seed: int = 0) -> None:
        from dataset_gen.analytic.labels import LABEL_KEYS

        if cfg.label not in LABEL_KEYS:
            raise ConfigError(f"oracle.label: expected one of {list(LABEL_KEYS)}, got {cfg.label!r}")
        self.cfg, self.gripper, self.seed = cfg, gripper, int(seed)
        self.cache: dict[str, _Entry] = {}
        self.tried: set[tuple[int, int]] = set()
        self.last_error = ""

    def entry(self, obj: GraspableObject) -> _Entry:
        """The object's labelled grasps (computed on first use, then cached for the run)."""
        if obj.id in self.cache:
            return self.cache[obj.id]
        from dataset_gen.analytic.collision import surface_points
        from dataset_gen.analytic.labels import analytic_labels
        from dataset_gen.sample.antipodal import sample_antipodal_grasps

        key = int(hashlib.sha256(obj.id.encode()).hexdigest()[:8], 16)
        rng = np.random.default_rng([self.seed, 11, key])
        batch = sample_antipodal_grasps(obj, self.gripper, self.cfg.sampler, rng)
        T_obj_grasp = np.asarray(batch.T_obj_grasp, dtype=float).reshape(-1, 4, 4)
        back = np.repeat(np.eye(4)[None], len(self.cfg.approach_shifts), axis=0)
        back[:, 2, 3] = -np.asarray(self.cfg.approach_shifts, dtype=float)
        T_obj_grasp = np.concatenate([T_obj_grasp @ B for B in back])
        width = np.tile(np.asarray(batch.width, dtype=float), len(back))
        if len(T_obj_grasp):
            labels = analytic_labels(obj, T_obj_grasp, self.gripper, self.cfg.labels, rng)
            if self.cfg.label not in labels:
                raise ConfigError(f"oracle.label: {self.cfg.label!r} is not computed by oracle.labels "
                                  f"(computed: {sorted(labels)})")
            label = np.asarray(labels[self.cfg.label], dtype=float)
        else:
            label = np.zeros(0)
        pts = surface_points(obj.mesh, self.cfg.point_spacing)
        entry = _Entry(T_obj_grasp, width, label, pts)
        self.cache[obj.id] = entry
        return entry

    def start_round(self, info) -> None:
        """Forget the grasps tried in the last round and label the scene's objects (not timed)."""
        self.tried = set()
        for _, obj, _ in info.objects:
            self.entry(obj)

    def __call__(self, depth, K, mask, info):
        """Best untried grasp of any object by ``label x clearance`` (module docstring), or None."""
        from models.benchmark.clutter import ClutterGrasp

        cfg = self.cfg
        world_pts = {uid: self.entry(obj).points @ T[:3, :3].T + T[:3, 3] for uid, obj, T in info.objects}
        # Candidates: untried, labelled, clear of the table; their upper bound is label x table clearance.
        cand_uid, cand_g, labels, tables, poses, widths = [], [], [], [], [], []
        for uid, obj, T_world_obj in info.objects:
            e = self.entry(obj)
            if len(e.label) == 0:
                continue
            T_world_grasp = T_world_obj @ e.T_obj_grasp
            clear = table_clearance(T_world_grasp, self.gripper, margin=cfg.table_margin,
                                    max_distance=cfg.clearance_range)
            ok = (clear >= cfg.min_clearance) & np.isfinite(e.label)
            ok &= np.array([(uid, g) not in self.tried for g in range(len(ok))], dtype=bool)
            idx = np.flatnonzero(ok)
            cand_uid.append(np.full(len(idx), uid))
            cand_g.append(idx)
            labels.append(np.maximum(e.label[idx], 0.0))
            tables.append(clear[idx])
            poses.append(T_world_grasp[idx])
            widths.append(e.width[idx])
        best: tuple[float, int, int, np.ndarray, float] | None = None
        if cand_uid:
            uids, gs, lab, tcl = (np.concatenate(x) for x in (cand_uid, cand_g, labels, tables))
            ub = lab * tcl / cfg.clearance_range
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
                    score = np.where(clear >= cfg.min_clearance, lab[sel] * clear / cfg.clearance_range, -np.inf)
                    for k in np.argsort(-score, kind="stable")[:1]:
                        if np.isfinite(score[k]) and (best is None or score[k] > best[0]):
                            i = sel[k]
                            best = (float(score[k]), int(uid), int(gs[i]), T_all[i], float(W_all[i]))
        if best is None:
            self.last_error = (f"no untried grasp with >= {cfg.min_clearance} m approach clearance on the "
                               f"{len(info.objects)} objects left")
            return None
        score, uid, g, T_world_grasp, width = best
        self.tried.add((uid, g))
        return ClutterGrasp(T_world_grasp=T_world_grasp, width=width, quality=score, target_uid=uid)
