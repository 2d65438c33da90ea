"""Shared fixtures: seeded generators, small real objects (cached per session)."""

from __future__ import annotations

import numpy as np
import pytest

from dataset_gen.gripper import GripperSpec
from dataset_gen.objects import ObjectSetConfig, ObjectSourceConfig, ObjectSpec, load_object


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


@pytest.fixture(scope="session")
def gripper() -> GripperSpec:
    return GripperSpec()


@pytest.fixture(scope="session")
def box_object():
    """A 3 x 5 x 10 cm box primitive (mesh frame centred on the box)."""
    cfg = ObjectSetConfig(sources=(ObjectSourceConfig(kind="primitive", shape="box", size=(0.03, 0.05, 0.1)),))
    return load_object(ObjectSpec(id="primitive/box", shape="box", size=(0.03, 0.05, 0.1)), cfg)


@pytest.fixture(scope="session")
def urdf_object(gripper):
    """pybullet_data random_urdfs/000 (~470 faces)."""
    from dataset_gen.objects import enumerate_objects

    cfg = ObjectSetConfig(sources=(ObjectSourceConfig(kind="random_urdfs", ids=(0,)),))
    return load_object(enumerate_objects(cfg)[0], cfg, gripper)
