"""Physics labels of a batch of grasps on one object: a nominal trial and perturbed trials per grasp.

Pipeline stage 3 (labels, physics): called by the dataset job (``label_object``) and the benchmarks; the keys
are ``PHYSICS_LABEL_KEYS``.
"""

from __future__ import annotations

import numpy as np

from dataset_gen.gripper import GripperError, GripperSpec
from dataset_gen.objects import GraspableObject
from dataset_gen.sim.config import FailureReason, PhysicsConfig, PhysicsError
from dataset_gen.sim.world import PhysicsWorld

__all__ = ["physics_labels", "PHYSICS_LABEL_KEYS"]

PHYSICS_LABEL_KEYS = (
    "physics/success_rate",
    "physics/success",
    "physics/failure_reason",
    "physics/closing_motion_lin",
    "physics/closing_motion_ang",
    "physics/shake_motion_lin",
    "physics/shake_motion_ang",
)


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
