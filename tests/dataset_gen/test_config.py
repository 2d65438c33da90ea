from dataclasses import dataclass, field

import pytest

from dataset_gen.config import (
    ConfigError,
    apply_overrides,
    config_hash,
    from_dict,
    load_config,
    load_yaml,
    to_dict,
    without_fields,
)
from dataset_gen.gripper import GripperSpec


@dataclass(frozen=True)
class Inner:
    lr: float = 1e-3
    steps: int = 10


@dataclass(frozen=True)
class Outer:
    name: str = "x"
    inner: Inner = field(default_factory=Inner)
    sizes: tuple[float, float] = (1.0, 2.0)
    gripper: GripperSpec = field(default_factory=GripperSpec)


def test_unknown_key_lists_valid_keys():
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['lrr'\].*valid keys are \['lr', 'steps'\]"):
        from_dict(Outer, {"inner": {"lrr": 1}})


def test_types_are_checked_and_converted():
    cfg = from_dict(Outer, {"inner": {"lr": 1, "steps": 3}, "sizes": [3, 4]})
    assert cfg.inner.lr == 1.0 and isinstance(cfg.inner.lr, float)
    assert cfg.sizes == (3.0, 4.0)
    with pytest.raises(ConfigError, match="inner.steps: expected an integer"):
        from_dict(Outer, {"inner": {"steps": 1.5}})
    with pytest.raises(ConfigError, match="sizes: expected a list of 2 items"):
        from_dict(Outer, {"sizes": [1, 2, 3]})


def test_overrides_and_round_trip(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("name: a\ninner:\n  lr: 0.5\n")
    cfg = load_config(Outer, path, ["inner.steps=7", "gripper=narrow"])
    assert cfg.inner == Inner(lr=0.5, steps=7)
    assert cfg.gripper.max_opening == 0.05
    again = from_dict(Outer, to_dict(cfg))
    assert again == cfg and config_hash(again) == config_hash(cfg)
    with pytest.raises(ConfigError, match=str(path)):
        load_config(Outer, path, ["inner.bogus=1"])
    with pytest.raises(ConfigError, match="expected key=value"):
        apply_overrides({}, ["novalue"])


def test_gripper_preset_with_overrides():
    cfg = from_dict(Outer, {"gripper": {"preset": "narrow", "max_force": 5}})
    assert cfg.gripper.max_force == 5.0 and cfg.gripper.max_opening == 0.05
    with pytest.raises(ConfigError, match="unknown gripper preset"):
        from_dict(Outer, {"gripper": "nope"})


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(Outer, tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(Outer, bad)


def test_a_key_given_twice_is_an_error_not_a_silent_override(tmp_path):
    twice = tmp_path / "twice.yaml"
    twice.write_text("model:\n  head: [256, 128]\n  arch: grasp_frame\n  head: [128]\n")
    with pytest.raises(ConfigError, match=r"twice.yaml: not valid YAML: key 'head' given twice \(lines 2 and 4\)"):
        load_yaml(twice)
    nested = tmp_path / "nested.yaml"  # the same key in different mappings is fine
    nested.write_text("a: {head: 1}\nb: {head: 2}\nc: [{head: 3}, {head: 4}]\n")
    assert load_yaml(nested) == {"a": {"head": 1}, "b": {"head": 2}, "c": [{"head": 3}, {"head": 4}]}


def test_without_fields_drops_only_the_given_values_at_any_depth():
    cfg = {"a": 1, "skew": 0.0, "cams": [{"skew": 0.0, "fx": 500.0}, {"skew": 0.1}], "sub": {"skew": 0.0, "b": [1]}}
    assert without_fields(cfg, {"skew": 0.0}) == {"a": 1, "cams": [{"fx": 500.0}, {"skew": 0.1}], "sub": {"b": [1]}}
    assert without_fields(cfg, {}) == cfg and "skew" in cfg  # the input is not changed
