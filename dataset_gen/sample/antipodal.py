"""Antipodal grasp sampling on a mesh (Dex-Net style), deterministic for a given ``rng``.

Each round draws surface points (area-weighted, from ``rng``), picks a closing axis at each one (strategy),
finds the opposite contact by ray casting, re-finds both contacts from the open jaws (:mod:`.contacts`),
keeps pairs whose width fits the gripper and whose two normals both lie inside the friction cone of the axis,
tries ``num_approaches`` approach directions about the axis (random start angle, evenly spaced), drops those
whose gripper collides with the object (or the table) on the approach (:mod:`.collision`), and accepts pairs
greedily while their contacts stay ``min_contact_spacing`` away from every accepted pair's contacts.

Strategies (``SamplerConfig.strategy``):
    ``antipodal``    axis drawn uniformly (by solid angle) inside the friction cone about the inward normal -n.
    ``com_aligned``  Wright & Fisher's torque-zero heuristic: surface points are drawn with weight
                     exp(-d^2 / (2 (com_sigma rho)^2)), d the distance from the centre of mass to the normal
                     line, and the axis points from the contact at the centre of mass (clamped into the
                     friction cone), so the squeezing forces have (nearly) no moment about the centre of mass.

Grasp frame: x = closing axis with the first sampled contact on the -x jaw, z = approach, centre = midpoint of
the two contacts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import trimesh

from dataset_gen.analytic.collision import CollisionChecker, CollisionConfig
from dataset_gen.analytic.contacts import ContactConfig, find_contacts, ray_caster
from dataset_gen.analytic.wrench import DEFAULT_FRICTION
from dataset_gen.grasps import GraspBatch, GraspError, concatenate, grasp_poses
from dataset_gen.gripper import GripperSpec

__all__ = ["SamplerConfig", "sample_antipodal_grasps", "cone_axes", "approach_directions", "pair_distance"]


@dataclass(frozen=True)
class SamplerConfig:
    """Antipodal sampler settings.

    Attributes:
        num_grasps: Grasps wanted (fewer come back if ``max_attempts`` runs out).
        strategy: ``"antipodal"`` or ``"com_aligned"`` (module docstring).
        friction: Coulomb mu of the friction-cone test at both contacts (default: the analytic labels' mu,
            :data:`~dataset_gen.analytic.wrench.DEFAULT_FRICTION`; docs/metrics.md: friction chain).
        num_approaches: Approach directions tried about each closing axis (evenly spaced, random start).
        approaches_per_pair: Collision-free approaches kept per contact pair (grasps sharing the contacts).
        min_contact_spacing: Each contact of an accepted pair lies at least this far (m) from the matching
            contact of every other accepted pair (best of the two jaw assignments).
        max_attempts: Surface points tried in total.
        batch_size: Surface points per round.
        com_sigma: ``com_aligned``: width of the point weighting, as a fraction of the object's rho.
        com_oversample: ``com_aligned``: points drawn per kept point before weighting.
        contacts: How contacts are re-found from the open jaws.
        collision: Collision test along the approach.
    """

    num_grasps: int = 100
    strategy: Literal["antipodal", "com_aligned"] = "antipodal"
    friction: float = DEFAULT_FRICTION
    num_approaches: int = 8
    approaches_per_pair: int = 1
    min_contact_spacing: float = 0.003
    max_attempts: int = 10000
    batch_size: int = 512
    com_sigma: float = 0.2
    com_oversample: int = 4
    contacts: ContactConfig = field(default_factory=ContactConfig)
    collision: CollisionConfig = field(default_factory=CollisionConfig)

    def __post_init__(self) -> None:
        positive = {"num_grasps": self.num_grasps, "num_approaches": self.num_approaches,
                    "approaches_per_pair": self.approaches_per_pair, "max_attempts": self.max_attempts,
                    "batch_size": self.batch_size, "com_oversample": self.com_oversample}
        for name, value in positive.items():
            if value < 1:
                raise ValueError(f"sampler.{name}: expected an integer >= 1, got {value}")
        if self.friction < 0:
            raise ValueError(f"sampler.friction: expected >= 0, got {self.friction}")
        if self.min_contact_spacing < 0 or not self.com_sigma > 0:
            raise ValueError("sampler.min_contact_spacing must be >= 0 and sampler.com_sigma > 0")
        if self.approaches_per_pair > self.num_approaches:
            raise ValueError("sampler.approaches_per_pair must not exceed sampler.num_approaches")


# ------------------------------------------------------------------------------------------ geometry helpers


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _perpendicular(v: np.ndarray) -> np.ndarray:
    """(N, 3) unit vectors perpendicular to unit rows of ``v`` (deterministic)."""
    ref = np.where(np.abs(v[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    return _unit(np.cross(v, ref))


def cone_axes(inward: np.ndarray, friction: float, rng: np.random.Generator) -> np.ndarray:
    """Directions drawn uniformly (by solid angle) in the cone of half-angle atan(mu) about ``inward``.

    Args:
        inward: (N, 3) unit cone axes (the inward normals -n).
        friction: mu >= 0.
        rng: Random generator.

    Returns:
        (N, 3) unit directions.
    """
    n = len(inward)
    cos_max = np.cos(np.arctan(friction))
    cos_t = 1.0 - rng.random(n) * (1.0 - cos_max)
    sin_t = np.sqrt(np.maximum(1.0 - cos_t**2, 0.0))
    phi = rng.random(n) * 2 * np.pi
    t1 = _perpendicular(inward)
    t2 = np.cross(inward, t1)
    return _unit(cos_t[:, None] * inward + sin_t[:, None] * (np.cos(phi)[:, None] * t1 + np.sin(phi)[:, None] * t2))


def _clamp_to_cone(direction: np.ndarray, inward: np.ndarray, friction: float) -> np.ndarray:
    """Rotate each direction towards its cone axis until it lies inside the cone of half-angle atan(mu)."""
    alpha = np.arctan(friction)
    cos_a = np.clip(np.sum(direction * inward, axis=1), -1.0, 1.0)
    outside = cos_a < np.cos(alpha)
    tangent = direction - cos_a[:, None] * inward
    tn = np.linalg.norm(tangent, axis=1, keepdims=True)
    tangent = np.where(tn > 1e-12, tangent / np.maximum(tn, 1e-300), _perpendicular(inward))
    clamped = np.cos(alpha) * inward + np.sin(alpha) * tangent
    return np.where(outside[:, None], clamped, direction)


def approach_directions(axes: np.ndarray, num: int, start: np.ndarray) -> np.ndarray:
    """Approach directions evenly spaced about each closing axis.

    Args:
        axes: (N, 3) unit closing axes.
        num: directions per axis.
        start: (N,) start angle, rad.

    Returns:
        (N, num, 3) unit approaches perpendicular to their axes.
    """
    u = _perpendicular(axes)
    v = np.cross(axes, u)
    theta = start[:, None] + 2 * np.pi * np.arange(num)[None] / num
    return np.cos(theta)[..., None] * u[:, None] + np.sin(theta)[..., None] * v[:, None]


def pair_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance between contact pairs: min over jaw assignments of the larger contact-to-contact distance.

    Args:
        a: (2, 3) one pair; b: (M, 2, 3) pairs.

    Returns:
        (M,) distances, m.
    """
    same = np.maximum(np.linalg.norm(b[:, 0] - a[0], axis=1), np.linalg.norm(b[:, 1] - a[1], axis=1))
    swap = np.maximum(np.linalg.norm(b[:, 0] - a[1], axis=1), np.linalg.norm(b[:, 1] - a[0], axis=1))
    return np.minimum(same, swap)


# ------------------------------------------------------------------------------------------ strategies


@dataclass(frozen=True)
class _Context:
    mesh: trimesh.Trimesh
    center_mass: np.ndarray
    rho: float
    cfg: SamplerConfig


def _draw_surface(ctx: _Context, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    points, faces = trimesh.sample.sample_surface(ctx.mesh, count, seed=rng)
    return np.asarray(points, dtype=np.float64), np.asarray(ctx.mesh.face_normals[faces], dtype=np.float64)


def _antipodal(ctx: _Context, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    points, normals = _draw_surface(ctx, count, rng)
    return points, cone_axes(-normals, ctx.cfg.friction, rng)


def _com_aligned(ctx: _Context, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    pool, normals = _draw_surface(ctx, count * ctx.cfg.com_oversample, rng)
    offset = ctx.center_mass - pool
    d = np.linalg.norm(np.cross(offset, normals), axis=1)  # centre of mass to the normal line
    weight = np.exp(-0.5 * (d / (ctx.cfg.com_sigma * ctx.rho)) ** 2) + 1e-12
    pick = rng.choice(len(pool), size=count, replace=False, p=weight / weight.sum())
    pick.sort()
    points, normals, offset = pool[pick], normals[pick], offset[pick]
    dist = np.linalg.norm(offset, axis=1, keepdims=True)
    towards = np.where(dist > 1e-12, offset / np.maximum(dist, 1e-300), -normals)
    return points, _clamp_to_cone(towards, -normals, ctx.cfg.friction)


_STRATEGIES: dict[str, Callable[[_Context, int, np.random.Generator], tuple[np.ndarray, np.ndarray]]] = {
    "antipodal": _antipodal,
    "com_aligned": _com_aligned,
}


# ------------------------------------------------------------------------------------------ the sampler


def _in_cone(normals: np.ndarray, axes: np.ndarray, friction: float) -> np.ndarray:
    """(N,) both contacts' forces (-n) within the friction cone about the jaw closing directions."""
    cos_max = np.cos(np.arctan(friction)) - 1e-12
    c0 = -np.sum(normals[:, 0] * axes, axis=1)  # -x jaw pushes along +x: needs -n0 . x >= cos
    c1 = np.sum(normals[:, 1] * axes, axis=1)  # +x jaw pushes along -x: needs n1 . x >= cos
    with np.errstate(invalid="ignore"):
        return (c0 >= cos_max) & (c1 >= cos_max)


def _candidate_pairs(ctx: _Context, gripper: GripperSpec, count: int, rng: np.random.Generator):
    """Contact pairs from ``count`` surface points: (centres, axes, contacts, normals, widths) that pass."""
    cfg = ctx.cfg
    p1, axes = _STRATEGIES[cfg.strategy](ctx, count, rng)
    caster = ray_caster(ctx.mesh, cfg.contacts.ray_backend)
    # opposite contact: where the line p1 + t axis leaves the object
    _, t = caster.first_hits(p1 + 1e-9 * axes, axes, max_distance=gripper.max_opening)
    ok = np.isfinite(t)
    p1, axes, t = p1[ok], axes[ok], t[ok]
    line = ContactConfig(open_width=cfg.contacts.open_width, ray_backend=cfg.contacts.ray_backend)
    # contacts from the open jaws about the chord midpoint, then again about the midpoint of those contacts
    # (the grasp centre); a pair counts only if the second pass finds the same contacts
    centers = p1 + 0.5 * t[:, None] * axes
    res = find_contacts(ctx.mesh, grasp_poses(centers, axes, _perpendicular(axes)), gripper, line, caster=caster)
    keep = res.valid & _in_cone(res.normals, axes, cfg.friction)
    axes, first = axes[keep], res.points[keep]
    centers = first.mean(axis=1)
    res = find_contacts(ctx.mesh, grasp_poses(centers, axes, _perpendicular(axes)), gripper, line, caster=caster)
    with np.errstate(invalid="ignore"):
        same = np.all(np.linalg.norm(res.points - first, axis=2) < 1e-9, axis=1)
    keep = res.valid & same & _in_cone(res.normals, axes, cfg.friction)
    return centers[keep], axes[keep], res.points[keep], res.normals[keep], res.width[keep]


def sample_antipodal_grasps(obj: Any, gripper: GripperSpec, cfg: SamplerConfig | None = None,
                            rng: np.random.Generator | None = None, *, T_table_obj: Any = None) -> GraspBatch:
    """Sample collision-free antipodal grasps on an object.

    Args:
        obj: GraspableObject (mesh, center_mass, rho), object frame.
        gripper: Gripper spec.
        cfg: SamplerConfig.
        rng: Random generator (required; the result depends only on it, the object, gripper and cfg).
        T_table_obj: Optional (4, 4) pose of the object on a table (plane z = 0): grasps whose gripper would
            go through the table on the approach are dropped.

    Returns:
        GraspBatch (object frame) of at most ``cfg.num_grasps`` valid grasps, in acceptance order.
    """
    cfg = cfg or SamplerConfig()
    if not isinstance(rng, np.random.Generator):
        raise GraspError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    mesh = getattr(obj, "mesh", None)
    if not isinstance(mesh, trimesh.Trimesh):
        raise GraspError(f"obj: expected a GraspableObject with a trimesh mesh, got {type(obj).__name__}")
    ctx = _Context(mesh=mesh, center_mass=np.asarray(obj.center_mass, dtype=np.float64), rho=float(obj.rho),
                   cfg=cfg)
    checker = CollisionChecker(mesh, gripper, cfg.collision)
    accepted: list[GraspBatch] = []
    pairs = np.zeros((0, 2, 3))
    num_pairs_wanted = -(-cfg.num_grasps // cfg.approaches_per_pair)
    attempts = 0
    while attempts < cfg.max_attempts and len(pairs) < num_pairs_wanted:
        count = min(cfg.batch_size, cfg.max_attempts - attempts)
        attempts += count
        centers, axes, contacts, normals, widths = _candidate_pairs(ctx, gripper, count, rng)
        starts = rng.random(len(centers)) * (2 * np.pi / cfg.num_approaches)
        if len(centers) == 0:
            continue
        # candidates in order, in blocks sized to what is still missing, so collision tests stop early
        pos = 0
        while pos < len(centers) and len(pairs) < num_pairs_wanted:
            block = np.arange(pos, min(len(centers), pos + max(16, 2 * (num_pairs_wanted - len(pairs)))))
            pos = block[-1] + 1
            far = np.array([len(pairs) == 0 or pair_distance(contacts[i], pairs).min() >= cfg.min_contact_spacing
                            for i in block], dtype=bool)
            idx = block[far]
            approaches = approach_directions(axes[idx], cfg.num_approaches, starts[idx])
            chosen = _free_approaches(checker, centers[idx], axes[idx], approaches, cfg.approaches_per_pair,
                                      T_table_obj)
            for j, i in enumerate(idx):
                if len(pairs) >= num_pairs_wanted:
                    break
                if not chosen[j] or (len(pairs) and pair_distance(contacts[i], pairs).min()
                                     < cfg.min_contact_spacing):
                    continue
                z = np.stack(chosen[j])
                k = len(z)
                T = grasp_poses(np.repeat(centers[i:i + 1], k, 0), np.repeat(axes[i:i + 1], k, 0), z)
                accepted.append(GraspBatch(T, np.repeat(widths[i], k), np.repeat(contacts[i:i + 1], k, 0),
                                           np.repeat(normals[i:i + 1], k, 0), np.ones(k, bool)))
                pairs = np.concatenate([pairs, contacts[i:i + 1]])
    batch = concatenate(accepted)
    if cfg.contacts.pad_grid > 1 and len(batch):
        batch = _refind(batch, mesh, gripper, cfg)
    return batch[: cfg.num_grasps]


def _free_approaches(checker: CollisionChecker, centers: np.ndarray, axes: np.ndarray, approaches: np.ndarray,
                     keep: int, T_table_obj: Any) -> list[list[np.ndarray]]:
    """Up to ``keep`` collision-free approaches per pair, trying them in order (one batched test per step)."""
    chosen: list[list[np.ndarray]] = [[] for _ in range(len(centers))]
    todo = np.arange(len(centers))
    for k in range(approaches.shape[1]):
        if len(todo) == 0:
            break
        T = grasp_poses(centers[todo], axes[todo], approaches[todo, k])
        free = ~checker(T, T_table_obj)
        for i in todo[free]:
            chosen[i].append(approaches[i, k])
        todo = np.array([i for i in todo if len(chosen[i]) < keep], dtype=int)
    return chosen


def _refind(batch: GraspBatch, mesh: trimesh.Trimesh, gripper: GripperSpec, cfg: SamplerConfig) -> GraspBatch:
    """Re-find contacts with the configured pad grid; drop grasps that then fail or leave the cone."""
    res = find_contacts(mesh, batch.T_obj_grasp, gripper, cfg.contacts)
    keep = res.valid & _in_cone(res.normals, batch.axes, cfg.friction)
    out = GraspBatch(batch.T_obj_grasp, res.width, res.points, res.normals, res.valid)
    return out[keep]
