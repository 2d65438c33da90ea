"""Parallel-jaw grasps: pose helpers, a struct-of-arrays batch and a thin per-grasp view.

Frames (DESIGN.md): ``T_obj_grasp`` (4, 4) maps gripper-frame points into the object frame. Gripper frame:
origin midway between the pads, x = closing axis (from the -x jaw to the +x jaw), z = approach (palm towards
object), y = z cross x. Metres throughout.

A :class:`GraspBatch` holds N grasps as named arrays (``T_obj_grasp``, ``width``, ``contacts``, ``normals``,
``valid``). Batches are immutable: selection, :meth:`GraspBatch.transform` and :func:`concatenate` return new
batches and never change their input. ``contacts[:, 0]`` is the contact of the -x jaw, ``contacts[:, 1]``
that of the +x jaw; ``normals`` are the OUTWARD surface normals there (NaN where no contact is known).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "GraspError",
    "GRASP_KEYS",
    "grasp_pose",
    "grasp_poses",
    "ParallelJawGrasp",
    "GraspBatch",
    "concatenate",
]

GRASP_KEYS = {
    "T_obj_grasp": "transforms",
    "width": "widths",
    "contacts": "contacts",
    "normals": "normals",
    "valid": "valid",
}
"""Batch field -> array name under the ``grasps/`` prefix of an object shard (docs/interfaces.md)."""

_FLIP = np.diag([-1.0, -1.0, 1.0, 1.0])  # rotation by pi about the approach axis z


class GraspError(ValueError):
    """Bad grasp input (wrong shape, degenerate axes, missing arrays); the message names the argument."""


def _unit_rows(v: np.ndarray, name: str) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    bad = ~(norm[..., 0] > 1e-12) | ~np.all(np.isfinite(v), axis=-1)
    if np.any(bad):
        idx = np.flatnonzero(np.atleast_1d(bad))[:5].tolist()
        raise GraspError(f"{name}: expected finite non-zero vectors, got zero/non-finite rows {idx}")
    return v / norm


def grasp_poses(centers: Any, axes: Any, approaches: Any) -> np.ndarray:
    """Gripper poses from centres, closing axes and approach directions (batched).

    x = normalised axis; z = approach orthogonalised against x (Gram-Schmidt) and normalised; y = z cross x.

    Args:
        centers: (N, 3) grasp centres, object frame, m.
        axes: (N, 3) closing axes (any length > 0).
        approaches: (N, 3) approach directions, not parallel to the axes.

    Returns:
        (N, 4, 4) float64 ``T_obj_grasp`` with det(R) = +1.

    Raises:
        GraspError: Wrong shapes, zero axes, or approaches parallel to their axes.
    """
    c = np.asarray(centers, dtype=np.float64)
    a = np.asarray(axes, dtype=np.float64)
    z = np.asarray(approaches, dtype=np.float64)
    for name, v in (("centers", c), ("axes", a), ("approaches", z)):
        if v.ndim != 2 or v.shape[1] != 3:
            raise GraspError(f"{name}: expected shape (N, 3), got {v.shape}")
    if not (len(c) == len(a) == len(z)):
        raise GraspError(f"centers/axes/approaches: lengths differ ({len(c)}, {len(a)}, {len(z)})")
    if not np.all(np.isfinite(c)):
        raise GraspError("centers: expected finite values")
    x = _unit_rows(a, "axes")
    scale = np.linalg.norm(z, axis=1)
    z = z - np.sum(z * x, axis=1, keepdims=True) * x
    norm = np.linalg.norm(z, axis=1)
    bad = ~(norm > 1e-9 * scale) | ~(scale > 0)
    if np.any(bad):
        rows = np.flatnonzero(bad)[:5].tolist()
        raise GraspError(f"approaches: zero or parallel to the closing axis at rows {rows}")
    z = z / norm[:, None]
    y = np.cross(z, x)
    T = np.zeros((len(c), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, y, z, c
    T[:, 3, 3] = 1.0
    return T


def grasp_pose(center: Any, axis: Any, approach: Any) -> np.ndarray:
    """One gripper pose ``T_obj_grasp`` (4, 4) from a centre (3,), closing axis (3,) and approach (3,).

    See :func:`grasp_poses` for the construction and errors.
    """
    c, a, z = (np.asarray(v, dtype=np.float64) for v in (center, axis, approach))
    for name, v in (("center", c), ("axis", a), ("approach", z)):
        if v.shape != (3,):
            raise GraspError(f"{name}: expected shape (3,), got {v.shape}")
    return grasp_poses(c[None], a[None], z[None])[0]


@dataclass(frozen=True)
class ParallelJawGrasp:
    """One grasp, a thin view of a batch row (object frame, m).

    Attributes:
        center: (3,) grasp centre.
        axis: (3,) unit closing axis (gripper x).
        approach: (3,) unit approach direction (gripper z).
        width: jaw opening at contact (closed width), m; NaN if unknown.
    """

    center: np.ndarray
    axis: np.ndarray
    approach: np.ndarray
    width: float

    @property
    def T_obj_grasp(self) -> np.ndarray:
        """(4, 4) gripper pose in the object frame."""
        return grasp_pose(self.center, self.axis, self.approach)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _rigid(T: Any, name: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise GraspError(f"{name}: expected a finite (4, 4) rigid transform, got shape {T.shape}")
    R = T[:3, :3]
    if not (np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0 and np.allclose(T[3], [0, 0, 0, 1])):
        raise GraspError(f"{name}: not a rigid transform (rotation not orthonormal with det +1, or bad last row)")
    return T


@dataclass(frozen=True)
class GraspBatch:
    """N parallel-jaw grasps as a struct of arrays, all in one (object) frame.

    Attributes:
        T_obj_grasp: (N, 4, 4) float64 gripper poses.
        width: (N,) float64 closed jaw width (distance between the contacts along x), m; NaN if unknown.
        contacts: (N, 2, 3) float64 contact points [-x jaw, +x jaw], m; NaN where not found.
        normals: (N, 2, 3) float64 outward unit surface normals at the contacts; NaN where not found.
        valid: (N,) bool, True where both contacts were found within the gripper's opening.

    The arrays are copied on construction and read-only; every operation returns a new batch.
    """

    T_obj_grasp: np.ndarray
    width: np.ndarray
    contacts: np.ndarray
    normals: np.ndarray
    valid: np.ndarray

    def __post_init__(self) -> None:
        T = np.array(self.T_obj_grasp, dtype=np.float64)
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise GraspError(f"T_obj_grasp: expected shape (N, 4, 4), got {T.shape}")
        n = len(T)
        expected = {"width": (n,), "contacts": (n, 2, 3), "normals": (n, 2, 3), "valid": (n,)}
        arrays = {"T_obj_grasp": T}
        for name, shape in expected.items():
            dtype = bool if name == "valid" else np.float64
            a = np.array(getattr(self, name), dtype=dtype)
            if a.shape != shape:
                raise GraspError(f"{name}: expected shape {shape} for {n} grasps, got {a.shape}")
            arrays[name] = a
        for name, a in arrays.items():
            object.__setattr__(self, name, _readonly(a))

    # --- construction ---------------------------------------------------------------------------
    @classmethod
    def empty(cls) -> GraspBatch:
        """A batch of zero grasps."""
        return cls(np.zeros((0, 4, 4)), np.zeros(0), np.zeros((0, 2, 3)), np.zeros((0, 2, 3)), np.zeros(0, bool))

    @classmethod
    def from_poses(cls, T_obj_grasp: Any, width: Any = None) -> GraspBatch:
        """Grasps with poses (and optionally widths) but no contacts yet (contacts NaN, valid False)."""
        T = np.asarray(T_obj_grasp, dtype=np.float64)
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise GraspError(f"T_obj_grasp: expected shape (N, 4, 4), got {T.shape}")
        n = len(T)
        w = np.full(n, np.nan) if width is None else np.broadcast_to(np.asarray(width, dtype=np.float64), (n,))
        nan = np.full((n, 2, 3), np.nan)
        return cls(T, w, nan, nan, np.zeros(n, bool))

    @classmethod
    def from_grasps(cls, grasps: Sequence[ParallelJawGrasp]) -> GraspBatch:
        """A batch from per-grasp views (no contacts: NaN, valid False)."""
        if len(grasps) == 0:
            return cls.empty()
        T = grasp_poses([g.center for g in grasps], [g.axis for g in grasps], [g.approach for g in grasps])
        return cls.from_poses(T, [g.width for g in grasps])

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, Any], prefix: str = "grasps/") -> GraspBatch:
        """Inverse of :meth:`to_arrays`; raises GraspError naming a missing key."""
        kwargs = {}
        for field_name, key in GRASP_KEYS.items():
            full = prefix + key
            if full not in arrays:
                raise GraspError(f"arrays: missing key {full!r} (expected {[prefix + k for k in GRASP_KEYS.values()]})")
            kwargs[field_name] = arrays[full]
        return cls(**kwargs)

    def to_arrays(self, prefix: str = "grasps/") -> dict[str, np.ndarray]:
        """The batch as a dict of arrays, keys ``grasps/transforms``, ``grasps/widths``, ``grasps/contacts``,
        ``grasps/normals``, ``grasps/valid`` (docs/interfaces.md); the arrays are writable copies."""
        return {prefix + key: np.array(getattr(self, name)) for name, key in GRASP_KEYS.items()}

    # --- derived fields -------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.T_obj_grasp)

    @property
    def centers(self) -> np.ndarray:
        """(N, 3) grasp centres, m."""
        return self.T_obj_grasp[:, :3, 3]

    @property
    def axes(self) -> np.ndarray:
        """(N, 3) unit closing axes (gripper x)."""
        return self.T_obj_grasp[:, :3, 0]

    @property
    def approaches(self) -> np.ndarray:
        """(N, 3) unit approach directions (gripper z)."""
        return self.T_obj_grasp[:, :3, 2]

    # --- selection and transforms ---------------------------------------------------------------
    def select(self, index: Any) -> GraspBatch:
        """A new batch of the rows picked by a boolean mask (N,), integer indices or a slice."""
        if isinstance(index, (int, np.integer)):
            index = [index]
        idx = np.asarray(index) if not isinstance(index, slice) else index
        if isinstance(idx, np.ndarray) and idx.dtype == bool and idx.shape != (len(self),):
            raise GraspError(f"index: boolean mask of shape {idx.shape} for a batch of {len(self)} grasps")
        return GraspBatch(*(getattr(self, name)[idx] for name in GRASP_KEYS))

    def __getitem__(self, index: Any) -> ParallelJawGrasp | GraspBatch:
        """``batch[i]`` -> :class:`ParallelJawGrasp`; a mask, index array or slice -> a new batch."""
        if isinstance(index, (int, np.integer)):
            i = int(index)
            if not -len(self) <= i < len(self):
                raise IndexError(f"grasp index {i} out of range for a batch of {len(self)}")
            T = self.T_obj_grasp[i]
            return ParallelJawGrasp(center=T[:3, 3].copy(), axis=T[:3, 0].copy(), approach=T[:3, 2].copy(),
                                    width=float(self.width[i]))
        return self.select(index)

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]

    def transform(self, T_new_obj: Any) -> GraspBatch:
        """The same grasps expressed in another frame: poses ``T_new_obj @ T_obj_grasp``, contacts moved and
        normals rotated; widths and validity unchanged. ``T_new_obj`` (4, 4) rigid."""
        T = _rigid(T_new_obj, "T_new_obj")
        R, t = T[:3, :3], T[:3, 3]
        return GraspBatch(T[None] @ self.T_obj_grasp, self.width, self.contacts @ R.T + t, self.normals @ R.T,
                          self.valid)

    @staticmethod
    def concatenate(batches: Sequence[GraspBatch]) -> GraspBatch:
        """One batch with the rows of ``batches`` in order (an empty sequence gives an empty batch)."""
        batches = list(batches)
        if not batches:
            return GraspBatch.empty()
        for i, b in enumerate(batches):
            if not isinstance(b, GraspBatch):
                raise GraspError(f"batches[{i}]: expected a GraspBatch, got {type(b).__name__}")
        return GraspBatch(*(np.concatenate([getattr(b, name) for b in batches]) for name in GRASP_KEYS))

    def flipped(self) -> GraspBatch:
        """The same physical grasps with the jaws swapped (rotation by pi about the approach axis)."""
        return GraspBatch(self.T_obj_grasp @ _FLIP, self.width, self.contacts[:, ::-1], self.normals[:, ::-1],
                          self.valid)


concatenate = GraspBatch.concatenate
"""Module-level alias of :meth:`GraspBatch.concatenate`."""
