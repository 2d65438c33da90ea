"""Which module trains / evaluates which model kind (the ``kind:`` key of a train or eval config).

Each task module exposes ``Config`` (a frozen dataclass, the whole config of that task) and a function
(``train(cfg)`` or ``evaluate(cfg)``). Modules are imported lazily so one kind's dependencies never
slow down another's.
"""

from __future__ import annotations

import importlib
from types import ModuleType

TRAIN_TASKS: dict[str, str] = {
    "gqcnn": "models.gqcnn_train",
    "vae": "models.vae_train",
    "evaluator": "models.evaluator_train",
}

EVAL_TASKS: dict[str, str] = {
    "gqcnn": "models.gqcnn_eval",
    "sampler": "models.sampler_eval",
    "policy": "models.policy_eval",
}


def task_module(table: dict[str, str], kind: object, where: str) -> ModuleType:
    """Import the module registered for ``kind`` or raise a ValueError listing the valid kinds."""
    if kind not in table:
        raise ValueError(f"{where}: unknown or missing 'kind' {kind!r}; expected one of {sorted(table)}")
    return importlib.import_module(table[str(kind)])
