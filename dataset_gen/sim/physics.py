"""Physics check of parallel-jaw grasps in pybullet: approach, close, lift, shake (ACRONYM style, on a CPU).

One :class:`PhysicsWorld` owns one pybullet DIRECT client (one per worker process) and runs trials one after
another in it. A trial (:meth:`PhysicsWorld.run_trial`):

1. scene: the object (convex pieces from :mod:`dataset_gen.sim.decompose`; base frame at the centre of mass along
   the principal axes, mass and inertia from the object) and, in ``table`` mode, the z = 0 table with the object
   resting on it in the stable pose ``T_table_obj`` (the decomposed shape's lowest point at z = 0). The grasp
   goes into the world as ``T_world_obj @ T_obj_grasp``. ``floating`` mode (ACRONYM): no table, and no gravity
   until the jaws have closed;
2. settle (table mode): ``settle_time`` at rest; moving more than ``settle_tolerance`` is ``UNSTABLE``;
3. approach: the hand (:class:`~dataset_gen.sim.hand.SimGripper`, jaws open) is swept kinematically from
   ``pregrasp_offset`` back along the approach axis to the grasp, checked every ``approach_step``; the hand
   touching the object or the table (closest distance <= 0) is ``APPROACH_COLLISION``;
4. close: the fingers close at ``close_speed`` down to ``width + open_margin``, then at ``contact_speed`` (and
   with the fine ``contact_time_step``) until one touches; from the touch the finger force ramps to exactly
   ``max_force`` over ``force_ramp_time``; closing ends when the fingers stall (``stall_speed`` for
   ``stall_time``) or meet, then they squeeze ``squeeze_time`` more. Not both fingers on the object is
   ``NO_CONTACT``;
5. lift: the hand rises ``lift_height`` along world +z (cosine profile, mean ``lift_speed``); the object not
   held by both fingers, or still on the table, is ``SLIPPED_LIFT``;
6. shake: ``shake_cycles`` sine cycles along the approach axis and about the closing axis (through the grasp
   centre), at once (``shake_mode="combined"``) or one after the other, then ``hold_time`` still; the object
   not held by both fingers at the end is ``DROPPED_SHAKE``.

The object's motion relative to the hand is reported ACRONYM style over the closing (start of closing to end of
squeeze) and over the shake (end of lift to the end): displacement of its centre of mass in the hand frame (m)
and rotation angle in the hand frame (rad), NaN for a phase not reached. The object moving faster than
``max_object_speed`` (or turning NaN) at any check is ``UNSTABLE`` (all motions NaN).

Friction: Bullet combines lateral friction as the PRODUCT of the two bodies' coefficients, so the object gets
``mu`` and the pads ``GripperSpec.friction``: the effective pad-object friction is ``mu * gripper.friction``
(``mu`` for the default pads of 1.0); the table gets ``table_friction`` (object-table: ``mu * table_friction``).
Spinning friction (the simulator's soft-finger torsion) combines as ``s_obj * mu_pad + s_pad * mu_obj``; the
pads have none, so the object's ``spinning_friction`` (default ``2/3 * torsion_radius * mu``, the torsional
friction of a uniformly pressed disc) times the pad friction is what resists spinning about the jaw axis.

Time steps: contact under a 70 N squeeze on 50 g objects is stiff. Calibrated against a 1 kHz / 2 kHz,
50-iteration reference on random_urdfs objects (docs/physics.md), the default 240 Hz (free closing) and 480 Hz
(everything in contact) with 20 solver iterations agree with it on ~98% of the outcomes.

Determinism: the same config, object, grasp and noise draw give bit-identical results whatever ran before in
the world. ``reset="reuse"`` (default, ~10% faster) keeps the hand and table bodies, re-creates the object body
from the client's cached collision shape and resets every state (Bullet sorts the overlapping pairs, so no
history leaks in), and rebuilds the scene every ``rebuild_every`` trials to give back what pybullet leaks per
removed body; ``reset="rebuild"`` clears the client (``resetSimulation``) and rebuilds the scene every trial.
Both give identical results.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import pybullet
from pybullet_utils import bullet_client

from dataset_gen.analytic.robust import RobustConfig, perturbed_poses
from dataset_gen.gripper import GripperError, GripperSpec
from dataset_gen.objects import GraspableObject
from dataset_gen.sim.decompose import ConvexPieces, DecompositionConfig, convex_pieces
from dataset_gen.sim.hand import SimGripper, pose_to_pq, pq_to_pose

__all__ = [
    "PhysicsConfig",
    "PhysicsNoiseConfig",
    "PhysicsError",
    "FailureReason",
    "TrialResult",
    "PhysicsWorld",
    "physics_labels",
    "save_trial_strip",
    "PHYSICS_LABEL_KEYS",
]

CHECK_EVERY = 4  # steps between blow-up checks of the object's speed

PHYSICS_LABEL_KEYS = (
    "physics/success_rate",
    "physics/success",
    "physics/failure_reason",
    "physics/closing_motion_lin",
    "physics/closing_motion_ang",
    "physics/shake_motion_lin",
    "physics/shake_motion_ang",
)


class PhysicsError(ValueError):
    """Bad input to the physics check (names the argument and what was expected)."""


class FailureReason(enum.IntEnum):
    """Outcome of one trial (stored as ``physics/failure_reason``)."""

    SUCCESS = 0
    APPROACH_COLLISION = 1  # hand touched the object or the table before closing (incl. at the pregrasp pose)
    NO_CONTACT = 2  # the jaws closed without both fingers on the object
    SLIPPED_LIFT = 3  # the object was not held by both fingers (or stayed on the table) after the lift
    DROPPED_SHAKE = 4  # the object was lost during the shake or the final hold
    UNSTABLE = 5  # the simulation blew up, or the object did not rest in its stable pose


@dataclass(frozen=True)
class PhysicsNoiseConfig:
    """Perturbations of the robust (``success_rate``) trials: the noise model of the robust epsilon.

    Same fields, defaults and meaning as :class:`dataset_gen.analytic.robust.RobustConfig` (and drawn by its
    :func:`~dataset_gen.analytic.robust.perturbed_poses`), so ``physics/success_rate`` and ``analytic/robust_epsilon``
    average over the same perturbations.

    Attributes:
        trans_sigma: Gripper translation std per axis, m.
        rot_sigma: Gripper rotation std (rotation vector, per axis) about the grasp centre, rad.
        obj_trans_sigma: Object translation std per axis, m.
        obj_rot_sigma: Object rotation std about its centre of mass, rad.
        friction_sigma: Friction standard deviation about ``PhysicsConfig.mu`` (samples clipped at 0).
        com_sigma: Centre-of-mass std per axis, m.
    """

    trans_sigma: float = 0.0025
    rot_sigma: float = 0.05
    obj_trans_sigma: float = 0.0025
    obj_rot_sigma: float = 0.05
    friction_sigma: float = 0.1
    com_sigma: float = 0.0025

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (math.isfinite(v) and v >= 0):
                raise PhysicsError(f"physics.noise.{f.name}: expected a finite number >= 0, got {v!r}")

    @classmethod
    def from_robust(cls, robust: RobustConfig) -> PhysicsNoiseConfig:
        """The same noise model as a robust-epsilon config."""
        return cls(**{f.name: getattr(robust, f.name) for f in dataclasses.fields(cls)})

    def as_robust(self) -> RobustConfig:
        """This noise model as a one-sample :class:`RobustConfig` (for ``perturbed_poses``)."""
        return RobustConfig(num_samples=1, **dataclasses.asdict(self))


@dataclass(frozen=True)
class PhysicsConfig:
    """Every number of the physics protocol (SI units; see the module docstring for the phases).

    Attributes:
        mode: "table" (object rests on the z = 0 table in a stable pose) or "floating" (no table, no gravity
            until the jaws are closed, ACRONYM style).
        time_step: Simulation step of the settling and the free closing, s.
        contact_time_step: Simulation step from the slow closing to the end (everything in contact), s: a 70 N
            squeeze on a 50 g object is stiff (see docs/physics.md for the calibration).
        solver_iterations: Constraint-solver iterations per step.
        gravity: m/s^2 (pointing along world -z).
        mu: Object lateral friction coefficient (effective pad friction: ``mu * gripper.friction``).
        spinning_friction: Object spinning friction, m (None: ``2/3 * torsion_radius * mu``).
        torsion_radius: Soft-finger contact radius used for the default spinning friction, m.
        table_friction: Table lateral friction coefficient (object-table friction: ``mu * table_friction``).
        settle_time: Rest on the table before the approach (table mode), s.
        settle_tolerance: Largest (m, rad) motion while settling; more is UNSTABLE.
        pregrasp_offset: Start of the approach, back along the approach axis from the grasp, m (the sampler's
            collision check uses 0.05 too).
        approach_step: Spacing of the collision checks along the (kinematic) approach sweep, m.
        opening: Pregrasp jaw opening: "max" (fully open, what the sampler's collision check assumes) or
            "width" (``width + open_margin``, capped at ``max_opening``).
        open_margin: Jaw clearance, m: fingers close at ``close_speed`` (time step ``time_step``) until the
            opening is ``width + open_margin``, then at ``contact_speed`` (time step ``contact_time_step``).
        close_speed: Free closing speed of each finger, m/s.
        contact_speed: Closing speed of each finger near the object until it touches, m/s.
        contact_tolerance: A finger contact point closer than this counts as touching the object (holding
            checks), m; Bullet reports points a little apart too.
        collision_margin: Bullet collision margin of the object's convex pieces, m: the simulated surface sits
            this far outside the pieces (Bullet's default of 1 mm made the jaws close 2 mm wide and turned
            near-misses of the sampler's exact-mesh collision check into approach collisions).
        force_ramp_time: From the first touch the finger force ramps linearly to ``max_force`` over this, s.
        close_timeout: Longest closing phase, s.
        stall_speed: Finger speed below which the jaws count as stalled, m/s.
        stall_time: How long the jaws must be stalled to end the closing, s.
        squeeze_time: The fingers keep pressing after the stall before the lift, s.
        lift_height: m.
        lift_speed: Mean lift speed, m/s (cosine profile: peak speed pi/2 times this).
        shake_translation: Amplitude of the shake along the approach axis, m.
        shake_translation_freq: Hz.
        shake_rotation: Amplitude of the shake about the closing axis, rad.
        shake_rotation_freq: Hz.
        shake_cycles: Sine cycles of each shake motion.
        shake_mode: "combined" (translation and rotation at once, ``shake_cycles`` periods of the slower) or
            "sequential" (translation, then rotation).
        hold_time: Rest after the shake before the final check, s.
        max_object_speed: Object speed above which the simulation counts as blown up, m/s.
        hand_force: Force cap of the constraint driving the hand, N.
        gear_force: Force cap of the finger-coupling gear constraint, N.
        gear_erp: Error reduction of the gear constraint.
        num_trials: Perturbed trials per grasp for ``physics/success_rate`` (0: NaN rate).
        noise: Perturbations of those trials.
        reset: How the world is reset between trials ("reuse" or "rebuild", see module docstring).
        rebuild_every: "reuse" mode rebuilds the scene after this many trials anyway (0: never): pybullet leaks
            ~1 KB per body created and removed, which only ``resetSimulation`` gives back. Results do not change
            (reuse and rebuild are bit-identical).
        decomposition: Convex decomposition settings (cache folder included).
        max_cached_shapes: Object collision shapes kept in the client ("reuse" mode), LRU.
    """

    mode: Literal["table", "floating"] = "floating"
    time_step: float = 1.0 / 240.0
    contact_time_step: float = 1.0 / 480.0
    solver_iterations: int = 20
    gravity: float = 9.81
    mu: float = 0.5
    spinning_friction: float | None = None
    torsion_radius: float = 0.005
    table_friction: float = 1.0
    settle_time: float = 0.05
    settle_tolerance: tuple[float, float] = (0.005, 0.1)
    pregrasp_offset: float = 0.05
    approach_step: float = 0.002
    opening: Literal["max", "width"] = "max"
    open_margin: float = 0.01
    close_speed: float = 0.3
    contact_speed: float = 0.1
    contact_tolerance: float = 0.0005
    collision_margin: float = 0.0001
    force_ramp_time: float = 0.05
    close_timeout: float = 0.5
    stall_speed: float = 0.003
    stall_time: float = 0.02
    squeeze_time: float = 0.02
    lift_height: float = 0.15
    lift_speed: float = 0.6
    shake_translation: float = 0.015
    shake_translation_freq: float = 4.0
    shake_rotation: float = 0.2
    shake_rotation_freq: float = 4.0
    shake_cycles: int = 1
    shake_mode: Literal["combined", "sequential"] = "combined"
    hold_time: float = 0.05
    max_object_speed: float = 5.0
    hand_force: float = 500.0
    gear_force: float = 200.0
    gear_erp: float = 0.5
    num_trials: int = 5
    noise: PhysicsNoiseConfig = field(default_factory=PhysicsNoiseConfig)
    reset: Literal["reuse", "rebuild"] = "reuse"
    rebuild_every: int = 250
    decomposition: DecompositionConfig = field(default_factory=DecompositionConfig)
    max_cached_shapes: int = 64

    def __post_init__(self) -> None:
        positive = ("time_step", "contact_time_step", "approach_step", "close_speed", "contact_speed",
                    "close_timeout", "lift_speed", "max_object_speed", "hand_force", "gear_force", "stall_speed")
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise PhysicsError(f"physics.{name}: expected a finite number > 0, got {v!r}")
        non_negative = ("gravity", "mu", "torsion_radius", "table_friction", "settle_time", "pregrasp_offset",
                        "open_margin", "contact_tolerance", "collision_margin", "force_ramp_time", "stall_time",
                        "squeeze_time", "lift_height", "shake_translation", "shake_translation_freq",
                        "shake_rotation", "shake_rotation_freq", "hold_time")
        for name in non_negative:
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise PhysicsError(f"physics.{name}: expected a finite number >= 0, got {v!r}")
        for name in ("time_step", "contact_time_step"):
            if getattr(self, name) > 0.02:
                raise PhysicsError(f"physics.{name}: expected <= 0.02 s for stable contacts, got {getattr(self, name)}")
        for name in ("solver_iterations", "num_trials", "shake_cycles", "max_cached_shapes", "rebuild_every"):
            v = getattr(self, name)
            if v < (1 if name in ("solver_iterations", "max_cached_shapes") else 0):
                raise PhysicsError(f"physics.{name}: expected a non-negative integer, got {v!r}")
        if self.spinning_friction is not None and not self.spinning_friction >= 0:
            raise PhysicsError(f"physics.spinning_friction: expected >= 0 or null, got {self.spinning_friction!r}")
        if not 0 < self.gear_erp <= 1:
            raise PhysicsError(f"physics.gear_erp: expected in (0, 1], got {self.gear_erp!r}")

    def steps(self, seconds: float, time_step: float | None = None) -> int:
        """Number of steps of ``time_step`` (default ``self.time_step``) covering ``seconds`` (>= 1 if positive)."""
        dt = self.time_step if time_step is None else time_step
        return max(int(math.ceil(seconds / dt - 1e-9)), 1 if seconds > 0 else 0)

    def object_spinning_friction(self, mu: float) -> float:
        """Spinning friction given to the object for lateral friction ``mu``, m."""
        if self.spinning_friction is not None:
            return float(self.spinning_friction)
        return 2.0 / 3.0 * self.torsion_radius * float(mu)


@dataclass(frozen=True, eq=False)
class TrialResult:
    """Outcome of one trial.

    Attributes:
        success: The object is held between both fingers at the end.
        reason: Why it failed (``SUCCESS`` when it did not).
        closing_motion_lin: Displacement of the object's COM in the hand frame while closing, m (NaN: the
            closing did not run).
        closing_motion_ang: Rotation of the object in the hand frame while closing, rad (NaN likewise).
        shake_motion_lin: Same over the shake and hold, from the end of the lift, m (NaN: not reached).
        shake_motion_ang: Same, rad.
        closed_opening: Jaw opening when the closing ended, m (NaN: not reached).
        grip_force: Mean over the two fingers of the normal force each presses the object with when the
            closing ended, N (NaN: not reached); ``max_force`` when the squeeze works as specified.
        sim_steps: Simulation steps run.
        mu: Object friction used (after noise).
        frames: Debug images (H, W, 3) uint8 at the end of each phase reached (``record=True`` only).
        frame_phases: Phase name of each frame.
    """

    success: bool
    reason: FailureReason
    closing_motion_lin: float = math.nan
    closing_motion_ang: float = math.nan
    shake_motion_lin: float = math.nan
    shake_motion_ang: float = math.nan
    closed_opening: float = math.nan
    grip_force: float = math.nan
    sim_steps: int = 0
    mu: float = math.nan
    frames: tuple[np.ndarray, ...] = ()
    frame_phases: tuple[str, ...] = ()


# ---------------------------------------------------------------------------------------------
# Small pure helpers
# ---------------------------------------------------------------------------------------------


def _translation(z: float = 0.0, x: float = 0.0, y: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _poses_along(T: np.ndarray, offsets: np.ndarray, *, world_z: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``T`` shifted by each offset (n,) along its own z axis (or world z): (n, 3) positions, (n, 4) quats."""
    axis = np.array([0.0, 0.0, 1.0]) if world_z else T[:3, 2]
    pos = T[:3, 3] + np.asarray(offsets, dtype=float)[:, None] * axis
    quat = np.repeat(np.asarray(pose_to_pq(T)[1])[None], len(pos), axis=0)
    return pos, quat


def _poses_about_x(T: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``T @ Rx(angle)`` for each angle (n,): (n, 3) positions, (n, 4) [x, y, z, w] quaternions."""
    angles = np.asarray(angles, dtype=float)
    x, y, z, w = pose_to_pq(T)[1]
    s, c = np.sin(angles / 2.0), np.cos(angles / 2.0)
    # q_T * (sin(a/2), 0, 0, cos(a/2))
    quat = np.stack([w * s + x * c, y * c + z * s, z * c - y * s, w * c - x * s], axis=1)
    return np.repeat(T[:3, 3][None], len(angles), axis=0), quat


def _relative_motion(T_a0: np.ndarray, T_a1: np.ndarray) -> tuple[float, float]:
    """(m, rad) change between two poses of the object in the hand frame."""
    lin = float(np.linalg.norm(T_a1[:3, 3] - T_a0[:3, 3]))
    R = T_a0[:3, :3].T @ T_a1[:3, :3]
    ang = float(math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0))))
    return lin, ang


def _principal_frame(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(moments (3,), R (3,3) right-handed) with ``inertia = R diag(moments) R^T``."""
    moments, R = np.linalg.eigh(0.5 * (inertia + inertia.T))
    if np.linalg.det(R) < 0:
        R[:, 2] *= -1
    return np.maximum(moments, 1e-9), R


def _check_pose(T: np.ndarray, name: str) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise PhysicsError(f"{name}: expected a finite (4, 4) rigid transform, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise PhysicsError(f"{name}: expected a rigid transform (orthonormal right-handed rotation, last row 0 0 0 1)")
    return T


@dataclass(frozen=True)
class _Perturbation:
    T_obj_grasp: np.ndarray  # the (perturbed) grasp, object frame
    mu: float
    com_offset: np.ndarray  # (3,) shift of the centre of mass, object frame


def _draw_perturbation(T_obj_grasp: np.ndarray, center_mass: np.ndarray, noise: PhysicsNoiseConfig, mu: float,
                       rng: np.random.Generator | None) -> _Perturbation:
    """The nominal trial (``rng`` None) or one draw of the robust-epsilon noise model."""
    if rng is None:
        return _Perturbation(T_obj_grasp, float(mu), np.zeros(3))
    T, com = perturbed_poses(T_obj_grasp[None], center_mass, noise.as_robust(), rng)
    mu_s = max(float(mu) + noise.friction_sigma * float(rng.standard_normal()), 0.0)
    return _Perturbation(T[0, 0], mu_s, com[0, 0] - center_mass)


class _Aborted(Exception):
    def __init__(self, reason: FailureReason) -> None:
        self.reason = reason


# ---------------------------------------------------------------------------------------------
# The world
# ---------------------------------------------------------------------------------------------


class PhysicsWorld:
    """One pybullet DIRECT client running physics trials one after another.

    Args:
        cfg: The protocol.
        gripper: The gripper.

    Use as a context manager or call :meth:`close`; one world per worker process.
    """

    def __init__(self, cfg: PhysicsConfig | None = None, gripper: GripperSpec | None = None) -> None:
        self.cfg = cfg or PhysicsConfig()
        self.gripper = gripper or GripperSpec()
        self.client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        self._shapes: OrderedDict[str, int] = OrderedDict()
        self._visuals: dict[str, int] = {}
        self._object_body: int | None = None
        self._hand: SimGripper | None = None
        self._table: int | None = None
        self.trials_run = 0
        self._build_static()

    # --- lifecycle -----------------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        client = getattr(self, "client", None)
        if client is not None:
            try:
                client.disconnect()
            except pybullet.error:
                pass
            self.client = None

    def __enter__(self) -> PhysicsWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: pybullet may be gone already
            pass

    def _build_static(self) -> None:
        """(Re)build the client's scene: engine parameters, table, hand."""
        c, cfg = self.client, self.cfg
        c.resetSimulation()
        self._since_rebuild = 0
        self._shapes.clear()
        self._visuals.clear()
        self._object_body = None
        c.setPhysicsEngineParameter(fixedTimeStep=cfg.time_step, numSolverIterations=cfg.solver_iterations,
                                    numSubSteps=0, deterministicOverlappingPairs=1)
        self._table = None
        if cfg.mode == "table":
            plane = c.createCollisionShape(pybullet.GEOM_PLANE)
            self._table = c.createMultiBody(0.0, plane)
            c.changeDynamics(self._table, -1, lateralFriction=cfg.table_friction, spinningFriction=0.0,
                             rollingFriction=0.0, restitution=0.0)
            c.changeVisualShape(self._table, -1, rgbaColor=[0.85, 0.8, 0.7, 1])
        self._hand = SimGripper(c, self.gripper, hand_force=cfg.hand_force, gear_force=cfg.gear_force,
                                gear_erp=cfg.gear_erp)

    @property
    def hand(self) -> SimGripper:
        assert self._hand is not None
        return self._hand

    @property
    def table(self) -> int | None:
        """Body id of the table (table mode) or None."""
        return self._table

    # --- object bodies -------------------------------------------------------------------------
    def pieces(self, obj: GraspableObject) -> ConvexPieces:
        """The object's convex pieces (cached on disk and in memory)."""
        return convex_pieces(obj.mesh, self.cfg.decomposition, name=obj.id)

    def _collision_shape(self, pieces: ConvexPieces) -> int:
        shape = self._shapes.get(pieces.key)
        if shape is not None:
            self._shapes.move_to_end(pieces.key)
            return shape
        c = self.client
        if pieces.path is None:
            shape = c.createCollisionShape(pybullet.GEOM_MESH, vertices=pieces.pieces[0].tolist())
        else:
            shape = c.createCollisionShape(pybullet.GEOM_MESH, fileName=pieces.path)
        if shape < 0:
            raise PhysicsError(f"pybullet could not create a collision shape from {pieces.path or 'the hull'}")
        self._shapes[pieces.key] = shape
        while len(self._shapes) > self.cfg.max_cached_shapes:
            _, old = self._shapes.popitem(last=False)
            c.removeCollisionShape(old)
        return shape

    def _visual_shape(self, obj: GraspableObject, key: str) -> int:
        vis = self._visuals.get(key)
        if vis is None:
            mesh = obj.mesh
            vis = self.client.createVisualShape(
                pybullet.GEOM_MESH, vertices=np.asarray(mesh.vertices).tolist(),
                indices=np.asarray(mesh.faces).reshape(-1).tolist(), rgbaColor=[0.9, 0.45, 0.1, 1])
            self._visuals[key] = vis
        return vis

    def spawn_object(self, obj: GraspableObject, T_world_obj: np.ndarray, mu: float,
                     com_offset: np.ndarray | None = None, visual: bool = False) -> tuple[int, np.ndarray]:
        """Create the object body (replacing any previous one).

        Args:
            obj: The object.
            T_world_obj: (4, 4) pose of the object (mesh) frame.
            mu: Lateral friction coefficient of the object.
            com_offset: (3,) shift of the centre of mass, object frame, m (inertia moved by parallel axes).
            visual: Give the body the object's mesh as its visual shape (for rendering).

        Returns:
            (body id, (4, 4) ``T_obj_base``): the base frame sits at the centre of mass along the principal axes.
        """
        c, cfg = self.client, self.cfg
        if self._object_body is not None:
            c.removeBody(self._object_body)
            self._object_body = None
        pieces = self.pieces(obj)
        shape = self._collision_shape(pieces)
        d = np.zeros(3) if com_offset is None else np.asarray(com_offset, dtype=float)
        com = np.asarray(obj.center_mass, dtype=float) + d
        inertia = np.asarray(obj.inertia, dtype=float) + obj.mass * (float(d @ d) * np.eye(3) - np.outer(d, d))
        moments, R = _principal_frame(inertia)
        T_obj_base = np.eye(4)
        T_obj_base[:3, :3] = R
        T_obj_base[:3, 3] = com
        pos, quat = pose_to_pq(T_world_obj)
        _, q_inertial = pose_to_pq(T_obj_base)
        body = c.createMultiBody(
            baseMass=float(obj.mass), baseCollisionShapeIndex=shape,
            baseVisualShapeIndex=self._visual_shape(obj, pieces.key) if visual else -1,
            basePosition=pos, baseOrientation=quat,
            baseInertialFramePosition=com.tolist(), baseInertialFrameOrientation=q_inertial,
        )
        c.changeDynamics(body, -1, lateralFriction=float(mu), spinningFriction=cfg.object_spinning_friction(mu),
                         rollingFriction=0.0, restitution=0.0, linearDamping=0.0, angularDamping=0.0,
                         localInertiaDiagonal=moments.tolist(), collisionMargin=cfg.collision_margin)
        self._object_body = body
        return body, T_obj_base

    # --- one trial -----------------------------------------------------------------------------
    def run_trial(
        self,
        obj: GraspableObject,
        T_obj_grasp: np.ndarray,
        width: float | None = None,
        *,
        T_table_obj: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
        record: bool = False,
        record_size: tuple[int, int] = (240, 180),
    ) -> TrialResult:
        """Simulate one grasp.

        Args:
            obj: The object.
            T_obj_grasp: (4, 4) grasp pose in the object frame (gripper frame convention of DESIGN.md).
            width: Jaw opening the grasp needs, m (None: open fully); jaws open to ``width + open_margin``.
            T_table_obj: (4, 4) resting pose on the table (table mode; default the most probable stable pose).
                In floating mode the object is placed in this orientation (default identity) with no table.
            rng: Draws the perturbation (grasp pose, friction, COM) from ``cfg.noise``; None: the nominal trial.
            record: Render a debug frame at the end of each phase (TinyRenderer).
            record_size: (width, height) of the frames, px.

        Raises:
            GripperError: ``width`` outside the gripper's range (checked before simulating).
            PhysicsError: A malformed pose, or the world is closed.
        """
        cfg, grip = self.cfg, self.gripper
        if self.client is None:
            raise PhysicsError("PhysicsWorld is closed")
        T_obj_grasp = _check_pose(T_obj_grasp, "T_obj_grasp")
        if width is not None:
            grip.check_width(width)
        near = grip.max_opening if width is None else min(float(width) + cfg.open_margin, grip.max_opening)
        opening = near if cfg.opening == "width" else grip.max_opening
        if T_table_obj is None:
            T_table_obj = obj.stable_poses[0] if cfg.mode == "table" else np.eye(4)
        T_world_obj = _check_pose(T_table_obj, "T_table_obj").copy()
        pert = _draw_perturbation(T_obj_grasp, np.asarray(obj.center_mass, dtype=float), cfg.noise, cfg.mu, rng)
        T_obj_grasp = pert.T_obj_grasp
        if cfg.reset == "rebuild" or (cfg.rebuild_every and self._since_rebuild >= cfg.rebuild_every):
            self._build_static()
        self.trials_run += 1
        self._since_rebuild += 1
        return _Trial(self, obj, T_obj_grasp, opening, near, T_world_obj, pert, record, record_size).execute()


class _Trial:
    """The state of one running trial (kept out of PhysicsWorld so a trial cannot leak into the next)."""

    def __init__(self, world: PhysicsWorld, obj: GraspableObject, T_obj_grasp: np.ndarray, opening: float,
                 near: float, T_world_obj: np.ndarray, pert: _Perturbation, record: bool,
                 record_size: tuple[int, int]):
        self.w, self.cfg, self.c = world, world.cfg, world.client
        self.cid = world.client._client
        self.hand = world.hand
        self.obj, self.T_obj_grasp, self.opening, self.near, self.pert = obj, T_obj_grasp, opening, near, pert
        self.T_world_obj = T_world_obj
        self.T_world_grasp = T_world_obj @ T_obj_grasp
        self.T_lifted = self.T_world_grasp
        self.record, self.record_size = record, record_size
        self.frames: list[np.ndarray] = []
        self.phases: list[str] = []
        self.steps = 0
        self.body = -1
        self.T_obj_base = np.eye(4)
        self.motion = {"closing": (math.nan, math.nan), "shake": (math.nan, math.nan)}
        self.closed_opening = math.nan
        self.grip_force = math.nan
        self.camera: tuple[list[float], list[float]] | None = None

    # --- helpers -------------------------------------------------------------------------------
    def object_pose(self) -> np.ndarray:
        """(4,4) ``T_world_obj`` of the object (mesh frame) now."""
        T_world_base = pq_to_pose(*pybullet.getBasePositionAndOrientation(self.body, physicsClientId=self.cid))
        return T_world_base @ np.linalg.inv(self.T_obj_base)

    def object_in_hand(self) -> np.ndarray:
        """(4,4) pose of the object's base (COM) frame in the hand frame."""
        T_world_base = pq_to_pose(*pybullet.getBasePositionAndOrientation(self.body, physicsClientId=self.cid))
        return np.linalg.inv(self.hand.pose()) @ T_world_base

    def step(self, n: int = 1) -> None:
        """Run ``n`` steps; every ``CHECK_EVERY`` steps the object's speed is checked (UNSTABLE above the cap)."""
        cid, hand = self.cid, self.hand
        vmax2 = self.cfg.max_object_speed ** 2
        for _ in range(n):
            hand.before_step()
            pybullet.stepSimulation(physicsClientId=cid)
            self.steps += 1
            if self.steps % CHECK_EVERY == 0:
                v, _ = pybullet.getBaseVelocity(self.body, physicsClientId=cid)
                if not v[0] * v[0] + v[1] * v[1] + v[2] * v[2] <= vmax2:  # also catches NaN
                    raise _Aborted(FailureReason.UNSTABLE)

    def held(self) -> bool:
        left, right = self.hand.finger_contacts(self.body, self.cfg.contact_tolerance)
        return left and right

    def snapshot(self, phase: str) -> None:
        if not self.record:
            return
        c = self.c
        if self.camera is None:
            T_grasp = self.T_world_grasp
            target = T_grasp[:3, 3] + np.array([0.0, 0.0, self.cfg.lift_height / 2])
            side = T_grasp[:3, 1].copy()
            side[2] = 0.0
            side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-6 else np.array([0.0, 1.0, 0.0])
            eye = target + 0.42 * side + np.array([0.0, 0.0, 0.08])
            self.camera = (eye.tolist(), target.tolist())
        w, h = self.record_size
        view = c.computeViewMatrix(self.camera[0], self.camera[1], [0, 0, 1])
        proj = c.computeProjectionMatrixFOV(50, w / h, 0.01, 3.0)
        img = c.getCameraImage(w, h, view, proj, renderer=pybullet.ER_TINY_RENDERER)
        rgb = np.asarray(img[2], dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()
        self.frames.append(rgb)
        self.phases.append(phase)

    def follow(self, pos: np.ndarray, quat: np.ndarray) -> None:
        """Drive the hand through the target poses (n, 3) positions, (n, 4) quaternions, one step each."""
        hand = self.hand
        for p, q in zip(pos.tolist(), quat.tolist()):
            hand.move_to_pq(p, q)
            self.step()

    # --- phases --------------------------------------------------------------------------------
    def setup(self) -> None:
        cfg, c = self.cfg, self.c
        table = cfg.mode == "table"
        T_world_obj = self.T_world_obj.copy()
        if table:
            # Rest the simulated (decomposed) shape exactly on the table: its lowest vertex at z = 0.
            verts = self.w.pieces(self.obj).vertices
            T_world_obj[2, 3] -= float((verts @ T_world_obj[2, :3] + T_world_obj[2, 3]).min())
        else:
            T_world_obj[2, 3] += 1.0  # floating: well clear of everything
        self.T_world_obj = T_world_obj
        self.T_world_grasp = T_world_obj @ self.T_obj_grasp
        c.setGravity(0.0, 0.0, -cfg.gravity if table else 0.0)
        c.setPhysicsEngineParameter(fixedTimeStep=cfg.time_step)
        self.body, self.T_obj_base = self.w.spawn_object(self.obj, T_world_obj, self.pert.mu, self.pert.com_offset,
                                                         visual=self.record)
        # Park the hand well away while the object settles.
        self.hand.reset(_translation(z=T_world_obj[2, 3] + 10.0), self.opening)

    def settle(self) -> None:
        cfg = self.cfg
        if cfg.mode != "table" or cfg.settle_time <= 0:
            return
        T0 = self.object_pose()
        self.step(cfg.steps(cfg.settle_time))
        T1 = self.object_pose()
        lin, ang = float(np.linalg.norm(T1[:3, 3] - T0[:3, 3])), _relative_motion(T0, T1)[1]
        if lin > cfg.settle_tolerance[0] or ang > cfg.settle_tolerance[1]:
            raise _Aborted(FailureReason.UNSTABLE)
        self.T_world_obj = T1
        self.T_world_grasp = T1 @ self.T_obj_grasp

    def approach(self) -> None:
        """Sweep the hand from the pregrasp pose to the grasp (kinematically, every ``approach_step``).

        Any touch before closing fails the trial, so the approach needs no dynamics: sweeping the hand and
        asking for closest points makes the check exact to ``approach_step`` and independent of the time step.
        """
        cfg, hand = self.cfg, self.hand
        others = [self.body] + ([self.w.table] if self.w.table is not None else [])
        n = int(math.ceil(cfg.pregrasp_offset / cfg.approach_step - 1e-9)) if cfg.pregrasp_offset > 0 else 0
        back = np.linspace(cfg.pregrasp_offset, 0.0, n + 1) if n else np.zeros(1)
        pos, quat = _poses_along(self.T_world_grasp, back * -1.0)
        hand.reset(self.T_world_grasp @ _translation(z=-back[0]), self.opening)
        self.snapshot("pregrasp")
        for p, q in zip(pos, quat):
            hand.teleport_pq(p, q)
            if any(hand.overlaps(b, 0.0) for b in others):
                raise _Aborted(FailureReason.APPROACH_COLLISION)
        hand.reset(self.T_world_grasp, hand.opening())
        self.snapshot("grasp")

    def close(self) -> None:
        cfg, hand, c, tol = self.cfg, self.hand, self.c, self.cfg.contact_tolerance
        T0 = self.object_in_hand()
        # Free closing (coarse step) down to the clearance opening, unless a finger touches first.
        hand.close(cfg.close_speed)
        free = max(self.opening - self.near, 0.0) / (2.0 * cfg.close_speed)
        for _ in range(cfg.steps(free)):
            if any(hand.finger_contacts(self.body, tol)):
                break
            self.step()
        # Contact closing (fine step): slow until a touch, then the force ramps up to max_force.
        dt = cfg.contact_time_step
        c.setPhysicsEngineParameter(fixedTimeStep=dt)
        hand.close(cfg.contact_speed)
        ramp = max(cfg.steps(cfg.force_ramp_time, dt), 1)
        stall_needed = cfg.steps(cfg.stall_time, dt)
        touched, stalled, met = -1, 0, False
        for k in range(cfg.steps(cfg.close_timeout, dt)):
            if touched < 0 and any(hand.finger_contacts(self.body, tol)):
                touched = k
            if touched >= 0:
                hand.squeeze(self.w.gripper.max_force * min(1.0, (k - touched + 1) / ramp))
            self.step()
            q, qd = hand.finger_state()
            if q.sum() >= 2 * hand.q_max - 1e-4:  # the jaws met: nothing between them
                hand.hold_fingers()
                met = True
                break
            if touched >= 0 and k - touched + 1 >= ramp:
                stalled = stalled + 1 if np.all(np.abs(qd) < cfg.stall_speed) else 0
                if stalled >= stall_needed:
                    break
        if not met:
            hand.squeeze(self.w.gripper.max_force)
            self.step(cfg.steps(cfg.squeeze_time, dt))
        self.closed_opening = hand.opening()
        self.grip_force = hand.grip_force(self.body)
        self.motion["closing"] = _relative_motion(T0, self.object_in_hand())
        self.snapshot("closed")
        if not self.held():
            raise _Aborted(FailureReason.NO_CONTACT)

    def lift(self) -> None:
        cfg, c = self.cfg, self.c
        if cfg.mode == "floating":
            c.setGravity(0.0, 0.0, -cfg.gravity)
        T_grasp = self.T_world_grasp
        dt = cfg.contact_time_step
        n = cfg.steps(cfg.lift_height / cfg.lift_speed, dt) if cfg.lift_height > 0 else 0
        rise = cfg.lift_height * 0.5 * (1.0 - np.cos(np.pi * np.arange(1, n + 1) / max(n, 1)))
        self.follow(*_poses_along(T_grasp, rise, world_z=True))
        self.T_lifted = T_grasp.copy()
        self.T_lifted[2, 3] += cfg.lift_height
        if n == 0:
            self.step(cfg.steps(cfg.squeeze_time, dt))  # let gravity act before the check
        self.snapshot("lifted")
        table = self.w.table
        on_table = table is not None and any(
            p[8] <= cfg.contact_tolerance
            for p in pybullet.getContactPoints(self.body, table, physicsClientId=self.cid))
        if not self.held() or on_table:
            raise _Aborted(FailureReason.SLIPPED_LIFT)

    def shake(self) -> None:
        cfg = self.cfg
        T0 = self.object_in_hand()
        T_lifted = self.T_lifted
        dt = cfg.contact_time_step
        moves = [(a, f, fn) for a, f, fn in ((cfg.shake_translation, cfg.shake_translation_freq, _poses_along),
                                             (cfg.shake_rotation, cfg.shake_rotation_freq, _poses_about_x))
                 if a > 0 and f > 0 and cfg.shake_cycles > 0]
        if cfg.shake_mode == "sequential":
            for amplitude, freq, along in moves:
                t = np.arange(1, cfg.steps(cfg.shake_cycles / freq, dt) + 1) * dt
                self.follow(*along(T_lifted, amplitude * np.sin(2.0 * np.pi * freq * t)))
        elif moves:  # combined: both sines at once, for shake_cycles periods of the slower one
            t = np.arange(1, cfg.steps(cfg.shake_cycles / min(f for _, f, _ in moves), dt) + 1) * dt
            pos, quat = _poses_along(T_lifted, np.zeros(len(t)))
            for amplitude, freq, along in moves:
                p, q = along(T_lifted, amplitude * np.sin(2.0 * np.pi * freq * t))
                pos, quat = (p, quat) if along is _poses_along else (pos, q)
            self.follow(pos, quat)
        self.hand.move_to(T_lifted)
        self.step(cfg.steps(cfg.hold_time, cfg.contact_time_step))
        self.motion["shake"] = _relative_motion(T0, self.object_in_hand())
        self.snapshot("shaken")
        if not self.held():
            raise _Aborted(FailureReason.DROPPED_SHAKE)

    def execute(self) -> TrialResult:
        reason = FailureReason.SUCCESS
        try:
            self.setup()
            self.settle()
            self.approach()
            self.close()
            self.lift()
            self.shake()
        except _Aborted as stop:
            reason = stop.reason
            if reason == FailureReason.UNSTABLE:
                self.motion = {k: (math.nan, math.nan) for k in self.motion}
            if self.record and (not self.phases or self.phases[-1] != "end"):
                self.snapshot("end")
        (cl, ca), (sl, sa) = self.motion["closing"], self.motion["shake"]
        return TrialResult(
            success=reason == FailureReason.SUCCESS, reason=reason, closing_motion_lin=cl, closing_motion_ang=ca,
            shake_motion_lin=sl, shake_motion_ang=sa, closed_opening=self.closed_opening, grip_force=self.grip_force,
            sim_steps=self.steps,
            mu=self.pert.mu, frames=tuple(self.frames), frame_phases=tuple(self.phases),
        )


# ---------------------------------------------------------------------------------------------
# Labels and debug output
# ---------------------------------------------------------------------------------------------


def physics_labels(
    obj: GraspableObject,
    grasps_T: np.ndarray,
    widths: np.ndarray,
    gripper: GripperSpec,
    cfg: PhysicsConfig,
    rng: np.random.Generator,
    world: PhysicsWorld | None = None,
    *,
    T_table_obj: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Physics labels of N grasps on one object (keys ``PHYSICS_LABEL_KEYS``, each (N,) float32).

    For each grasp: one nominal trial (``physics/success``, ``physics/failure_reason`` as the
    :class:`FailureReason` code, and the four motions) and ``cfg.num_trials`` trials perturbed by ``cfg.noise``
    (``physics/success_rate``). Grasps that cannot run (non-finite pose or width, width outside the gripper's
    range) get NaN in every key. A simulation that blew up is no grasp outcome: an ``UNSTABLE`` nominal trial
    has ``physics/success`` NaN (its reason code stays), and ``physics/success_rate`` is over the perturbed
    trials that were not ``UNSTABLE`` (NaN if none was). Each grasp draws its own seed from ``rng`` up front, so
    a grasp's labels do not depend on the others.

    Args:
        obj: The object.
        grasps_T: (N, 4, 4) ``T_obj_grasp``.
        widths: (N,) jaw openings the grasps need, m (NaN allowed: the grasp is skipped).
        gripper: The gripper.
        cfg: The protocol.
        rng: Seeds the perturbations.
        world: A world to reuse (its config and gripper must match); None: a temporary one.
        T_table_obj: Resting pose for table mode (default the most probable stable pose).
    """
    grasps_T = np.asarray(grasps_T, dtype=float)
    widths = np.asarray(widths, dtype=float)
    if grasps_T.ndim != 3 or grasps_T.shape[1:] != (4, 4):
        raise PhysicsError(f"grasps_T: expected shape (N, 4, 4), got {grasps_T.shape}")
    if widths.shape != (len(grasps_T),):
        raise PhysicsError(f"widths: expected shape ({len(grasps_T)},) to match grasps_T, got {widths.shape}")
    own = world is None
    if world is None:
        world = PhysicsWorld(cfg, gripper)
    elif world.cfg != cfg or world.gripper != gripper:
        raise PhysicsError("world: its config and gripper must equal the cfg and gripper passed to physics_labels")
    n = len(grasps_T)
    out = {k: np.full(n, np.nan, dtype=np.float32) for k in PHYSICS_LABEL_KEYS}
    seeds = rng.integers(0, 2**63 - 1, size=n)
    try:
        for i in range(n):
            T, w = grasps_T[i], widths[i]
            if not (np.all(np.isfinite(T)) and np.isfinite(w)):
                continue
            try:
                nominal = world.run_trial(obj, T, float(w), T_table_obj=T_table_obj)
            except (GripperError, PhysicsError):
                continue
            unstable = nominal.reason == FailureReason.UNSTABLE
            out["physics/success"][i] = np.nan if unstable else float(nominal.success)
            out["physics/failure_reason"][i] = float(int(nominal.reason))
            out["physics/closing_motion_lin"][i] = nominal.closing_motion_lin
            out["physics/closing_motion_ang"][i] = nominal.closing_motion_ang
            out["physics/shake_motion_lin"][i] = nominal.shake_motion_lin
            out["physics/shake_motion_ang"][i] = nominal.shake_motion_ang
            if cfg.num_trials > 0:
                grasp_rng = np.random.default_rng(int(seeds[i]))
                runs = [world.run_trial(obj, T, float(w), T_table_obj=T_table_obj, rng=grasp_rng)
                        for _ in range(cfg.num_trials)]
                valid = [r.success for r in runs if r.reason != FailureReason.UNSTABLE]
                if valid:
                    out["physics/success_rate"][i] = sum(valid) / len(valid)
    finally:
        if own:
            world.close()
    return out


def save_trial_strip(result: TrialResult, path: str | Path, *, frame_ms: int = 400) -> Path:
    """Save the frames of a ``record=True`` trial as a PNG strip (side by side) or an animated GIF.

    Args:
        result: A trial run with ``record=True``.
        path: ``.png`` (strip) or ``.gif`` (animation).
        frame_ms: GIF frame duration, ms.

    Raises:
        PhysicsError: No frames (the trial was not recorded) or an unsupported suffix.
    """
    from PIL import Image

    path = Path(path)
    if not result.frames:
        raise PhysicsError("result: has no frames; run the trial with record=True")
    images = [Image.fromarray(f) for f in result.frames]
    suffix = path.suffix.lower()
    if suffix == ".png":
        h = max(im.height for im in images)
        strip = Image.new("RGB", (sum(im.width for im in images), h), "white")
        x = 0
        for im in images:
            strip.paste(im, (x, 0))
            x += im.width
        strip.save(path)
    elif suffix == ".gif":
        images[0].save(path, save_all=True, append_images=images[1:], duration=frame_ms, loop=0)
    else:
        raise PhysicsError(f"path: expected a .png or .gif file name, got {path.name!r}")
    return path

