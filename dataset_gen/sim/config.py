"""The physics protocol's vocabulary: its config, noise model, failure reasons and trial result.

Pipeline stage 3 (labels, physics): every number of a trial lives in :class:`PhysicsConfig`; see
:mod:`dataset_gen.sim.physics` for the phases and ``docs/physics.md`` for the sources.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from dataset_gen.analytic.robust import RobustConfig
from dataset_gen.sim.decompose import DecompositionConfig

__all__ = ["PhysicsError", "FailureReason", "PhysicsNoiseConfig", "PhysicsConfig", "TrialResult"]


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

