"""The public analytic metrics of docs/conventions.md, importable where the design card names them.

``dataset_gen.quality.force_closure / epsilon / volume`` (and their batched forms) live in
:mod:`dataset_gen.analytic.quality`; this module re-exports that module's public names.
"""

from dataset_gen.analytic.quality import *  # noqa: F401,F403
from dataset_gen.analytic.quality import __all__  # noqa: F401
