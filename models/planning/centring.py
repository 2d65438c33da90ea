"""Centre a parallel-jaw grasp between its fingers on the observed points of its object.

The fingers of a parallel-jaw hand close symmetrically (the Franka hand's are geared, as the simulated hand's are:
``dataset_gen.sim.hand``). A grasp whose centre is off the object's middle along the closing axis makes the first
finger push the object across the table until the second one touches: the object slides or turns before it is held,
and in clutter it pushes its neighbours. The dataset's labels (floating mode, no table) do not see this, so the
learned scores cannot learn it. :func:`centre_on_points` moves each grasp along its closing axis to the middle of
the object points the jaws enclose, where both of the enclosed object's sides are seen.

Pure numpy. Camera frame (OpenCV), metres; grasp frames as DESIGN.md (x closing axis, z approach, origin midway
between the pads).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dataset_gen.gripper import GripperSpec

__all__ = ["CentringConfig", "centre_on_points"]


@dataclass(frozen=True)
class CentringConfig:
    """How :func:`centre_on_points` moves grasps.

    Attributes:
        max_shift: Largest move along the closing axis, m; a grasp whose enclosed points are centred farther off
            is left as it is (the points are more likely another surface than a misplaced grasp). 0: off.
        min_points: Fewest enclosed points that place a middle.
        quantile: The enclosed extent is read between this quantile and its complement of the points' x
            (a few flying pixels at a depth edge do not move the grasp).
        max_view_cos: Only grasps whose closing axis makes an angle with the camera ray to the grasp centre whose
            |cos| is at most this are moved: both sides the fingers touch are then seen in the image (silhouette
            edges). A closing axis along the ray has one side hidden behind the object.
        edge_margin: The enclosed extent must end this far inside each finger's open position, m: an object that
            reaches the open fingers may extend beyond them.
    """

    max_shift: float = 0.0
    min_points: int = 8
    quantile: float = 0.02
    max_view_cos: float = 0.5
    edge_margin: float = 0.004

    def __post_init__(self) -> None:
        if not (np.isfinite(self.max_shift) and self.max_shift >= 0):
            raise ValueError(f"centring.max_shift: expected >= 0 m (0: off), got {self.max_shift!r}")
        if self.min_points < 1:
            raise ValueError(f"centring.min_points: expected >= 1, got {self.min_points!r}")
        if not 0 <= self.quantile < 0.5:
            raise ValueError(f"centring.quantile: expected in [0, 0.5), got {self.quantile!r}")
        if not 0 <= self.max_view_cos <= 1:
            raise ValueError(f"centring.max_view_cos: expected in [0, 1], got {self.max_view_cos!r}")
        if not (np.isfinite(self.edge_margin) and self.edge_margin >= 0):
            raise ValueError(f"centring.edge_margin: expected >= 0 m, got {self.edge_margin!r}")


def centre_on_points(T_cam_grasp: np.ndarray, owner: np.ndarray, clouds: list[np.ndarray], gripper: GripperSpec,
                     cfg: CentringConfig) -> np.ndarray:
    """(N,) shift of each grasp along its own closing axis (x) that centres it on its object's points, m (0: left).

    Args:
        T_cam_grasp: (N, 4, 4) grasps, camera frame.
        owner: (N,) int index into ``clouds`` of each grasp's object.
        clouds: Per object, (M_i, 3) its observed points, camera frame (the full-resolution back-projection).
        gripper: The hand: the enclosed region is ``|y| <= finger_width / 2``, ``z`` from the pad's tip
            (``pad_length / 2``) back ``finger_length`` towards the palm, ``|x| <= max_opening / 2``.
        cfg: Thresholds.

    The new grasp is ``T @ translate(shift, 0, 0)``.
    """
    T = np.asarray(T_cam_grasp, dtype=float).reshape(-1, 4, 4)
    shift = np.zeros(len(T))
    if cfg.max_shift <= 0 or not len(T):
        return shift
    half_open = 0.5 * gripper.max_opening
    tip = 0.5 * gripper.pad_length
    for i in range(len(T)):
        R, t = T[i, :3, :3], T[i, :3, 3]
        ray = t / max(float(np.linalg.norm(t)), 1e-9)
        if abs(float(R[:, 0] @ ray)) > cfg.max_view_cos:
            continue
        cloud = np.asarray(clouds[int(owner[i])], dtype=float)
        p = (cloud - t) @ R  # grasp frame
        sel = ((np.abs(p[:, 1]) <= 0.5 * gripper.finger_width) & (p[:, 2] <= tip)
               & (p[:, 2] >= tip - gripper.finger_length) & (np.abs(p[:, 0]) <= half_open))
        if int(sel.sum()) < cfg.min_points:
            continue
        lo, hi = np.quantile(p[sel, 0], [cfg.quantile, 1.0 - cfg.quantile])
        if lo < -half_open + cfg.edge_margin or hi > half_open - cfg.edge_margin:
            continue
        mid = 0.5 * (lo + hi)
        if abs(mid) <= cfg.max_shift:
            shift[i] = mid
    return shift
