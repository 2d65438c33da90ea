"""Config pieces every model config shares: the dataset reference (``data.root`` in every train and eval config).

Sits under the train and eval configs of :mod:`models` (``data.root`` names a ``python -m dataset_gen`` folder).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DataRef"]


@dataclass(frozen=True)
class DataRef:
    """Which dataset an evaluation reads (the training configs' ``data`` sections carry the same ``root``).

    Attributes:
        root: Dataset folder (``python -m dataset_gen --out``); None: the task's documented fallback (e.g. the
            folder the checkpoint records, ``dataset.root`` of its metadata).
    """

    root: str | None = None
