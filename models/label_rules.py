"""Binary training labels from the continuous labels stored in a dataset.

A dataset stores every label as a continuous float32 column (``label/<source>/<metric>``, NaN = could not be
computed). A :class:`LabelConfig` turns those columns into one binary label at training or evaluation time::

    label:
      combine: all                      # all | any
      rules:
        analytic/gfo_margin: {">=": 1.0}
        physics/success_rate: {">=": 0.5}

Each ``(key, op, threshold)`` is one condition; conditions are combined with ``all`` (and) or ``any`` (or).
Several ops on one key (``{">": 0.001, "<": 0.01}``) give several conditions on that column.

NaN handling (``nan_policy``): ``"strict"`` (default) leaves a row undefined when any referenced column is NaN;
``"kleene"`` uses three-valued logic, so ``any`` is true as soon as one known condition is true and ``all`` is
false as soon as one known condition is false. Undefined rows are dropped by the callers and counted.
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

__all__ = [
    "LabelError",
    "LabelConfig",
    "DEFAULT_RULES",
    "LabelResult",
    "OPS",
    "column_key",
    "apply_label",
    "describe_label",
]

OPS: dict[str, Callable[[np.ndarray, float], np.ndarray]] = {
    ">": operator.gt,
    ">=": operator.ge,
    "<": operator.lt,
    "<=": operator.le,
    "==": operator.eq,
    "!=": operator.ne,
}

_COMBINE: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "all": lambda m: np.all(m, axis=0),
    "any": lambda m: np.any(m, axis=0),
}


class LabelError(ValueError):
    """A label definition is malformed, or a column it needs is absent (the message names the key)."""


def column_key(key: str) -> str:
    """Shard array name of a label key: ``analytic/epsilon`` -> ``label/analytic/epsilon`` (idempotent)."""
    return key if key.startswith("label/") else f"label/{key}"


DEFAULT_RULES: dict[str, dict[str, float]] = {"analytic/gfo_margin": {">=": 1.0}}
"""The default training label: the label report's best predictor of physics success (docs/labels.md), positive
when the grasp holds the physics protocol's loads (capacity >= 1)."""


@dataclass(frozen=True)
class LabelConfig:
    """A binary label defined by thresholds on stored label columns.

    Attributes:
        rules: Label key (``<source>/<metric>``, with or without the ``label/`` prefix) -> {op: threshold},
            op one of ``>``, ``>=``, ``<``, ``<=``, ``==``, ``!=``.
        combine: ``all`` (every condition holds) or ``any`` (at least one holds).
        nan_policy: ``strict`` (a NaN in any referenced column leaves the row undefined) or ``kleene``.
    """

    rules: dict[str, dict[str, float]] = field(default_factory=lambda: dict(DEFAULT_RULES))
    combine: Literal["all", "any"] = "all"
    nan_policy: Literal["strict", "kleene"] = "strict"

    def __post_init__(self) -> None:
        if not self.rules:
            raise LabelError("label.rules: expected at least one {key: {op: threshold}} rule, got none")
        for key, conds in self.rules.items():
            if not isinstance(key, str) or not key.strip("/").removeprefix("label/"):
                raise LabelError(f"label.rules: expected a label key like 'analytic/robust_epsilon', got {key!r}")
            if not isinstance(conds, Mapping) or not conds:
                raise LabelError(f"label.rules.{key}: expected a mapping {{op: threshold}}, got {conds!r}")
            for op, thr in conds.items():
                if op not in OPS:
                    raise LabelError(f"label.rules.{key}: unknown op {op!r}; expected one of {list(OPS)}")
                if isinstance(thr, bool) or not isinstance(thr, (int, float)) or not np.isfinite(thr):
                    raise LabelError(f"label.rules.{key}.{op}: expected a finite number, got {thr!r}")
        if self.combine not in _COMBINE:
            raise LabelError(f"label.combine: expected one of {list(_COMBINE)}, got {self.combine!r}")
        if self.nan_policy not in ("strict", "kleene"):
            raise LabelError(f"label.nan_policy: expected 'strict' or 'kleene', got {self.nan_policy!r}")

    @property
    def columns(self) -> list[str]:
        """Shard array names this label reads (``label/...``), in rule order."""
        return [column_key(k) for k in self.rules]

    def conditions(self) -> list[tuple[str, str, float]]:
        """Flat ``(column, op, threshold)`` list."""
        return [(column_key(k), op, float(t)) for k, conds in self.rules.items() for op, t in conds.items()]


@dataclass(frozen=True)
class LabelResult:
    """Binary labels of M rows.

    Attributes:
        y: (M,) bool label (False where undefined).
        defined: (M,) bool, False where the label could not be decided (NaN inputs).
    """

    y: np.ndarray
    defined: np.ndarray

    @property
    def n_dropped(self) -> int:
        return int((~self.defined).sum())

    @property
    def n_pos(self) -> int:
        return int((self.y & self.defined).sum())


def apply_label(columns: Mapping[str, np.ndarray], cfg: LabelConfig, *, where: str = "") -> LabelResult:
    """Evaluate a label definition on a shard's (or any mapping's) label columns.

    Args:
        columns: Array name -> (M,) values; looked up as ``label/<key>`` (the prefix may be given or not).
        cfg: The label definition.
        where: Prefix for error messages (e.g. the shard path).

    Raises:
        LabelError: A referenced column is absent or has the wrong shape.
    """
    conds = cfg.conditions()
    values = []
    m = None
    for col, _, _ in conds:
        if col not in columns:
            present = sorted(k for k in columns if k.startswith("label/"))
            raise LabelError(f"{where or 'label'}: label column {col!r} not present; available: {present}")
        v = np.asarray(columns[col], dtype=np.float64)
        if v.ndim != 1 or (m is not None and v.shape[0] != m):
            raise LabelError(f"{where or 'label'}: {col!r} has shape {v.shape}, expected ({m or 'M'},)")
        m = v.shape[0]
        values.append(v)
    finite = np.stack([np.isfinite(v) for v in values])
    with np.errstate(invalid="ignore"):
        truth = np.stack([OPS[op](v, thr) for v, (_, op, thr) in zip(values, conds)]) & finite
    y = _COMBINE[cfg.combine](truth)
    if cfg.nan_policy == "strict":
        defined = finite.all(axis=0)
    elif cfg.combine == "any":  # kleene: true if any known-true, else decided only when all are known
        defined = truth.any(axis=0) | finite.all(axis=0)
    else:  # kleene all: false if any known-false, else decided only when all are known
        known_false = (finite & ~truth).any(axis=0)
        defined = known_false | finite.all(axis=0)
    return LabelResult(y=y & defined, defined=defined)


def describe_label(cfg: LabelConfig) -> str:
    """Human-readable form, e.g. ``analytic/gfo_margin >= 1.0 and physics/success_rate >= 0.5``."""
    joiner = " and " if cfg.combine == "all" else " or "
    return joiner.join(f"{c.removeprefix('label/')} {op} {thr:g}" for c, op, thr in cfg.conditions())
