"""Contact wrench generators for the analytic grasp metrics (pure numpy).

A contact ``i`` at position ``p_i`` (object frame, metres) with OUTWARD unit surface normal ``n_i`` pushes
on the object along the inward direction ``d_i = -n_i``. Its admissible forces are discretised into a
finite set of *wrench generator points* ``w = (f, torque_scale * ((p_i - center) x f + tau_n d_i))``
(force in N per unit normal force, torque in N m per unit normal force, times ``torque_scale`` 1/m):

================  ====================================================================  ===========
contact model     generators per contact                                                count
================  ====================================================================  ===========
frictionless      the normal force ``d``                                                1
hard finger       the cone edges ``e_j = d + mu (cos t_j t1 + sin t_j t2)``             m
soft finger       the cone edges (no torsion) plus ``d`` with torsion ``+gamma d`` and   m + 2
                  ``-gamma d``, ``gamma = (2/3) mu r``
================  ====================================================================  ===========

Every generator has unit normal component (``f . d = 1``). ``t_j = 2 pi j / m`` and the inscribed
polyhedral cone touches the Coulomb cone ``|f_t| <= mu f_n`` along its edges, so it is conservative.
The soft-finger set is the "m + 2" set of DESIGN.md: torsion rides on the normal force only
(``|tau_n| <= gamma f_n``); there is no free-standing pure-torque column, so two soft fingers can only
resist what a real pair of fingers can (Nguyen's two-contact theorem holds).

Tangent frames. The azimuth of the discretised cone (where edge ``t_0`` points) changes the polyhedral
hull, so it is chosen from the grasp itself, which makes every metric invariant when the points, normals and
centre are rotated or translated together: ``t1`` is the tangential part of the first of these that is not
(nearly) parallel to the normal: ``center - p_i``; ``p_j - p_i`` for the other contact with the largest
tangential offset; the other contact normal with the largest tangential part; a fixed perpendicular of the
first contact's normal (only reached when all contacts and the centre lie on one line along the normals,
where the grasp is symmetric about that line); finally a fixed perpendicular of ``n_i`` itself.

Input validation raises :class:`GraspQualityError` (a ``ValueError``) naming the argument. Normals whose
length is within ``NORMAL_LENGTH_TOL`` (relative) of 1 are renormalised; longer or shorter ones are
rejected, since a badly scaled normal is usually a bug upstream (area-weighted or unnormalised normals).
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = [
    "GraspQualityError",
    "DEFAULT_FRICTION",
    "ContactType",
    "ContactModel",
    "WrenchNorm",
    "NORMAL_LENGTH_TOL",
    "torsion_coefficient",
    "tangent_basis",
    "reference_directions",
    "friction_cone_edges",
    "contact_wrenches",
    "wrench_points_batch",
]

NORMAL_LENGTH_TOL = 1e-3
"""Relative tolerance on ``|n| - 1`` below which a normal is silently renormalised (else rejected)."""

DEFAULT_FRICTION = 0.5
"""The one default pad-object Coulomb mu of the analytic labels and the samplers (docs/metrics.md: friction chain)."""

_REF_REL_TOL = 1e-6  # tangential part below this (relative) does not define a tangent direction


class GraspQualityError(ValueError):
    """Invalid input to a grasp-quality function (the message names the argument and what was expected)."""


class ContactType(enum.Enum):
    """Point-contact type of a fingertip (Salisbury's contact types)."""

    FRICTIONLESS = "frictionless"
    HARD_FINGER = "hard_finger"
    SOFT_FINGER = "soft_finger"

    @classmethod
    def from_flags(cls, friction: float, soft_fingers: bool) -> ContactType:
        """The model the public API means (``friction == 0`` is frictionless whatever ``soft_fingers``)."""
        if float(friction) == 0.0:
            return cls.FRICTIONLESS
        return _SOFT_FLAG[bool(soft_fingers)]

    def generators_per_contact(self, num_cone_edges: int) -> int:
        """Number of wrench generator points a contact contributes."""
        return _GENERATOR_COUNT[self](int(num_cone_edges))


_SOFT_FLAG = {False: ContactType.HARD_FINGER, True: ContactType.SOFT_FINGER}
_GENERATOR_COUNT: dict[ContactType, Callable[[int], int]] = {
    ContactType.FRICTIONLESS: lambda m: 1,
    ContactType.HARD_FINGER: lambda m: m,
    ContactType.SOFT_FINGER: lambda m: m + 2,
}


def torsion_coefficient(friction: Any, torsion_radius: float) -> np.ndarray:
    """Soft-finger torsion per unit normal force, ``gamma = (2/3) mu r``, metres (DESIGN.md).

    The torsional friction of a uniformly pressed disc of radius r: ``int_0^r mu p 2 pi s^2 ds / (pi r^2 p)``,
    the same as the simulator's spinning friction for that pad (``dataset_gen.sim``).
    """
    return (2.0 / 3.0) * float(torsion_radius) * np.asarray(friction, dtype=np.float64)


# ----------------------------------------------------------------------------------------------- validation


def _finite_array(value: Any, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise GraspQualityError(f"{name}: expected an array of numbers, got {type(value).__name__}") from exc
    if not np.all(np.isfinite(arr)):
        raise GraspQualityError(f"{name}: expected finite values, got NaN or inf")
    return arr


def validate_contacts(points: Any, normals: Any, *, batch: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Check and convert contacts.

    Args:
        points: (k, 3) contact positions, or (N, k, 3) when ``batch``; metres, object frame.
        normals: outward unit normals, same shape as ``points``.
        batch: whether a leading grasp axis is expected.

    Returns:
        ``(points, normals)`` as float64 arrays, normals renormalised.
    """
    ndim = 3 if batch else 2
    want = "(N, k, 3)" if batch else "(k, 3)"
    p = _finite_array(points, "points")
    n = _finite_array(normals, "normals")
    for arr, name in ((p, "points"), (n, "normals")):
        if arr.ndim != ndim or arr.shape[-1] != 3 or arr.shape[-2] < 1:
            raise GraspQualityError(f"{name}: expected shape {want} with k >= 1, got {arr.shape}")
    if p.shape != n.shape:
        raise GraspQualityError(f"normals: expected the shape of points {p.shape}, got {n.shape}")
    length = np.sqrt(np.einsum("...i,...i->...", n, n))
    if np.any(length < 1e-12):
        where = tuple(int(i) for i in np.argwhere(length < 1e-12)[0])
        raise GraspQualityError(f"normals: expected unit vectors, normals{list(where)} has zero length")
    bad = np.abs(length - 1.0) > NORMAL_LENGTH_TOL
    if np.any(bad):
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        raise GraspQualityError(
            f"normals: expected unit vectors (|n| within {NORMAL_LENGTH_TOL} of 1), "
            f"normals{list(where)} has length {length[where]:.6g}"
        )
    return p, n / length[..., None]


def validate_nonnegative(value: Any, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """A finite, >= 0 scalar (``shape is None``) or an array broadcastable to ``shape``."""
    arr = _finite_array(value, name)
    if shape is None:
        if arr.ndim != 0:
            raise GraspQualityError(f"{name}: expected a scalar, got shape {arr.shape}")
    else:
        if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] not in (1, shape[0])):
            raise GraspQualityError(f"{name}: expected a scalar or shape {shape}, got shape {arr.shape}")
        arr = np.broadcast_to(arr, shape).astype(np.float64)
    if np.any(arr < 0):
        raise GraspQualityError(f"{name}: expected values >= 0, got {np.min(arr):.6g}")
    return arr


def validate_edges(num_cone_edges: Any) -> int:
    """A cone discretisation of at least 3 edges (an integer; bools rejected)."""
    if isinstance(num_cone_edges, bool) or not isinstance(num_cone_edges, int | np.integer):
        raise GraspQualityError(f"num_cone_edges: expected an int >= 3, got {num_cone_edges!r}")
    if int(num_cone_edges) < 3:
        raise GraspQualityError(f"num_cone_edges: expected an int >= 3, got {int(num_cone_edges)}")
    return int(num_cone_edges)


def validate_center(center: Any, batch_size: int | None = None) -> np.ndarray:
    """Torque reference point: None -> origin; (3,) or, in batch form, (N, 3)."""
    if center is None:
        c = np.zeros(3)
    else:
        c = _finite_array(center, "center")
    if batch_size is None:
        if c.shape != (3,):
            raise GraspQualityError(f"center: expected shape (3,), got {c.shape}")
        return c
    if c.shape not in ((3,), (batch_size, 3)):
        raise GraspQualityError(f"center: expected shape (3,) or ({batch_size}, 3), got {c.shape}")
    return np.broadcast_to(c, (batch_size, 3)).astype(np.float64)


# ------------------------------------------------------------------------------------------- contact model


class WrenchNorm(enum.Enum):
    """How contact forces are bounded: L1 = total normal force <= 1 (GWH), Linf = each <= 1 (GWS)."""

    L1 = "L1"
    LINF = "Linf"

    @classmethod
    def parse(cls, value: Any) -> WrenchNorm:
        """Accept a WrenchNorm or one of ``"L1"``, ``"Linf"``, ``"L-inf"``, ``"inf"`` (case-insensitive)."""
        if isinstance(value, WrenchNorm):
            return value
        key = value.lower() if isinstance(value, str) else None
        if key not in _NORM_ALIASES:
            raise GraspQualityError(f"norm: expected one of 'L1', 'Linf', got {value!r}")
        return _NORM_ALIASES[key]


_NORM_ALIASES = {
    "l1": WrenchNorm.L1, "linf": WrenchNorm.LINF, "l-inf": WrenchNorm.LINF, "inf": WrenchNorm.LINF,
}


@dataclasses.dataclass(frozen=True)
class ContactModel:
    """How the fingers touch the object, shared by every analytic metric (one value instead of 6 keywords).

    Attributes:
        friction: Coulomb mu >= 0 of the pad-object pair (0 = frictionless); the nominal value, which the
            batch functions' per-grasp ``friction`` arrays override (robust samples). Default
            :data:`DEFAULT_FRICTION` (docs/metrics.md: the friction chain).
        soft_fingers: Soft-finger torsion ``|tau_n| <= gamma f_n`` about each contact normal.
        num_cone_edges: Edges m >= 3 of the inscribed polyhedral friction cone.
        torsion_radius: Soft contact radius r >= 0, metres (gamma from :func:`torsion_coefficient`).
        torque_scale: Factor >= 0 on every torque, 1/m (pass ``1 / rho`` to compare objects of any size).
        norm: Wrench norm of epsilon and volume, ``"L1"`` (GWH) or ``"Linf"`` (GWS); stored normalised.
    """

    friction: float = DEFAULT_FRICTION
    soft_fingers: bool = False
    num_cone_edges: int = 8
    torsion_radius: float = 0.005
    torque_scale: float = 1.0
    norm: str = "L1"

    def __post_init__(self) -> None:
        object.__setattr__(self, "friction", float(validate_nonnegative(self.friction, "friction")))
        object.__setattr__(self, "num_cone_edges", validate_edges(self.num_cone_edges))
        object.__setattr__(self, "torsion_radius",
                           float(validate_nonnegative(self.torsion_radius, "torsion_radius")))
        object.__setattr__(self, "torque_scale", float(validate_nonnegative(self.torque_scale, "torque_scale")))
        object.__setattr__(self, "norm", WrenchNorm.parse(self.norm).value)
        if not isinstance(self.soft_fingers, bool | np.bool_):
            raise GraspQualityError(f"soft_fingers: expected a bool, got {self.soft_fingers!r}")
        object.__setattr__(self, "soft_fingers", bool(self.soft_fingers))

    @property
    def wrench_norm(self) -> WrenchNorm:
        """The norm as an enum."""
        return WrenchNorm.parse(self.norm)

    def frictional_type(self) -> ContactType:
        """The contact type of a contact with mu > 0 (hard or soft finger)."""
        return ContactType.from_flags(1.0, self.soft_fingers)

    def replace(self, **changes: Any) -> ContactModel:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


# ------------------------------------------------------------------------------------------- tangent frames


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (broadcasting): ``np.cross``'s arithmetic, faster for small stacks."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def _fixed_perpendicular(n: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to unit ``n`` (..., 3), continuous except at n_z = 0 (Duff et al. 2017)."""
    sign = np.where(n[..., 2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + n[..., 2])
    b = n[..., 0] * n[..., 1] * a
    return np.stack((1.0 + sign * n[..., 0] ** 2 * a, sign * b, -sign * n[..., 0]), axis=-1)


def _tangential(v: np.ndarray, n: np.ndarray) -> np.ndarray:
    return v - np.einsum("...i,...i->...", v, n)[..., None] * n


def tangent_basis(normals: np.ndarray, reference: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Right-handed tangent axes of each contact.

    Args:
        normals: (..., 3) unit normals.
        reference: optional (..., 3) direction whose tangential part becomes ``t1``; where it is (nearly)
            parallel to the normal, or not given, a fixed perpendicular of the normal is used.

    Returns:
        ``(t1, t2)``, each (..., 3) unit, with ``t2 = n x t1``.
    """
    n = np.asarray(normals, dtype=np.float64)
    t1 = _fixed_perpendicular(n)
    if reference is not None:
        r = _tangential(np.broadcast_to(np.asarray(reference, dtype=np.float64), n.shape), n)
        norm = np.linalg.norm(r, axis=-1)
        scale = np.linalg.norm(reference, axis=-1)
        ok = norm > _REF_REL_TOL * np.maximum(scale, 1e-300)
        t1 = np.where(ok[..., None], r / np.where(ok, norm, 1.0)[..., None], t1)
    return t1, cross3(n, t1)


def reference_directions(points: np.ndarray, normals: np.ndarray, center: np.ndarray) -> np.ndarray:
    """Rotation-equivariant tangent reference of every contact (see the module docstring).

    Args:
        points: (N, k, 3) contact positions.
        normals: (N, k, 3) unit normals.
        center: (N, 3) torque reference point.

    Returns:
        (N, k, 3) unit tangent vectors ``t1``.
    """
    nb, k, _ = points.shape
    rel = points - center[:, None, :]
    length = np.max(np.linalg.norm(rel, axis=-1), axis=1)  # (N,)
    if k > 1:
        diff = points[:, None, :, :] - points[:, :, None, :]  # [b, i, j] = p_j - p_i
        length = np.maximum(length, np.max(np.linalg.norm(diff, axis=-1), axis=(1, 2)))
    length = np.maximum(length, 1e-300)[:, None]  # (N, 1)

    chosen = np.zeros_like(points)
    done = np.zeros((nb, k), dtype=bool)

    def offer(cand: np.ndarray, scale: np.ndarray | float) -> None:
        tan = _tangential(cand, normals)
        norm = np.linalg.norm(tan, axis=-1)
        ok = (norm > _REF_REL_TOL * scale) & ~done
        chosen[ok] = tan[ok] / norm[ok][:, None]
        done[ok] = True

    offer(-rel, length)
    if k > 1 and not done.all():
        dt = _tangential(diff, normals[:, :, None, :])
        j = np.argmax(np.linalg.norm(dt, axis=-1), axis=2)  # (N, k)
        offer(np.take_along_axis(diff, j[:, :, None, None], axis=2)[:, :, 0, :], length)
        if not done.all():
            nt = _tangential(np.broadcast_to(normals[:, None, :, :], diff.shape), normals[:, :, None, :])
            j = np.argmax(np.linalg.norm(nt, axis=-1), axis=2)
            others = np.take_along_axis(np.broadcast_to(normals[:, None, :, :], diff.shape),
                                        j[:, :, None, None], axis=2)[:, :, 0, :]
            offer(others, 1.0)
    if not done.all():
        offer(np.broadcast_to(_fixed_perpendicular(normals[:, :1, :]), normals.shape), 1.0)
    if not done.all():
        fallback = _fixed_perpendicular(normals)
        chosen[~done] = fallback[~done]
    return chosen


# ---------------------------------------------------------------------------------------------- generators


def _cone_edges(normals: np.ndarray, t1: np.ndarray, friction: np.ndarray, m: int) -> np.ndarray:
    """(..., k, m, 3) edges ``-n + mu (cos t_j t1 + sin t_j t2)``; ``friction`` broadcasts to (..., k)."""
    t2 = cross3(normals, t1)
    theta = 2.0 * np.pi * np.arange(m) / m
    tangent = np.cos(theta)[:, None] * t1[..., None, :] + np.sin(theta)[:, None] * t2[..., None, :]
    mu = np.asarray(friction, dtype=np.float64)[..., None, None]
    return -normals[..., None, :] + mu * tangent


def friction_cone_edges(normals: Any, friction: Any, num_cone_edges: int = 8, *,
                        reference: Any = None) -> np.ndarray:
    """Edges of the inscribed polyhedral friction cone of each contact.

    Args:
        normals: (k, 3) outward unit normals (object frame).
        friction: Coulomb coefficient mu >= 0.
        num_cone_edges: m >= 3 edges.
        reference: optional (k, 3) directions fixing the azimuth of edge 0 (see :func:`tangent_basis`).

    Returns:
        (k, m, 3) force directions with unit inward normal component (N per N of normal force).
    """
    n = _finite_array(normals, "normals")
    if n.ndim != 2 or n.shape[-1] != 3:
        raise GraspQualityError(f"normals: expected shape (k, 3), got {n.shape}")
    _, n = validate_contacts(np.zeros_like(n), n)
    mu = validate_nonnegative(friction, "friction")
    m = validate_edges(num_cone_edges)
    ref = None if reference is None else _finite_array(reference, "reference")
    t1, _ = tangent_basis(n, ref)
    return _cone_edges(n, t1, mu, m)


def _frictionless(points, normals, t1, mu, gamma, m):
    return -normals[..., None, :], np.zeros(normals.shape[:-1] + (1, 3))


def _hard(points, normals, t1, mu, gamma, m):
    edges = _cone_edges(normals, t1, mu, m)
    return edges, np.zeros_like(edges)


def _soft(points, normals, t1, mu, gamma, m):
    edges = _cone_edges(normals, t1, mu, m)
    d = -normals[..., None, :]
    forces = np.concatenate((edges, d, d), axis=-2)
    g = np.asarray(gamma, dtype=np.float64)[..., None]  # broadcasts to (..., k, 1)
    torsion = np.zeros_like(forces)
    torsion[..., m, :] = g * d[..., 0, :]
    torsion[..., m + 1, :] = -g * d[..., 0, :]
    return forces, torsion


_GENERATORS: dict[ContactType, Callable[..., tuple[np.ndarray, np.ndarray]]] = {
    ContactType.FRICTIONLESS: _frictionless,
    ContactType.HARD_FINGER: _hard,
    ContactType.SOFT_FINGER: _soft,
}


def wrench_points_batch(points: np.ndarray, normals: np.ndarray, friction: np.ndarray, model: ContactType,
                        num_cone_edges: int, torsion_radius: float, center: np.ndarray,
                        torque_scale: np.ndarray) -> np.ndarray:
    """Wrench generator points of a batch of validated grasps (no checks; see :func:`contact_wrenches`).

    Args:
        points: (N, k, 3) contact positions, metres.
        normals: (N, k, 3) outward unit normals.
        friction: (N,) Coulomb coefficients.
        model: contact model (the same for the whole batch).
        num_cone_edges: m.
        torsion_radius: soft-finger contact radius r, metres.
        center: (N, 3) torque reference point.
        torque_scale: (N,) factor on every torque (1/m).

    Returns:
        (N, k, w, 6) generators ``[force (3), torque (3)]``.
    """
    t1 = reference_directions(points, normals, center)
    gamma = torsion_coefficient(friction, torsion_radius)[:, None]  # (N, 1) broadcast over contacts
    forces, torsion = _GENERATORS[model](points, normals, t1, friction[:, None], gamma, num_cone_edges)
    rel = (points - center[:, None, :])[:, :, None, :]
    torques = (cross3(rel, forces) + torsion) * torque_scale[:, None, None, None]
    return np.concatenate((forces, torques), axis=-1)


def contact_wrenches(points: Any, normals: Any, friction: Any, *, soft_fingers: bool = False,
                     num_cone_edges: int = 8, torsion_radius: float = 0.005, center: Any = None,
                     torque_scale: float = 1.0, model: ContactType | None = None) -> np.ndarray:
    """Per-contact wrench generator points of one grasp.

    Args:
        points: (k, 3) contact positions, metres, object frame.
        normals: (k, 3) outward unit normals.
        friction: Coulomb mu >= 0 (0 = frictionless).
        soft_fingers: soft-finger torsion (ignored when ``friction == 0``).
        num_cone_edges: m >= 3.
        torsion_radius: r >= 0 in ``gamma = (2/3) mu r``, metres.
        center: (3,) torque reference point (default origin; pass the centre of mass).
        torque_scale: factor >= 0 on every torque, 1/m (e.g. 1/rho).
        model: overrides the model chosen from ``friction`` and ``soft_fingers``.

    Returns:
        (k, w, 6) generators ``[force N, torque_scale * torque N m]`` per unit normal force, with w = 1, m or
        m + 2 for the frictionless, hard and soft models.
    """
    p, n = validate_contacts(points, normals)
    mu = validate_nonnegative(friction, "friction")
    m = validate_edges(num_cone_edges)
    r = float(validate_nonnegative(torsion_radius, "torsion_radius"))
    c = validate_center(center)
    ts = validate_nonnegative(torque_scale, "torque_scale")
    if model is None:
        model = ContactType.from_flags(float(mu), soft_fingers)
    elif not isinstance(model, ContactType):
        raise GraspQualityError(f"model: expected a ContactType, got {model!r}")
    w = wrench_points_batch(p[None], n[None], mu.reshape(1), model, m, r, c[None], ts.reshape(1))
    return w[0]
