"""House rules of the code base that a reviewer would otherwise check by hand (docs/interfaces.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dataset_gen", "models")
ENTRY_POINTS = ("train.py", "eval.py", "predict.py")
MAX_LINES = 640  # "no module over ~600 lines"


def _modules() -> list[Path]:
    files = [p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))]
    return files + [ROOT / e for e in ENTRY_POINTS]


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_module_opens_with_a_docstring_and_stays_small(path: Path):
    text = path.read_text()
    doc = ast.get_docstring(ast.parse(text))
    assert doc, f"{path.relative_to(ROOT)}: no module docstring (what it does, where it sits in the pipeline)"
    if path.name != "__init__.py" or text.strip().count("\n") > 3:
        lines = [ln for ln in doc.splitlines() if ln.strip()]
        assert len(lines) >= 2, f"{path.relative_to(ROOT)}: the docstring needs a second line (where it sits)"
    n = text.count("\n")
    assert n <= MAX_LINES, f"{path.relative_to(ROOT)}: {n} lines; split it (one job per module)"


def test_the_public_metrics_stay_where_the_design_card_names_them():
    from dataset_gen import quality

    for name in ("force_closure", "epsilon", "volume"):
        assert callable(getattr(quality, name))


def _call_name(node: ast.Call) -> str:
    f = node.func
    if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name):
        return f"{f.value.id}.{f.attr}"
    return f.id if isinstance(f, ast.Name) else ""


def test_no_pickle_loading_anywhere():
    """Nothing a user hands in is unpickled or evaluated (docs/conventions.md): every torch.load passes
    weights_only=True, no np.load allows pickles, no pickle/yaml.load/eval/exec."""
    bad = []
    for path in _modules():
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Call):
                continue
            name, kw = _call_name(node), {k.arg: k.value for k in node.keywords}
            where = f"{path.relative_to(ROOT)}:{node.lineno}: {name}"
            if name == "torch.load" and not (isinstance(kw.get("weights_only"), ast.Constant)
                                             and kw["weights_only"].value is True):
                bad.append(where + " without weights_only=True")
            if name == "np.load" and isinstance(kw.get("allow_pickle"), ast.Constant) and kw["allow_pickle"].value:
                bad.append(where + " with allow_pickle=True")
            if name in ("pickle.load", "pickle.loads", "yaml.load", "yaml.unsafe_load", "eval", "exec"):
                bad.append(where)
    assert not bad, bad
