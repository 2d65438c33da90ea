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
    "physics/held_rate",
    "physics/execution_rate",
    "physics/success",
    "physics/held",
    "physics/approach_collision",
    "physics/failure_reason",
    "physics/closing_motion_lin",
    "physics/closing_motion_ang",
    "physics/shake_motion_lin",
    "physics/shake_motion_ang",
    "physics/hand_motion_lin",
    "physics/hand_motion_ang",
)

NOT_A_GRASP_OUTCOME = (FailureReason.UNSTABLE, FailureReason.APPROACH_COLLISION)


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

    For each grasp: one nominal trial with the object's own mass, friction and COM (``physics/success``: held
    and stable, ``physics/held``: still between the fingers, ``physics/approach_collision``,
    ``physics/failure_reason`` as the :class:`FailureReason` code, and the motions) and ``cfg.num_trials``
    trials perturbed by ``cfg.noise`` (``physics/success_rate``, ``physics/held_rate``,
    ``physics/execution_rate``).

    What is no grasp outcome stays out of the quality labels: a nominal trial that blew up (``UNSTABLE``) or
    whose approach collided (``APPROACH_COLLISION``, flagged in ``physics/approach_collision``) has
    ``physics/success`` and ``physics/held`` NaN (its reason code stays), and the success and held rates are over
    the perturbed trials that were neither (NaN if none was): the quality of the grasp where it can be reached.
    ``physics/execution_rate`` is the success rate over every perturbed trial that did not blow up, an approach
    collision counted as a failure: the chance that an executing robot, with the noise model's pose error, lifts
    the object (the label of a planner that must also keep clear of the object and the table). Grasps that cannot
    run (non-finite pose or width, width outside the gripper's range) get NaN in every key. Each grasp draws its
    own seed from ``rng`` up front, so a grasp's labels do not depend on the others.

    Args:
        obj: The object.
        grasps_T: (N, 4, 4) ``T_obj_grasp``.
        widths: (N,) jaw openings the grasps need, m (NaN allowed: the grasp is skipped).
        gripper: The gripper.
        cfg: The protocol.
        rng: Seeds the perturbations.
        world: A world to reuse (its config and gripper must match); None: a temporary one.
        T_table_obj: (4, 4) or per grasp (N, 4, 4) resting pose: table mode rests the object on the table in it
            (default the most probable stable pose); floating mode orients the object by it, so gravity (world -z,
            after the closing) points along that pose's table normal (default identity: the mesh's -z).
    """
    grasps_T = np.asarray(grasps_T, dtype=float)
    widths = np.asarray(widths, dtype=float)
    if grasps_T.ndim != 3 or grasps_T.shape[1:] != (4, 4):
        raise PhysicsError(f"grasps_T: expected shape (N, 4, 4), got {grasps_T.shape}")
    n = len(grasps_T)
    if widths.shape != (n,):
        raise PhysicsError(f"widths: expected shape ({n},) to match grasps_T, got {widths.shape}")
    poses: list[np.ndarray | None]
    if T_table_obj is None:
        poses = [None] * n
    else:
        T_table_obj = np.asarray(T_table_obj, dtype=float)
        if T_table_obj.shape == (4, 4):
            poses = [T_table_obj] * n
        elif T_table_obj.shape == (n, 4, 4):
            poses = list(T_table_obj)
        else:
            raise PhysicsError(f"T_table_obj: expected shape (4, 4) or ({n}, 4, 4), got {T_table_obj.shape}")
    own = world is None
    if world is None:
        world = PhysicsWorld(cfg, gripper)
    elif world.cfg != cfg or world.gripper != gripper:
        raise PhysicsError("world: its config and gripper must equal the cfg and gripper passed to physics_labels")
    out = {k: np.full(n, np.nan, dtype=np.float32) for k in PHYSICS_LABEL_KEYS}
    seeds = rng.integers(0, 2**63 - 1, size=n)
    try:
        for i in range(n):
            T, w, pose = grasps_T[i], widths[i], poses[i]
            if not (np.all(np.isfinite(T)) and np.isfinite(w)):
                continue
            try:
                nominal = world.run_trial(obj, T, float(w), T_table_obj=pose)
            except (GripperError, PhysicsError):
                continue
            outcome = nominal.reason not in NOT_A_GRASP_OUTCOME
            out["physics/success"][i] = float(nominal.success) if outcome else np.nan
            out["physics/held"][i] = float(nominal.held) if outcome else np.nan
            out["physics/approach_collision"][i] = float(nominal.reason == FailureReason.APPROACH_COLLISION)
            out["physics/failure_reason"][i] = float(int(nominal.reason))
            for key in ("closing_motion_lin", "closing_motion_ang", "shake_motion_lin", "shake_motion_ang",
                        "hand_motion_lin", "hand_motion_ang"):
                out[f"physics/{key}"][i] = getattr(nominal, key)
            if cfg.num_trials > 0:
                grasp_rng = np.random.default_rng(int(seeds[i]))
                runs = [world.run_trial(obj, T, float(w), T_table_obj=pose, rng=grasp_rng)
                        for _ in range(cfg.num_trials)]
                valid = [r for r in runs if r.reason not in NOT_A_GRASP_OUTCOME]
                executed = [r for r in runs if r.reason != FailureReason.UNSTABLE]
                if executed:
                    out["physics/execution_rate"][i] = sum(r.success for r in executed) / len(executed)
                if valid:
                    out["physics/success_rate"][i] = sum(r.success for r in valid) / len(valid)
                    out["physics/held_rate"][i] = sum(r.held for r in valid) / len(valid)
    finally:
        if own:
            world.close()
    return out
