"""The clutter benchmark's policy interface: what a policy is given (:class:`SceneInfo`) and returns
(:class:`ClutterGrasp`).

Closed-loop benchmark stage: :mod:`models.benchmark.clutter` plays the rounds, :mod:`models.benchmark.clutter_oracle`
and the image policies implement ``Policy``; both import this module, never each other's internals.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dataset_gen.objects import GraspableObject
from dataset_gen.sim.container import StaticBox

__all__ = ["ClutterGrasp", "SceneInfo", "Policy"]


@dataclass(frozen=True, eq=False)
class ClutterGrasp:
    """A policy's grasp.

    Attributes:
        T_world_grasp: (4, 4) gripper pose in the world (table) frame, DESIGN.md gripper convention.
        width: Jaw opening the grasp needs, m (NaN: open fully).
        quality: The policy's score (NaN if it has none).
        target_uid: The object it means to grasp (None: the object nearest the grasp centre).
    """

    T_world_grasp: np.ndarray
    width: float
    quality: float = math.nan
    target_uid: int | None = None


@dataclass(frozen=True, eq=False)
class SceneInfo:
    """What a policy may know beyond the image (the oracle reads ``objects`` and ``walls``; image policies ``rng``).

    Attributes:
        round: Round index.
        step: Step within the round.
        T_world_cam: (4, 4) camera pose.
        objects: (uid, object, (4, 4) T_world_obj) of every object on the table.
        rng: The policy's generator for this step.
        walls: The container walls standing in the scene, world frame (``bin``, ``tray``; () on an open table).
    """

    round: int
    step: int
    T_world_cam: np.ndarray
    objects: tuple[tuple[int, GraspableObject, np.ndarray], ...]
    rng: np.random.Generator
    walls: tuple[StaticBox, ...] = ()


Policy = Callable[[np.ndarray, np.ndarray, "np.ndarray | None", SceneInfo], "ClutterGrasp | None"]
