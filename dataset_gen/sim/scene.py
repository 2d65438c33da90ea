"""Clutter scenes on a table in pybullet: objects piled (dropped into a box), packed (upright, side by side), or
dropped into a bin or a tray that stays.

Closed-loop benchmark stage (VGN / GIGA clutter removal): :mod:`models.benchmark.clutter` builds one scene per
round here, renders it with :mod:`dataset_gen.observe.render`, executes grasps in a separate
:class:`~dataset_gen.sim.world.PhysicsWorld` with the other objects present, and writes the outcome back.

World frame = table frame: the table top is z = 0 and the square workspace ``|x|, |y| <= workspace_size / 2`` is
centred on the origin. Object poses are ``T_world_obj`` (mesh frame, 4 x 4, metres). Scenes are simulated with
the bodies of the physics check (convex pieces, centre-of-mass base frames, the protocol's friction, time step and
solver iterations) so a settled scene stays at rest when it is copied into the trial world.

``pile`` (VGN): a square box of walls stands in the middle of the workspace; objects are dropped one after another
from ``drop_height`` at uniformly random orientations over the middle third, each settling before the next; the
box is removed and the pile settles. ``packed`` (VGN): each object in a stable pose (drawn by its probability) at
a uniformly random yaw and position, placed only where it stays ``packed_gap`` clear of every placed object, at
most ``packed_attempts`` tries each; objects that never fit are left out. After settling, objects whose centre of
mass left the workspace are removed. Every random draw comes from the caller's ``numpy.random.Generator``.

``bin`` and ``tray`` (VGN's pile with the box kept; the bins of Dex-Net 4.0's heaps): a container of four static
walls (:mod:`dataset_gen.sim.container`; its floor is the table) stands centred on the origin; objects are dropped
one after another at uniformly random orientations over its inner footprint less ``drop_margin`` (so some come to
lean on a wall), from ``drop_height`` or higher where the walls need it, each settling before the next. The walls
stay: they are static bodies of the scene's physics, rendered in every view (segment id :data:`CONTAINER_ID`),
returned by :meth:`ClutterScene.walls` for the trial (``run_trial(..., obstacles=...)``) and by
:meth:`SceneConfig.walls` for callers without a scene. They are never an object (no uid, never removed). Objects
whose centre of mass left the container's inner footprint are removed (instead of the workspace's).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import pybullet

from dataset_gen.gripper import GripperSpec
from dataset_gen.objects import GraspableObject
from dataset_gen.observe.noise import NoiseConfig, apply_depth_noise
from dataset_gen.observe.render import OBJECT_ID_START, render_depth
from dataset_gen.observe.viewpoints import CameraConfig, sample_views
from dataset_gen.sim.config import PhysicsConfig, PhysicsError
from dataset_gen.sim.container import StaticBox, box_mesh, container_walls, spawn_static_box
from dataset_gen.sim.hand import pose_to_pq, pq_to_pose
from dataset_gen.sim.world import PhysicsWorld

__all__ = ["SceneKind", "SCENE_KINDS", "CONTAINER_KINDS", "CONTAINER_ID", "SceneConfig", "SceneObject", "SceneView",
           "ClutterScene", "random_rotation"]

SceneKind = Literal["pile", "packed", "bin", "tray"]
SCENE_KINDS: tuple[str, ...] = ("pile", "packed", "bin", "tray")
CONTAINER_KINDS: tuple[str, ...] = ("bin", "tray")
"""Scene kinds whose container stays in the scene (its walls static, rendered, obstacles of every grasp)."""

CONTAINER_ID = 2**31 - 1
"""Segment id of the container's walls in a :class:`SceneView` (far above any ``OBJECT_ID_START + uid``; not in
:attr:`SceneView.mask`)."""


@dataclass(frozen=True)
class SceneConfig:
    """How clutter scenes are built (lengths in metres, times in seconds, speeds in m/s and rad/s).

    Attributes:
        workspace_size: Side of the square workspace centred on the origin (VGN: 0.30).
        pile_box_size: Inner side of the pile's box of walls.
        pile_box_height: Height of its walls.
        drop_height: Height of each dropped object's centre of mass above the table.
        drop_settle_time: Longest wait for a dropped object to come to rest before the next drop.
        packed_attempts: Placement tries per object in a packed scene (VGN: 12).
        packed_margin: Packed centres of mass are drawn this far inside the workspace border.
        packed_gap: Smallest distance a packed object keeps from every placed one when placed.
        settle_time: Longest settling of the whole scene (after the box is removed, after each grasp).
        settle_check: Time between two rest checks while settling.
        rest_speed: Every body slower than this (linear) counts as at rest.
        rest_angular_speed: ... and slower than this (angular).
        outside_height: A centre of mass below this z counts as off the table (removed like one off the workspace).
        bin_size: Inner side lengths of the ``bin`` along world x and y. Dex-Net 4.0's bin (the "yumi_bin" of its
            heaps, ``data/bin/collision/bin.obj`` of BerkeleyAutomation/sd-maskrcnn) has a 0.45 x 0.37 m floor,
            a 0.62 x 0.42 m opening and 0.155 m sloped walls; this one keeps its aspect and depth to width ratio
            at the scale of the 0.65-0.75 m Dex-Net 2.0 camera, whose 0.48 m short field at the rim holds the
            whole bin at any roll.
        bin_height: Height of the bin's walls.
        tray_size: Inner side lengths of the ``tray``.
        tray_height: Height of the tray's walls (low: a few cm).
        wall_thickness: Thickness of the container walls.
        drop_margin: Container scenes drop objects' centres of mass at least this far inside the walls.
    """

    workspace_size: float = 0.30
    pile_box_size: float = 0.18
    pile_box_height: float = 0.15
    drop_height: float = 0.20
    drop_settle_time: float = 1.0
    packed_attempts: int = 12
    packed_margin: float = 0.05
    packed_gap: float = 0.002
    settle_time: float = 3.0
    settle_check: float = 0.1
    rest_speed: float = 0.01
    rest_angular_speed: float = 0.2
    outside_height: float = -0.02
    bin_size: tuple[float, float] = (0.36, 0.27)
    bin_height: float = 0.12
    tray_size: tuple[float, float] = (0.36, 0.27)
    tray_height: float = 0.04
    wall_thickness: float = 0.01
    drop_margin: float = 0.04

    def __post_init__(self) -> None:
        positive = ("workspace_size", "pile_box_size", "pile_box_height", "drop_height", "settle_check",
                    "rest_speed", "rest_angular_speed", "bin_height", "tray_height", "wall_thickness")
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise PhysicsError(f"scene.{name}: expected a finite number > 0, got {v!r}")
        for name in ("drop_settle_time", "packed_margin", "packed_gap", "settle_time"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise PhysicsError(f"scene.{name}: expected a finite number >= 0, got {v!r}")
        if self.packed_attempts < 1:
            raise PhysicsError(f"scene.packed_attempts: expected >= 1, got {self.packed_attempts}")
        if not 2 * self.packed_margin < self.workspace_size:
            raise PhysicsError(f"scene.packed_margin: expected < workspace_size / 2, got {self.packed_margin}")
        for name in ("bin_size", "tray_size"):
            v = tuple(getattr(self, name))
            if len(v) != 2 or not all(math.isfinite(x) and x > 0 for x in v):
                raise PhysicsError(f"scene.{name}: expected two finite numbers > 0 (x, y), got {list(v)}")
            if not (math.isfinite(self.drop_margin) and 0 <= 2 * self.drop_margin < min(v)):
                raise PhysicsError(f"scene.drop_margin: expected >= 0 and < half the smaller side of {name} "
                                   f"{list(v)}, got {self.drop_margin}")

    def container_size(self, kind: str) -> tuple[float, float, float] | None:
        """(inner x, inner y, wall height) of the container of scene ``kind``, m; None for a kind without one."""
        sizes = {"bin": (*self.bin_size, self.bin_height), "tray": (*self.tray_size, self.tray_height)}
        return sizes.get(kind)

    def walls(self, kind: str) -> tuple[StaticBox, ...]:
        """The container walls of scene ``kind`` in the world (table) frame; () for ``pile`` and ``packed``."""
        size = self.container_size(kind)
        if size is None:
            return ()
        return container_walls(size[:2], size[2], self.wall_thickness)


@dataclass(frozen=True, eq=False)
class SceneObject:
    """One object of a scene.

    Attributes:
        uid: Index of the object in the round (stable while objects are removed).
        obj: The object.
        T_world_obj: (4, 4) its pose (mesh frame) when the scene was last read.
    """

    uid: int
    obj: GraspableObject
    T_world_obj: np.ndarray


@dataclass(frozen=True, eq=False)
class SceneView:
    """One rendered view of a scene.

    Attributes:
        depth: (H, W) float32 depth along camera z, m (0: no reading), noise applied if configured.
        segmentation: (H, W) int32 ids: 0 background, 1 table, ``OBJECT_ID_START + uid`` for object ``uid``,
            :data:`CONTAINER_ID` on a container wall.
        K: (3, 3) intrinsics.
        T_world_cam: (4, 4) camera pose (OpenCV camera frame).
        clean_depth: (H, W) float32 the same render before the noise (``depth`` itself when no noise applies);
            :meth:`ClutterScene.render` always sets it (None only in views built by hand).
    """

    depth: np.ndarray
    segmentation: np.ndarray
    K: np.ndarray
    T_world_cam: np.ndarray
    clean_depth: np.ndarray | None = None

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool: pixels on any object (container walls are not objects)."""
        return (self.segmentation >= OBJECT_ID_START) & (self.segmentation != CONTAINER_ID)

    @property
    def container_mask(self) -> np.ndarray:
        """(H, W) bool: pixels on a container wall."""
        return self.segmentation == CONTAINER_ID


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random (3, 3) rotation (a normalised Gaussian quaternion)."""
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    return np.asarray(pybullet.getMatrixFromQuaternion(q.tolist()), dtype=float).reshape(3, 3)


def _yaw(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class ClutterScene:
    """A clutter scene in its own pybullet client (a :class:`PhysicsWorld` whose hand is parked far away).

    Args:
        physics: The physics protocol (its bodies, friction, time step, solver; the mode is forced to table).
        gripper: The gripper (only parked: the grasps run in the benchmark's trial world).
        cfg: Scene settings.

    Use as a context manager or call :meth:`close`.
    """

    def __init__(self, physics: PhysicsConfig | None = None, gripper: GripperSpec | None = None,
                 cfg: SceneConfig | None = None) -> None:
        self.physics = replace(physics or PhysicsConfig(), mode="table", reset="reuse", rebuild_every=0)
        self.cfg = cfg or SceneConfig()
        self.world = PhysicsWorld(self.physics, gripper)
        self._bodies: dict[int, tuple[int, np.ndarray, GraspableObject]] = {}  # uid -> (body, T_obj_base, obj)
        self._walls: list[int] = []  # the pile's temporary box
        self._kind: str | None = None  # kind of the last generated scene
        self._container: tuple[StaticBox, ...] = ()  # the walls that stay (bin, tray)
        self.clear()

    # --- lifecycle -----------------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        self.world.close()

    def __enter__(self) -> ClutterScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- state ---------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._bodies)

    @property
    def uids(self) -> list[int]:
        """Uids of the objects present, ascending."""
        return sorted(self._bodies)

    def _pose(self, uid: int) -> np.ndarray:
        body, T_obj_base, _ = self._bodies[uid]
        T_world_base = pq_to_pose(*self.world.client.getBasePositionAndOrientation(body))
        return T_world_base @ np.linalg.inv(T_obj_base)

    def objects(self) -> list[SceneObject]:
        """The objects present with their current poses, by uid."""
        return [SceneObject(u, self._bodies[u][2], self._pose(u)) for u in self.uids]

    @property
    def kind(self) -> str | None:
        """Kind of the last generated scene (None before the first)."""
        return self._kind

    def walls(self) -> tuple[StaticBox, ...]:
        """The container walls standing in the scene, world frame (() unless a ``bin`` or ``tray`` scene): pass
        them to every trial of this scene (``PhysicsWorld.run_trial(..., obstacles=scene.walls())``)."""
        return self._container

    def clear(self) -> None:
        """Remove every object and the pile's box: the client is reset and rebuilt (the container's walls too), so
        what happens next does not depend on what ran before (bodies and collision shapes are created in the same
        order every time)."""
        self.world._build_static()
        self._bodies.clear()
        self._walls = []
        c = self.world.client
        c.setGravity(0.0, 0.0, -self.physics.gravity)
        c.setPhysicsEngineParameter(fixedTimeStep=self.physics.time_step)
        self.world.hand.reset(_lifted(50.0), self.world.gripper.max_opening)  # parked far above
        self._container_bodies = [spawn_static_box(c, w, self.physics.table_friction) for w in self._container]

    def _spawn(self, uid: int, obj: GraspableObject, T_world_obj: np.ndarray) -> int:
        mu = self.physics.mu if obj.friction is None else float(obj.friction)  # the object's own friction
        body, T_obj_base = self.world.spawn_object(obj, T_world_obj, mu, replace=False)
        self._bodies[uid] = (body, T_obj_base, obj)
        return body

    def load(self, objects: Sequence[SceneObject]) -> None:
        """Replace the scene by ``objects`` at their poses, at rest (e.g. a saved initial state); the container of
        the last generated scene stays."""
        self.clear()
        for o in objects:
            self._spawn(o.uid, o.obj, o.T_world_obj)

    def set_poses(self, poses: dict[int, np.ndarray]) -> None:
        """Teleport objects (uid -> (4, 4) ``T_world_obj``) and zero their velocities."""
        c = self.world.client
        for uid, T in poses.items():
            body, T_obj_base, _ = self._bodies[uid]
            pos, quat = pose_to_pq(np.asarray(T, dtype=float) @ T_obj_base)
            c.resetBasePositionAndOrientation(body, pos, quat)
            c.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])

    def remove(self, uid: int) -> None:
        """Take object ``uid`` out of the scene."""
        body, _, _ = self._bodies.pop(uid)
        self.world.client.removeBody(body)

    # --- physics -------------------------------------------------------------------------------
    def at_rest(self) -> bool:
        """Whether every object moves slower than the rest thresholds."""
        c, cfg = self.world.client, self.cfg
        for body, _, _ in self._bodies.values():
            v, w = c.getBaseVelocity(body)
            if np.linalg.norm(v) > cfg.rest_speed or np.linalg.norm(w) > cfg.rest_angular_speed:
                return False
        return True

    def settle(self, max_time: float | None = None) -> bool:
        """Step until every object is at rest or ``max_time`` (default ``cfg.settle_time``) has passed.

        Returns:
            Whether the scene came to rest (checked every ``cfg.settle_check``).
        """
        c = self.world.client
        limit = self.cfg.settle_time if max_time is None else max_time
        chunk = self.physics.steps(self.cfg.settle_check)
        for _ in range(max(int(math.ceil(limit / self.cfg.settle_check - 1e-9)), 1)):
            for _ in range(chunk):
                c.stepSimulation()
            if self.at_rest():
                return True
        return False

    def remove_outside(self) -> list[int]:
        """Remove objects whose centre of mass left the workspace, or the container's inner footprint in a ``bin``
        or ``tray`` scene (or fell below the table); returns their uids."""
        size = self.cfg.container_size(self._kind or "") if self._container else None
        hx, hy = (size[0] / 2.0, size[1] / 2.0) if size else (self.cfg.workspace_size / 2.0,) * 2
        gone = []
        for u in self.uids:
            body = self._bodies[u][0]
            p, _ = self.world.client.getBasePositionAndOrientation(body)
            if abs(p[0]) > hx or abs(p[1]) > hy or p[2] < self.cfg.outside_height:
                self.remove(u)
                gone.append(u)
        return gone

    def min_distance(self, search: float = 0.01) -> float:
        """Smallest signed distance between any two objects, or an object and the table or a container wall, m
        (negative: overlap).

        Pairs farther apart than ``search`` are not looked at (``inf`` when none is closer).
        """
        c, best = self.world.client, math.inf
        bodies = [self._bodies[u][0] for u in self.uids]
        pairs = [(a, b) for i, a in enumerate(bodies) for b in bodies[i + 1:]]
        pairs += [(a, s) for a in bodies for s in [self.world.table, *self._container_bodies]]
        for a, b in pairs:
            for p in c.getClosestPoints(a, b, search):
                best = min(best, float(p[8]))
        return best

    # --- building ------------------------------------------------------------------------------
    def generate(self, kind: SceneKind, objects: Sequence[GraspableObject], rng: np.random.Generator) -> list[int]:
        """Build a fresh scene of ``objects`` (uids 0..n-1 in that order), settle it, drop what left the workspace
        (the container's footprint in a ``bin`` or ``tray`` scene, whose walls then stay: :meth:`walls`).

        Returns:
            The uids of the objects in the scene.
        """
        builders = {"pile": self._pile, "packed": self._packed, "bin": self._drop_in, "tray": self._drop_in}
        if kind not in builders:
            raise PhysicsError(f"scene kind: expected one of {list(SCENE_KINDS)}, got {kind!r}")
        self._kind, self._container = kind, self.cfg.walls(kind)
        self.clear()
        builders[kind](objects, rng)
        self.settle()
        self.remove_outside()
        return self.uids

    def _pile(self, objects: Sequence[GraspableObject], rng: np.random.Generator) -> None:
        cfg = self.cfg
        self._add_walls()
        third = cfg.workspace_size / 6.0
        for uid, obj in enumerate(objects):
            T = np.eye(4)
            T[:3, :3] = random_rotation(rng)
            com = np.array([*rng.uniform(-third, third, size=2), cfg.drop_height])
            T[:3, 3] = com - T[:3, :3] @ np.asarray(obj.center_mass, dtype=float)
            self._spawn(uid, obj, T)
            self.settle(cfg.drop_settle_time)
        self._remove_walls()

    def _drop_in(self, objects: Sequence[GraspableObject], rng: np.random.Generator) -> None:
        """Drop the objects one by one into the container (its walls already stand), each settling before the next.

        Each centre of mass starts uniformly over the inner footprint less ``drop_margin``, at ``drop_height`` or,
        where the walls are taller, high enough that the object's simulated shape clears their top by 1 cm.
        """
        cfg = self.cfg
        size = cfg.container_size(self._kind or "")
        assert size is not None
        reach = np.array([size[0], size[1]]) / 2.0 - cfg.drop_margin
        top = max(w.top for w in self._container)
        for uid, obj in enumerate(objects):
            T = np.eye(4)
            T[:3, :3] = random_rotation(rng)
            com_obj = np.asarray(obj.center_mass, dtype=float)
            radius = float(np.linalg.norm(self.world.pieces(obj).vertices - com_obj, axis=1).max())
            com = np.array([*rng.uniform(-reach, reach), max(cfg.drop_height, top + radius + 0.01)])
            T[:3, 3] = com - T[:3, :3] @ com_obj
            self._spawn(uid, obj, T)
            self.settle(cfg.drop_settle_time)

    def _packed(self, objects: Sequence[GraspableObject], rng: np.random.Generator) -> None:
        cfg, c = self.cfg, self.world.client
        reach = cfg.workspace_size / 2.0 - cfg.packed_margin
        for uid, obj in enumerate(objects):
            probs = np.asarray(obj.stable_probs, dtype=float)
            verts = self.world.pieces(obj).vertices
            com = np.asarray(obj.center_mass, dtype=float)
            for _ in range(cfg.packed_attempts):
                pose = int(rng.choice(len(probs), p=probs / probs.sum()))
                yaw = float(rng.uniform(0.0, 2.0 * math.pi))
                xy = rng.uniform(-reach, reach, size=2)
                T = np.eye(4)
                T[:3, :3] = _yaw(yaw) @ np.asarray(obj.stable_poses[pose], dtype=float)[:3, :3]
                T[:2, 3] = xy - (T[:3, :3] @ com)[:2]
                T[2, 3] = -float((verts @ T[2, :3]).min()) + 1e-4  # lowest simulated point just above the table
                body = self._spawn(uid, obj, T)
                others = [b for u, (b, _, _) in self._bodies.items() if u != uid]
                if not any(c.getClosestPoints(body, b, cfg.packed_gap) for b in others):
                    break
                self.remove(uid)

    def _add_walls(self) -> None:
        c, cfg = self.world.client, self.cfg
        half, h, t = cfg.pile_box_size / 2.0, cfg.pile_box_height, 0.01
        for sx, sy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            extents = [t / 2, half + t, h / 2] if sx else [half + t, t / 2, h / 2]
            shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=extents)
            pos = [sx * (half + t / 2), sy * (half + t / 2), h / 2]
            wall = c.createMultiBody(0.0, shape, -1, pos)
            c.changeDynamics(wall, -1, lateralFriction=0.2, restitution=0.0)
            self._walls.append(wall)

    def _remove_walls(self) -> None:
        for wall in self._walls:
            self.world.client.removeBody(wall)
        self._walls = []

    # --- observation ---------------------------------------------------------------------------
    def render(self, camera: CameraConfig, noise: NoiseConfig, rng: np.random.Generator,
               T_world_cam: np.ndarray | None = None) -> SceneView:
        """Render one depth image and segmentation of the scene.

        Args:
            camera: Intrinsics and view sphere; the view looks at the workspace centre (table origin).
            noise: Depth noise (applied when enabled).
            rng: Draws the view (unless ``T_world_cam`` is given) and the noise.
            T_world_cam: (4, 4) a fixed camera pose instead of a drawn one.
        """
        if T_world_cam is None:
            T_world_cam = sample_views(camera, 1, rng, target=(0.0, 0.0, 0.0))[0]
        meshes = [(box_mesh(w), CONTAINER_ID) for w in self._container]
        for o in self.objects():
            mesh = o.obj.mesh.copy()
            mesh.apply_transform(o.T_world_obj)
            if OBJECT_ID_START + o.uid >= CONTAINER_ID:
                raise PhysicsError(f"scene object uid {o.uid}: too large for a segment id below CONTAINER_ID")
            meshes.append((mesh, OBJECT_ID_START + o.uid))
        cam = camera.camera(T_world_cam)
        clean, seg = render_depth(meshes, cam, table_half_extent=max(1.0, self.cfg.workspace_size))
        depth = apply_depth_noise(clean, noise, rng) if noise.enabled else clean
        return SceneView(depth=depth, segmentation=seg, K=cam.K, T_world_cam=np.asarray(T_world_cam, dtype=float),
                         clean_depth=clean)


def _lifted(z: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = z
    return T
