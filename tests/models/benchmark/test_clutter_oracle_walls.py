"""The grasp-database oracle in a container: grasps whose swept gripper meets a wall are never chosen, the open
table's choice is unchanged, and the benchmark hands the scene's walls to the oracle."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from dataset_gen.config import ConfigError
from dataset_gen.objects import ObjectSetConfig, ObjectSourceConfig
from dataset_gen.sample.antipodal import SamplerConfig
from dataset_gen.sim.container import StaticBox, container_walls, swept_gripper_hits
from dataset_gen.sim.scene import ClutterScene, SceneConfig, SceneObject
from dataset_gen.sim.world import PhysicsWorld
from models.benchmark.clutter import Config, run_round
from models.benchmark.clutter_oracle import GraspDatabaseOracle, OracleConfig, gravity_key
from models.benchmark.clutter_policy import SceneInfo

SMALL = OracleConfig(sampler=SamplerConfig(num_grasps=48, approaches_per_pair=8, max_attempts=3000),
                     approach_shifts=(0.0, 0.01))
BIN = SceneConfig().walls("bin")  # inner 0.36 x 0.27 m, 0.12 m high, centred on the origin
OBJECTS = ObjectSetConfig(sources=(ObjectSourceConfig(kind="primitive", shape="box", size=(0.03, 0.05, 0.1)),))
PREGRASP = 0.05  # PhysicsConfig().pregrasp_offset: the trial's approach, swept by the oracle's wall test


def _upright(x=0.0):
    T = np.eye(4)
    T[0, 3], T[2, 3] = x, 0.05  # the 3 x 5 x 10 cm box standing on the bin's floor
    return T


def _every(oracle, info):
    """Every grasp the oracle returns in one round, in order."""
    oracle.tried = set()
    out = []
    while (g := oracle(None, None, None, info)) is not None:
        out.append(g)
        assert len(out) < 10_000
    return out


def _hits(grasps, gripper, walls=BIN):
    return [bool(swept_gripper_hits(g.T_world_grasp[None], gripper, walls, PREGRASP)[0]) for g in grasps]


def _top_down(center):
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = [1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0], center
    return T


def test_a_grasp_through_a_wall_loses_to_a_weaker_one_that_clears_it(box_object, gripper):
    """Scripted: object 0's only grasp holds 5x the loads, its +x finger over the bin's +x wall (x 0.18-0.19 m,
    12 cm high); object 1's holds 2x in the middle. Open table: 1 + 0.5, then 1 + 0.2; in the bin only object 1's."""
    oracle = GraspDatabaseOracle(SMALL, gripper, seed=0)
    entry = type(oracle.grasps(box_object))
    key = gravity_key(np.eye(4), oracle.sites)
    for name, x, s in (("at_wall", 0.185 - 0.046, 5.0), ("middle", 0.0, 2.0)):
        oracle.cache[name] = entry(_top_down([x, 0.0, 0.08])[None], np.array([0.03]), np.full(1, np.nan),
                                   np.zeros((0, 3)))
        oracle.labels[(name, key)] = np.array([s])
    objects = ((0, SimpleNamespace(id="at_wall"), np.eye(4)), (1, SimpleNamespace(id="middle"), np.eye(4)))
    table = [(g.target_uid, round(g.quality, 6)) for g in _every(oracle, SceneInfo(0, 0, np.eye(4), objects, None))]
    in_bin = _every(oracle, SceneInfo(0, 0, np.eye(4), objects, None, walls=BIN))
    assert table == [(0, 1.5), (1, 1.2)]
    assert [(g.target_uid, round(g.quality, 6)) for g in in_bin] == [(1, 1.2)]
    assert _hits(in_bin, gripper) == [False]
    assert "1 others go through a container wall" in oracle.last_error


def test_a_real_box_in_the_bin_gets_the_open_tables_order_without_its_wall_hits(box_object, gripper):
    """The box upright in the middle of the bin: its best grasps by label approach from the side, and the bin is
    27 cm across y while the hand reaches 13 cm behind the grasp, so they meet the y walls; the oracle skips them and
    keeps the open table's order for the rest."""
    oracle = GraspDatabaseOracle(SMALL, gripper, seed=0)
    objects = ((0, box_object, _upright()),)
    table = _every(oracle, SceneInfo(0, 0, np.eye(4), objects, None))
    in_bin = _every(oracle, SceneInfo(0, 0, np.eye(4), objects, None, walls=BIN))
    hit = _hits(table, gripper)
    assert hit[0] and not all(hit)  # the open table's first choice goes through a wall
    assert not any(_hits(in_bin, gripper))
    assert in_bin[0].quality < table[0].quality
    keep = [g for g, h in zip(table, hit) if not h]
    assert [g.T_world_grasp.tobytes() for g in in_bin] == [g.T_world_grasp.tobytes() for g in keep]
    assert [g.quality for g in in_bin] == [g.quality for g in keep]


def test_without_walls_the_choice_is_the_open_tables_bit_for_bit(box_object, gripper):
    """No walls, a caller without the field, and walls too far away to touch a grasp: the same grasps, same bytes."""
    far = container_walls((2.0, 2.0), 0.12, 0.01)
    runs = []
    for info in (SimpleNamespace(objects=((0, box_object, _upright()),)),
                 SceneInfo(0, 0, np.eye(4), ((0, box_object, _upright()),), None),
                 SceneInfo(0, 0, np.eye(4), ((0, box_object, _upright()),), None, walls=far)):
        picks = _every(GraspDatabaseOracle(SMALL, gripper, seed=0), info)
        runs.append([(g.target_uid, g.quality, g.width, g.T_world_grasp.tobytes()) for g in picks])
    assert len(runs[0]) >= 10 and runs[0] == runs[1] == runs[2]


def _at(x, y, z):
    T = np.eye(4)
    T[:3, 3] = x, y, z
    return T


def test_the_wall_margin_widens_the_test(box_object, gripper):
    """Scripted: one top-down grasp whose +x finger and palm (outer faces at x = 0.046 + 0.006 m) stand 2 mm from a
    wall's face: chosen with no margin, never with 3 mm."""
    wall = StaticBox(_at(0.064, 0.0, 0.05), np.array([0.01, 0.1, 0.05]))  # inner face at x = 0.054
    picks = {}
    for margin in (0.0, 0.003):
        oracle = GraspDatabaseOracle(replace(SMALL, wall_margin=margin), gripper, seed=0)
        entry = type(oracle.grasps(box_object))
        oracle.cache["near"] = entry(_top_down([0.0, 0.0, 0.05])[None], np.array([0.03]), np.full(1, np.nan),
                                     np.zeros((0, 3)))
        oracle.labels[("near", gravity_key(np.eye(4), oracle.sites))] = np.array([2.0])
        objects = ((0, SimpleNamespace(id="near"), np.eye(4)),)
        picks[margin] = len(_every(oracle, SceneInfo(0, 0, np.eye(4), objects, None, walls=(wall,))))
    assert picks == {0.0: 1, 0.003: 0}
    with pytest.raises(ConfigError, match="wall_margin"):
        OracleConfig(wall_margin=-0.001)


class _Recording:
    """The oracle, recording the walls each call was handed and the grasps it returned."""

    def __init__(self, oracle, hide_walls=False):
        self.oracle, self.hide, self.walls, self.grasps = oracle, hide_walls, [], []
        self.start_round = lambda info: oracle.start_round(info)

    def __call__(self, depth, K, mask, info):
        self.walls.append(info.walls)
        g = self.oracle(depth, K, mask, replace(info, walls=()) if self.hide else info)
        self.grasps.append(g)
        return g

    @property
    def last_error(self):
        return self.oracle.last_error


@pytest.mark.parametrize("kind", ["bin", "pile"])
def test_the_benchmark_hands_the_scenes_walls_to_the_oracle(box_object, gripper, kind):
    """A real bin round (one box upright in the middle, one trial each): the oracle sees scene.walls() at every step
    and its grasp clears them in the pybullet trial; the same oracle kept blind to them picks its open-table first
    choice, which the trial stops on the wall. On an open table it is handed no walls."""
    cfg = Config(scene=kind, objects=OBJECTS, rounds=1, objects_per_round=1, max_consecutive_failures=1,
                 max_steps=1)
    physics = replace(cfg.trial_physics, reset="rebuild")
    reasons = {}
    with ClutterScene(physics, cfg.gripper, cfg.layout) as scene, PhysicsWorld(physics, cfg.gripper) as world:
        scene.generate(kind, [], np.random.default_rng(0))  # the container (if any), no objects
        initial = [SceneObject(0, box_object, _upright())]
        scene.load(initial)
        walls = scene.walls()
        assert len(walls) == (4 if kind == "bin" else 0)
        for blind in ((False, True) if kind == "bin" else (False,)):
            policy = _Recording(GraspDatabaseOracle(SMALL, gripper, seed=0, physics=physics), hide_walls=blind)
            row = run_round(cfg, 0, "oracle", policy, scene, world, initial)
            assert policy.walls == [walls] and all(a is b for a, b in zip(policy.walls[0], walls))
            assert row.attempts == 1 and policy.grasps[0] is not None
            reasons[blind] = row.reasons[0]
            if kind == "bin":
                assert _hits(policy.grasps, gripper) == [blind]
    if kind == "bin":
        assert reasons[True] == "APPROACH_COLLISION" and reasons[False] != "APPROACH_COLLISION"
