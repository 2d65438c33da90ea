"""The loads of the physics protocol as numbers: grip force, weight and the peak lift and shake accelerations.

Pipeline stage 3 (labels): the analytic grasp-force label (:mod:`dataset_gen.analytic`) uses
:func:`protocol_loads` so that it asks the question the simulator asks (same force, same inertial loads).
"""

from __future__ import annotations

import math

from dataset_gen.gripper import GripperSpec
from dataset_gen.objects import GraspableObject
from dataset_gen.sim.config import PhysicsConfig

__all__ = ["protocol_loads"]


def protocol_loads(cfg: PhysicsConfig, gripper: GripperSpec, obj: GraspableObject | None = None) -> dict[str, float]:
    """Peak loads one nominal trial of ``cfg`` puts on a grasp (SI units; frames as named).

    The lift is a cosine profile of ``lift_height`` at mean speed ``lift_speed`` (duration T = h / v): peak
    acceleration ``h / 2 (pi / T)^2`` along world +z. The shake is a sine of amplitude A at frequency f along the
    approach axis (peak ``A (2 pi f)^2``) and of amplitude theta about the closing axis through the grasp centre
    (peak angular acceleration ``theta (2 pi f)^2``, peak angular speed ``theta 2 pi f``); in ``combined`` mode
    both at once.

    Args:
        cfg: The protocol.
        gripper: The gripper (its ``max_force`` caps the grip force; its pad friction multiplies the object's).
        obj: Optional object: adds its mass, weight and friction (``obj.friction``, else ``cfg.mu``).

    Returns:
        ``grip_force`` (N per finger), ``gravity`` (m/s^2), ``lift_accel`` (m/s^2, world +z),
        ``shake_accel`` (m/s^2, along the approach axis), ``shake_ang_accel`` (rad/s^2, about the closing axis),
        ``shake_ang_speed`` (rad/s), ``shake_cycles``, ``pad_friction``, ``torsion_radius`` (m), ``max_hand_motion_lin``
        (m), ``max_hand_motion_ang`` (rad); with ``obj``: ``mass`` (kg), ``weight`` (N), ``mu`` (object
        coefficient) and ``mu_effective`` (object x pads, what Bullet uses).
    """
    lift_accel = 0.0
    if cfg.lift_height > 0:
        duration = cfg.lift_height / cfg.lift_speed
        lift_accel = cfg.lift_height / 2.0 * (math.pi / duration) ** 2
    active = cfg.shake_cycles > 0
    w_t = 2.0 * math.pi * cfg.shake_translation_freq
    w_r = 2.0 * math.pi * cfg.shake_rotation_freq
    out = {
        "grip_force": cfg.squeeze_force(gripper.max_force),
        "gravity": float(cfg.gravity),
        "lift_accel": float(lift_accel),
        "shake_accel": float(cfg.shake_translation * w_t**2) if active else 0.0,
        "shake_ang_accel": float(cfg.shake_rotation * w_r**2) if active else 0.0,
        "shake_ang_speed": float(cfg.shake_rotation * w_r) if active else 0.0,
        "shake_cycles": float(cfg.shake_cycles),
        "pad_friction": float(gripper.friction),
        "torsion_radius": float(cfg.torsion_radius),
        "max_hand_motion_lin": float(cfg.max_hand_motion[0]),
        "max_hand_motion_ang": float(cfg.max_hand_motion[1]),
    }
    if obj is not None:
        mu = cfg.mu if obj.friction is None else float(obj.friction)
        out.update(mass=float(obj.mass), weight=float(obj.mass) * cfg.gravity, mu=float(mu),
                   mu_effective=float(mu) * float(gripper.friction))
    return out
