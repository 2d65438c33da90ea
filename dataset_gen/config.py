"""One typed config system for every entry point.

Configs are frozen dataclasses. YAML (or a plain dict) is turned into them by :func:`from_dict`, which
rejects unknown keys (listing the valid ones), type-checks every value and builds nested dataclasses.
Command-line overrides are ``dotted.key=value`` strings whose value is parsed as YAML and type-checked
against the field, never ``eval``-ed.

A config file may state only its differences from another: a top-level ``base:`` (a path relative to the file, or a
list of them) is merged first, mappings deeply, every other value replaced, then the file's own keys on top
(:func:`load_yaml`; docs/configs.md). ``python -m dataset_gen.config PATH [key=value ...]`` prints the merged mapping.

Example:
    >>> @dataclasses.dataclass(frozen=True)
    ... class Opt:
    ...     lr: float = 1e-3
    >>> from_dict(Opt, {"lr": 0.1}).lr
    0.1
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import enum
import hashlib
import json
import os
import sys
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar, Union

import yaml

T = TypeVar("T")

__all__ = [
    "ConfigError",
    "from_dict",
    "to_dict",
    "load_yaml",
    "load_config",
    "apply_overrides",
    "config_hash",
    "without_fields",
    "save_config",
    "require_fields",
    "make_parser",
    "main",
]


class ConfigError(ValueError):
    """A config file or override is invalid (names the file, the key and what was expected)."""


def _type_name(tp: Any) -> str:
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def _convert(tp: Any, value: Any, where: str) -> Any:
    """Check ``value`` against type ``tp`` and convert it (lists -> tuples, dicts -> dataclasses)."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return _plain(value)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(arg, value, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(f"{where}: expected {_type_name(tp)}, got {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{where}: expected one of {list(args)}, got {value!r}")
        return value
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        hook = getattr(tp, "_from_config_value", None)
        if hook is not None:
            built = hook(value, where)
            if built is not None:
                return built
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping for {tp.__name__}, got {value!r}")
        return from_dict(tp, value, where=where)
    if origin in (tuple, list, Sequence) or tp in (tuple, list):
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis):
            if len(args) != len(value):
                raise ConfigError(f"{where}: expected a list of {len(args)} items, got {len(value)}")
            return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
        item = args[0] if args else Any
        return tuple(_convert(item, v, f"{where}[{i}]") for i, v in enumerate(value))
    if origin in (dict, Mapping) or tp is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        kt, vt = args if args else (Any, Any)
        return {_convert(kt, k, where): _convert(vt, v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return tp(value)
        except ValueError:
            raise ConfigError(
                f"{where}: expected one of {[m.value for m in tp]}, got {value!r}"
            ) from None
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if isinstance(tp, type) and not isinstance(value, tp):
        raise ConfigError(f"{where}: expected {tp.__name__}, got {value!r}")
    return value


def from_dict(cls: type[T], data: Mapping[str, Any] | None, *, where: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, rejecting unknown keys and wrong types.

    Args:
        cls: A dataclass type.
        data: Mapping of field name to value (nested mappings for nested dataclasses).
        where: Location prefix used in error messages (file name and key path).

    Raises:
        ConfigError: Unknown key, missing required key or a value of the wrong type.
    """
    data = {} if data is None else data
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where or cls.__name__}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted((k for k in data if k not in fields), key=str)
    prefix = f"{where}." if where else ""
    if unknown:
        raise ConfigError(
            f"{where or cls.__name__}: unknown key(s) {unknown}{_origins(data, unknown)}; valid keys are "
            f"{sorted(fields)}"
        )
    kwargs = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], f"{prefix}{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{where or cls.__name__}: missing required key {name!r}")
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{where or cls.__name__}: {exc}") from None


def to_dict(obj: Any) -> Any:
    """Turn a (nested) config dataclass into plain YAML/JSON-able Python values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, Mapping):
        return {str(k): to_dict(v) for k, v in obj.items()}
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalar
        return obj.item()
    return obj


def _one_line(exc: BaseException) -> str:
    """An exception's message on one line (YAML errors point at the text over several lines)."""
    return " ".join(str(exc).split())


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses a key given twice in one mapping (plain YAML keeps the last one silently)."""


def _unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"key {key!r} given twice (lines {seen[key] + 1} and {key_node.start_mark.line + 1})",
                key_node.start_mark)
        seen[key] = key_node.start_mark.line
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


class _Section(dict):
    """A mapping of a config read through ``base:``: ``origin[key]`` names the file (or the command line) that set
    ``key``, so an unknown key is reported with the file it came from."""

    def __init__(self, items: Mapping[str, Any] = (), origin: Mapping[str, str] | None = None) -> None:
        super().__init__(items)
        self.origin: dict[str, str] = dict(origin or {})


class _Replace(_Section):
    """A mapping written ``!replace {...}``: it takes the place of its base's mapping instead of merging into it."""


def _replace_mapping(loader: yaml.SafeLoader, node: yaml.Node) -> _Replace:
    if not isinstance(node, yaml.MappingNode):
        raise yaml.constructor.ConstructorError(
            None, None, f"!replace applies to a mapping, got a {node.id}", node.start_mark)
    return _Replace(_unique_mapping(loader, node, deep=True))


_UniqueKeyLoader.add_constructor("!replace", _replace_mapping)
for _dumper in (yaml.SafeDumper, yaml.Dumper):  # a config read through base: dumps as the plain mapping it is
    _dumper.add_representer(_Section, yaml.representer.SafeRepresenter.represent_dict)
    _dumper.add_representer(_Replace, yaml.representer.SafeRepresenter.represent_dict)

_COMMAND_LINE = "the command line"


def _safe_unique_load(text: str) -> Any:
    """``yaml.safe_load`` with :class:`_UniqueKeyLoader` (safe tags plus ``!replace``, duplicate keys refused)."""
    loader = _UniqueKeyLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def _plain(value: Any) -> Any:
    """``value`` with every mapping (a config read through ``base:``, a ``!replace`` mark) a plain dict."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def _read_yaml(path: Path) -> dict[str, Any]:
    """One YAML file's own top-level mapping (``base:`` not followed), with one-line errors naming the file."""
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        data = _safe_unique_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {_one_line(exc)}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the config file ({_one_line(exc)})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def _sectioned(value: Any, origin: str) -> Any:
    """A freshly read value with each mapping a :class:`_Section` whose keys come from ``origin``."""
    if isinstance(value, Mapping):
        cls = _Replace if isinstance(value, _Replace) else _Section
        return cls({k: _sectioned(v, origin) for k, v in value.items()}, origin=dict.fromkeys(value, origin))
    if isinstance(value, list):
        return [_sectioned(v, origin) for v in value]
    return value


def _settled(value: Any) -> Any:
    """``value`` as it lands in a merged config: ``!replace`` marks done with (they apply to one merge only)."""
    if isinstance(value, _Section):
        return _Section({k: _settled(v) for k, v in value.items()}, origin=value.origin)
    if isinstance(value, list):
        return [_settled(v) for v in value]
    return value


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> _Section:
    """``over`` merged onto ``base`` (neither changed): where both hold a mapping the two merge key by key (unless
    ``over``'s is marked ``!replace``); every other value of ``over`` (a list, a scalar, null) replaces ``base``'s."""
    out = _Section(base, origin=getattr(base, "origin", None))
    over_origin = getattr(over, "origin", {})
    for key, value in over.items():
        old = out.get(key)
        if isinstance(old, Mapping) and isinstance(value, Mapping) and not isinstance(value, _Replace):
            out[key] = _merge(old, value)
        else:
            out[key] = _settled(value)
        out.origin[key] = over_origin.get(key, _COMMAND_LINE)
    return out


def _base_paths(path: Path, raw: Any) -> list[tuple[str, Path]]:
    """The files ``path``'s ``base:`` names, as (as written, path relative to ``path``'s folder) pairs."""
    items = [raw] if isinstance(raw, str) else raw
    if not isinstance(items, list) or not all(isinstance(item, str) and item.strip() for item in items):
        raise ConfigError(f"{path}: base: expected a path or a list of paths (relative to this file), got {raw!r}")
    return [(item, Path(os.path.normpath(path.parent / item))) for item in items]


def _resolve(path: Path, data: dict[str, Any], chain: tuple[Path, ...]) -> _Section:
    """``data`` (read from ``path``) merged onto its ``base:`` files, each resolved first (``chain``: the files that
    led here, for cycles)."""
    chain = (*chain, path)
    merged = _Section()
    if "base" in data:
        data = dict(data)
        for raw, base_path in _base_paths(path, data.pop("base")):
            if base_path.resolve() in {p.resolve() for p in chain}:
                cycle = " -> ".join(str(p) for p in (*chain, base_path))
                raise ConfigError(f"{path}: base {raw!r} makes a cycle: {cycle}")
            try:
                base_data = _read_yaml(base_path)
            except ConfigError as exc:
                raise ConfigError(f"{path}: base {raw!r}: {exc}") from None
            merged = _merge(merged, _resolve(base_path, base_data, chain))
    return _merge(merged, _sectioned(data, str(path)))


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a config mapping from ``path``, its ``base:`` files merged in.

    ``base:`` (top level only) is a path relative to ``path``'s folder or a list of them. Each base is read the same
    way (it may have bases of its own), the bases are merged in list order, then ``path``'s own keys on top:
    mappings merge key by key, every other value (lists, scalars, null) replaces, and a mapping written
    ``!replace {...}`` replaces its base's mapping whole. The result has no ``base`` key. Errors are one line naming
    the file: a missing, unreadable or malformed file or base (with the file that names it), a key given twice in
    one mapping (not a silent override), a ``base`` that is not a string or a list of strings, a cycle of bases.
    """
    path = Path(path)
    data = _read_yaml(path)
    if "base" not in data:
        return _plain(data)
    return _resolve(path, data, ())


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Apply ``a.b.c=value`` overrides (value parsed as YAML) to a nested dict, returning a new dict."""
    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r}: expected key=value (e.g. trainer.max_epochs=3)")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw) if raw != "" else ""
        except yaml.YAMLError as exc:
            raise ConfigError(f"override {item!r}: value is not valid YAML: {_one_line(exc)}") from None
        node = data
        parts = key.strip().split(".")
        for part in parts[:-1]:
            child = node.get(part)
            if child is None:
                child = node[part] = _Section() if isinstance(node, _Section) else {}
                _set_origin(node, part)
            if not isinstance(child, dict):
                raise ConfigError(f"override {item!r}: {part!r} is not a section")
            node = child
        node[parts[-1]] = value
        _set_origin(node, parts[-1])
    return data


def _set_origin(node: dict[str, Any], key: str) -> None:
    if isinstance(node, _Section):
        node.origin[key] = _COMMAND_LINE


def _origins(data: Mapping[str, Any], keys: Sequence[str]) -> str:
    """`` (from FILE)`` for keys of a config read through ``base:`` (empty where the origin is not known)."""
    origin = getattr(data, "origin", {})
    files = [origin.get(k) for k in keys]
    if not files or None in files:
        return ""
    if len(set(files)) == 1:
        return f" (from {files[0]})"
    return " (" + ", ".join(f"{k!r} from {f}" for k, f in zip(keys, files)) + ")"


def load_config(cls: type[T], path: str | Path | None = None, overrides: Sequence[str] = ()) -> T:
    """Load ``cls`` from a YAML file plus ``key=value`` overrides; errors name the file and key."""
    data = load_yaml(path) if path is not None else {}
    data = apply_overrides(data, overrides)
    where = str(path) if path is not None else cls.__name__
    try:
        return from_dict(cls, data, where="")
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def config_hash(cfg: Any) -> str:
    """SHA-256 of the canonical JSON form of a config (sorted keys), as hex."""
    blob = json.dumps(to_dict(cfg), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def without_fields(value: Any, fields: Mapping[str, Any]) -> Any:
    """A config's dict form without the entries of ``fields`` at their given value, in every mapping it nests
    (lists included): the form a config hashed to before those fields existed (a field at another value stays)."""
    if isinstance(value, dict):
        return {k: without_fields(v, fields) for k, v in value.items() if not (k in fields and v == fields[k])}
    if isinstance(value, list):
        return [without_fields(v, fields) for v in value]
    return value


def save_config(cfg: Any, path: str | Path) -> None:
    """Write a config as YAML (atomically: temporary file then rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    tmp.replace(path)


def require_fields(cfg: Any, checks: Sequence[tuple[str, bool, str]]) -> None:
    """Raise one ValueError naming every field of ``cfg`` whose check failed (call from ``__post_init__``).

    Args:
        cfg: The config dataclass (its failing fields' values are quoted).
        checks: ``(field name, passed, what was expected)`` per field.
    """
    bad = [f"{name}: expected {want}, got {getattr(cfg, name)!r}" for name, ok, want in checks if not ok]
    if bad:
        raise ValueError("; ".join(bad))


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m dataset_gen.config",
        description="Print a config file as the entry points read it: its base: files merged in, overrides applied.")
    p.add_argument("config", help="YAML config, e.g. configs/train/gqcnn_tiny.yaml")
    p.add_argument("overrides", nargs="*", help="dotted key=value overrides, as train.py / eval.py take them")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Print the merged config as YAML on stdout; 0, or 2 with one line on stderr for a bad config."""
    args = make_parser().parse_args(None if argv is None else list(argv))
    try:
        data = apply_overrides(load_yaml(args.config), args.overrides)
    except ConfigError as exc:
        print(f"dataset_gen.config: error: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(yaml.safe_dump(_plain(data), sort_keys=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
