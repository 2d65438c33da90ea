"""Clutter scenes: piles and packed scenes settle inside the workspace without interpenetration, deterministically;
grasps in clutter: the approach touching a neighbour fails, the neighbours' final poses come back."""

from __future__ import annotations

import numpy as np
import pytest

from dataset_gen.gripper import GripperSpec
from dataset_gen.objects import ObjectSetConfig, ObjectSourceConfig, enumerate_objects, load_object
from dataset_gen.observe.noise import NOISE_PRESETS, NoiseConfig
from dataset_gen.observe.render import OBJECT_ID_START
from dataset_gen.observe.viewpoints import CameraConfig
from dataset_gen.sim.config import FailureReason, PhysicsConfig, PhysicsError
from dataset_gen.sim.scene import ClutterScene, SceneConfig, SceneObject, random_rotation
from dataset_gen.sim.world import PhysicsWorld

PHYSICS = PhysicsConfig(mode="table")


@pytest.fixture(scope="module")
def objects():
    """Three small objects: two primitives and random_urdfs/001."""
    cfg = ObjectSetConfig(sources=(ObjectSourceConfig(kind="primitive", shape="box", size=(0.03, 0.05, 0.07)),
                                   ObjectSourceConfig(kind="primitive", shape="cylinder", size=(0.02, 0.06)),
                                   ObjectSourceConfig(kind="random_urdfs", ids=(1,))))
    return [load_object(s, cfg, GripperSpec()) for s in enumerate_objects(cfg)]


def _inside(scene: ClutterScene) -> bool:
    half = scene.cfg.workspace_size / 2
    return all(abs(o.T_world_obj[0, 3]) <= half and abs(o.T_world_obj[1, 3]) <= half and o.T_world_obj[2, 3] > -0.01
               for o in scene.objects())


@pytest.mark.parametrize("kind", ["pile", "packed"])
def test_scene_settles_inside_without_interpenetration(kind, objects):
    with ClutterScene(PHYSICS, GripperSpec()) as scene:
        uids = scene.generate(kind, objects, np.random.default_rng(3))
        assert len(uids) >= 2
        assert _inside(scene)
        assert scene.at_rest()
        assert scene.min_distance() > -0.002  # pybullet contact distances: no interpenetration beyond 2 mm
        first = [o.T_world_obj for o in scene.objects()]
        # deterministic: the same generator gives the same scene
        scene.generate(kind, objects, np.random.default_rng(3))
        again = [o.T_world_obj for o in scene.objects()]
    assert len(first) == len(again)
    for a, b in zip(first, again):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_packed_objects_rest_in_a_stable_pose(objects):
    with ClutterScene(PHYSICS, GripperSpec()) as scene:
        scene.generate("packed", objects, np.random.default_rng(5))
        for o in scene.objects():
            up = o.T_world_obj[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # the world up axis in the object frame
            ups = [P[:3, :3].T @ np.array([0.0, 0.0, 1.0]) for P in o.obj.stable_poses]
            assert max(float(up @ u) for u in ups) > np.cos(0.15), o.obj.id


def test_objects_leaving_the_workspace_are_removed(objects):
    with ClutterScene(PHYSICS, GripperSpec()) as scene:
        scene.generate("packed", objects[:2], np.random.default_rng(0))
        uid = scene.uids[0]
        T = scene.objects()[0].T_world_obj.copy()
        T[0, 3] += 0.5
        scene.set_poses({uid: T})
        assert scene.remove_outside() == [uid]
        assert uid not in scene.uids


def test_render_segments_every_object(objects):
    with ClutterScene(PHYSICS, GripperSpec()) as scene:
        uids = scene.generate("packed", objects, np.random.default_rng(1))
        view = scene.render(CameraConfig(), NoiseConfig(), np.random.default_rng(0))
    ids = set(np.unique(view.segmentation).tolist())
    assert {OBJECT_ID_START + u for u in uids} <= ids
    assert view.mask.any() and (view.depth[view.mask] > 0).all()
    assert view.depth.shape == (480, 640)


def test_render_keeps_the_noise_free_depth_beside_the_noisy_one(objects):
    """``SceneView.clean_depth`` (the clouds of ``cloud.clean_depth``) is the render before the noise: the same
    camera draw gives it with the noise off."""
    with ClutterScene(PHYSICS, GripperSpec()) as scene:
        scene.generate("pile", objects, np.random.default_rng(1))
        noisy = scene.render(CameraConfig(), NOISE_PRESETS["structured_light"], np.random.default_rng(0))
        clean = scene.render(CameraConfig(), NoiseConfig(), np.random.default_rng(0))
    assert np.array_equal(noisy.T_world_cam, clean.T_world_cam)
    assert np.array_equal(noisy.clean_depth, clean.depth) and np.array_equal(clean.clean_depth, clean.depth)
    assert np.mean(np.abs(noisy.depth - clean.depth)[clean.mask] > 5e-4) > 0.2  # the noise is there


def test_load_replays_a_saved_scene(objects):
    with ClutterScene(PHYSICS, GripperSpec()) as scene:
        scene.generate("pile", objects, np.random.default_rng(2))
        saved = scene.objects()
        scene.remove(saved[0].uid)
        scene.load(saved)
        for a, b in zip(saved, scene.objects()):
            assert a.uid == b.uid
            np.testing.assert_allclose(a.T_world_obj, b.T_world_obj, atol=1e-9)


def test_random_rotation_is_a_rotation():
    R = random_rotation(np.random.default_rng(0))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_bad_config_is_rejected():
    with pytest.raises(PhysicsError, match="packed_attempts"):
        SceneConfig(packed_attempts=0)
    with pytest.raises(PhysicsError, match="scene kind"):
        with ClutterScene(PHYSICS) as scene:
            scene.generate("heap", [], np.random.default_rng(0))


def _top_down(center) -> np.ndarray:
    """Gripper pose (world) approaching straight down, closing along world x."""
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = [1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]
    T[:3, 3] = center
    return T


def test_a_finger_hitting_a_neighbour_fails_the_grasp(box_object):
    """A box grasped top-down across its 3 cm side succeeds alone and fails with a box where a finger descends."""
    box = box_object  # 3 x 5 x 10 cm; upright: the 10 cm axis vertical
    T_up = np.eye(4)
    T_up[2, 3] = 0.05
    T_world_grasp = _top_down([0.0, 0.0, 0.08])
    T_obj_grasp = np.linalg.inv(T_up) @ T_world_grasp
    gripper = GripperSpec()
    finger_x = gripper.max_opening / 2 + gripper.finger_thickness / 2
    T_neigh = T_up.copy()
    T_neigh[0, 3] = finger_x + 0.016  # its near face (1.5 cm from its centre) right under the finger
    with PhysicsWorld(PHYSICS, gripper) as world:
        alone = world.run_trial(box, T_obj_grasp, 0.03, T_table_obj=T_up, neighbours=[])
        crowded = world.run_trial(box, T_obj_grasp, 0.03, T_table_obj=T_up, neighbours=[(box, T_neigh)])
        poses = world.last_poses
        far = T_up.copy()
        far[0, 3] = 0.25
        clear = world.run_trial(box, T_obj_grasp, 0.03, T_table_obj=T_up, neighbours=[(box, far)])
    assert alone.success, alone.reason
    assert crowded.reason == FailureReason.APPROACH_COLLISION
    assert len(poses) == 2
    np.testing.assert_allclose(poses[1][:3, 3], T_neigh[:3, 3], atol=2e-3)  # the neighbour came back, unmoved
    assert clear.success, clear.reason


def test_scene_objects_round_trip_through_the_trial_world(objects):
    """A settled scene copied into the trial world stays put through a grasp that misses everything."""
    with ClutterScene(PHYSICS, GripperSpec()) as scene, PhysicsWorld(PHYSICS, GripperSpec()) as world:
        scene.generate("pile", objects, np.random.default_rng(4))
        present = scene.objects()
        target, others = present[0], present[1:]
        T_miss = _top_down(target.T_world_obj[:3, 3] + [0.0, 0.0, 0.4])  # far above: closes on nothing
        res = world.run_trial(target.obj, np.linalg.inv(target.T_world_obj) @ T_miss, None,
                              T_table_obj=target.T_world_obj, neighbours=[(o.obj, o.T_world_obj) for o in others])
        assert res.reason == FailureReason.NO_CONTACT
        for o, T in zip(present, world.last_poses):
            assert np.linalg.norm(T[:3, 3] - o.T_world_obj[:3, 3]) < 0.003
        assert isinstance(present[0], SceneObject)
