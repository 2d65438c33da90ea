"""Physics determinism: a trial's result does not depend on what ran before it in the world (issue 15).

Different schedules of the same grasps on concave multi-piece objects (another object order, a world that
already ran other objects, scene rebuilds inside an object, rebuild-every-trial) give bit-identical labels.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from dataset_gen.gripper import GripperSpec
from dataset_gen.objects import ObjectSetConfig, ObjectSourceConfig, enumerate_objects, load_object
from dataset_gen.sample.antipodal import SamplerConfig, sample_antipodal_grasps
from dataset_gen.sim.decompose import DecompositionConfig, convex_pieces
from dataset_gen.sim.physics import PHYSICS_LABEL_KEYS, PhysicsConfig, PhysicsWorld, physics_labels

GRASPS = 30  # per object: about 3% of trials told a fresh shape from a cached one before the fix


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """Two concave objects (several convex pieces each), their grasps and a floating protocol."""
    cfg = ObjectSetConfig(sources=(ObjectSourceConfig(kind="random_urdfs", ids=(0, 2)),))
    gripper = GripperSpec()
    objects = [load_object(spec, cfg, gripper) for spec in enumerate_objects(cfg)]
    dcfg = DecompositionConfig(cache_dir=str(tmp_path_factory.mktemp("vhacd")), resolution=20_000)
    phys = PhysicsConfig(mode="floating", num_trials=1, decomposition=dcfg)
    batches = []
    for k, obj in enumerate(objects):
        assert len(convex_pieces(obj.mesh, dcfg, name=obj.id).pieces) >= 2  # concave: a multi-piece compound
        g = sample_antipodal_grasps(obj, gripper, SamplerConfig(num_grasps=60), np.random.default_rng(k))
        sel = np.flatnonzero(g.valid)[:GRASPS]
        assert len(sel) == GRASPS
        batches.append((g.T_obj_grasp[sel], g.width[sel]))
    return objects, batches, gripper, phys


def _label(world, obj, batch, gripper, cfg, seed):
    return physics_labels(obj, batch[0], batch[1], gripper, cfg, np.random.default_rng(seed), world=world)


def _assert_same(a, b, what):
    for key in PHYSICS_LABEL_KEYS:
        np.testing.assert_array_equal(a[key], b[key], err_msg=f"{what}: {key}")  # bit for bit, NaN-aware


def test_results_do_not_depend_on_the_schedule(setup):
    objects, batches, gripper, cfg = setup
    # Reference: every object alone in a fresh world.
    ref = []
    for k, obj in enumerate(objects):
        with PhysicsWorld(cfg, gripper) as world:
            ref.append(_label(world, obj, batches[k], gripper, cfg, seed=k))
    assert np.isfinite(ref[0]["physics/success"]).any()
    # The objects in the other order in one world: the second object runs in a world that ran the first.
    with PhysicsWorld(cfg, gripper) as world:
        for k in (1, 0):
            _assert_same(_label(world, objects[k], batches[k], gripper, cfg, seed=k), ref[k], f"order 1,0: obj {k}")
    # A world that already ran the same object (its collision shape cached) and then another one.
    with PhysicsWorld(cfg, gripper) as world:
        for k in (0, 0, 1):
            _assert_same(_label(world, objects[k], batches[k], gripper, cfg, seed=k), ref[k], f"repeat: obj {k}")
    # Scene rebuilds inside an object (every 3 trials) and a rebuild before every trial.
    for changes in ({"rebuild_every": 3}, {"reset": "rebuild"}):
        other = dataclasses.replace(cfg, **changes)
        with PhysicsWorld(other, gripper) as world:
            for k in (1, 0):
                got = _label(world, objects[k], batches[k], gripper, other, seed=k)
                _assert_same(got, ref[k], f"{changes}: obj {k}")


def test_connecting_prints_nothing(capfd):
    capfd.readouterr()
    with PhysicsWorld(PhysicsConfig()) as world:
        assert world.client is not None
    out, err = capfd.readouterr()
    assert "argv[0]" not in out + err and out == "" and err == ""


def test_importing_and_connecting_print_nothing():
    code = ("from dataset_gen.sim.physics import PhysicsWorld\n"
            "PhysicsWorld().close()\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert run.stdout == "" and "pybullet build time" not in run.stderr and "argv[0]" not in run.stderr


def test_a_full_shape_cache_rebuilds_the_scene_instead_of_evicting(setup, capfd):
    """pybullet cannot free a shape a body used: a full cache rebuilds (silently, same results), never evicts."""
    objects, batches, gripper, cfg = setup
    with PhysicsWorld(cfg, gripper) as world:
        ref = [_label(world, obj, batches[k], gripper, cfg, seed=k) for k, obj in enumerate(objects)]
    small = dataclasses.replace(cfg, max_cached_shapes=1)
    capfd.readouterr()
    with PhysicsWorld(small, gripper) as world:
        for k in (1, 0, 1):
            _assert_same(_label(world, objects[k], batches[k], gripper, small, seed=k), ref[k], f"cache of 1: obj {k}")
            assert len(world._shapes) == 1
    out, err = capfd.readouterr()
    assert out == "" and err == "", (out + err)[:300]  # no "Don't remove collision shape: it is used"


def _table_clear(obj, T_obj_grasp, gripper, clearance=0.003):
    """Grasps whose open gripper boxes stay ``clearance`` above the table in the object's most probable pose."""
    T = obj.stable_poses[0] @ T_obj_grasp
    ext, cen = gripper.collision_boxes()
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    corners = (cen[:, None, :] + signs[None] * ext[:, None, :] / 2.0).reshape(-1, 3)
    lowest = float((obj.mesh.vertices @ obj.stable_poses[0][2, :3]).min() + obj.stable_poses[0][2, 3])
    z = np.einsum("nj,kj->nk", T[:, 2, :3], corners) + T[:, 2, 3:4]
    return (z.min(axis=1) >= lowest + clearance) & (T[:, 2, 2] < -0.5)


def test_table_mode_results_do_not_depend_on_the_schedule(setup):
    """The benchmarks' protocol (table, settling, perturbed trials): fresh worlds, another order and rebuilds agree."""
    objects, _, gripper, floating = setup
    cfg = dataclasses.replace(floating, mode="table", num_trials=2)
    batches = []
    for k, obj in enumerate(objects):
        g = sample_antipodal_grasps(obj, gripper, SamplerConfig(num_grasps=500), np.random.default_rng(10 + k))
        sel = np.flatnonzero(g.valid & _table_clear(obj, g.T_obj_grasp, gripper))[:10]
        assert len(sel) == 10
        batches.append((g.T_obj_grasp[sel], g.width[sel]))
    ref = []
    for k, obj in enumerate(objects):
        with PhysicsWorld(cfg, gripper) as world:
            ref.append(_label(world, obj, batches[k], gripper, cfg, seed=k))
    reached = np.concatenate([r["physics/approach_collision"] == 0 for r in ref])
    assert reached.mean() > 0.5  # most trials close, lift and shake: the dynamics are what is compared
    for changes in ({}, {"rebuild_every": 5}):
        other = dataclasses.replace(cfg, **changes)
        with PhysicsWorld(other, gripper) as world:
            for k in (1, 0):
                _assert_same(_label(world, objects[k], batches[k], gripper, other, seed=k), ref[k], f"{changes}: {k}")
