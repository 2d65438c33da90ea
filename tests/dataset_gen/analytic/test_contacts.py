"""Jaw contacts by ray casting, and gripper collision along the approach (known answers on a box)."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from dataset_gen.analytic.collision import CollisionChecker, CollisionConfig, in_collision, surface_points
from dataset_gen.analytic.contacts import (
    ContactConfig,
    ContactFailure,
    RayCaster,
    find_contacts,
    grasps_with_contacts,
    ray_caster,
)
from dataset_gen.grasps import grasp_pose
from dataset_gen.gripper import GripperSpec

GRIPPER = GripperSpec()  # 8 cm opening, 12 mm thick fingers, palm face 4 cm behind the grasp centre
BOX = trimesh.creation.box(extents=(0.03, 0.05, 0.1))


@pytest.mark.parametrize("backend", ["numpy", "rtree"])
def test_centred_grasp_across_narrow_side(backend):
    T = grasp_pose([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    res = find_contacts(BOX, T, GRIPPER, ContactConfig(ray_backend=backend))
    assert res.valid.tolist() == [True] and res.reason.tolist() == [ContactFailure.OK]
    assert np.allclose(res.points[0], [[-0.015, 0, 0], [0.015, 0, 0]], atol=1e-12)
    assert np.allclose(res.normals[0], [[-1, 0, 0], [1, 0, 0]], atol=1e-12)  # outward
    assert res.width[0] == pytest.approx(0.03, abs=1e-12)


def test_widths_follow_the_closing_axis_and_flip():
    T = np.stack([grasp_pose([0, 0, 0.01], [0, 1, 0], [0, 0, 1]),  # across the 5 cm side
                  grasp_pose([0, 0, 0], [-1, 0, 0], [0, 1, 0])])  # flipped x: -x jaw on the +x face
    res = find_contacts(BOX, T, GRIPPER)
    assert np.allclose(res.width, [0.05, 0.03])
    assert np.allclose(res.points[1, 0], [0.015, 0, 0]) and np.allclose(res.normals[1, 0], [1, 0, 0])


def test_grasp_beside_the_box_is_invalid_not_an_error():
    T = grasp_pose([0.0, 0.2, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    res = find_contacts(BOX, T, GRIPPER)
    assert not res.valid[0] and res.reason[0] == ContactFailure.MISSED
    assert np.isnan(res.points).all() and np.isnan(res.normals).all() and np.isnan(res.width).all()


def test_grasp_wider_than_max_opening_is_invalid():
    T = np.stack([grasp_pose([0, 0, 0], [0, 0, 1], [1, 0, 0]),  # 10 cm side, 8 cm jaws: both start inside
                  grasp_pose([0, 0, 0.03], [0, 0, 1], [1, 0, 0])])  # one jaw inside, one outside
    res = find_contacts(BOX, T, GRIPPER)
    assert not res.valid.any() and np.isnan(res.width).all()
    assert res.reason.tolist() == [ContactFailure.JAW_INSIDE, ContactFailure.JAW_INSIDE]
    narrow = find_contacts(BOX, grasp_pose([0, 0, 0], [1, 0, 0], [0, 0, 1]), GripperSpec(min_opening=0.04))
    assert narrow.reason.tolist() == [ContactFailure.TOO_NARROW]


def test_pad_rays_find_an_edge_the_centre_line_misses():
    # centre line 5 mm beside the +y face; the 2 cm pad still overlaps the box
    T = grasp_pose([0.0, 0.03, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    assert not find_contacts(BOX, T, GRIPPER).valid[0]
    res = find_contacts(BOX, T, GRIPPER, ContactConfig(pad_grid=3))
    assert res.valid[0] and res.width[0] == pytest.approx(0.03)
    assert np.allclose(np.abs(res.points[0, :, 0]), 0.015) and np.all(res.points[0, :, 1] <= 0.025 + 1e-12)


def test_backends_agree_and_contacts_follow_a_rigid_motion(urdf_object):
    rng = np.random.default_rng(0)
    n = 200
    centers = urdf_object.center_mass + rng.normal(scale=0.01, size=(n, 3))
    T = np.stack([grasp_pose(c, a, z) for c, a, z in zip(centers, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)))])
    mesh = urdf_object.mesh
    a = find_contacts(mesh, T, GRIPPER, caster=RayCaster(mesh, "numpy"))
    b = find_contacts(mesh, T, GRIPPER, caster=RayCaster(mesh, "rtree"))
    assert a.valid.sum() > n // 2 and np.array_equal(a.valid, b.valid)
    assert np.allclose(a.points[a.valid], b.points[b.valid], atol=1e-9)
    assert np.allclose(a.width[a.valid], np.linalg.norm(a.points[:, 1] - a.points[:, 0], axis=1)[a.valid])
    # contacts lie on the mesh and on the closing line
    _, dist, _ = trimesh.proximity.closest_point(mesh, a.points[a.valid].reshape(-1, 3))
    assert dist.max() < 1e-9
    M = np.eye(4)
    M[:3, :3] = Rotation.from_rotvec([0.4, 1.0, -0.3]).as_matrix()
    M[:3, 3] = [0.2, 0.0, -0.1]
    moved = mesh.copy()
    moved.apply_transform(M)
    c = find_contacts(moved, M[None] @ T, GRIPPER)
    assert np.array_equal(a.valid, c.valid)
    assert np.allclose(c.points[c.valid], a.points[a.valid] @ M[:3, :3].T + M[:3, 3], atol=1e-9)
    assert np.allclose(c.normals[c.valid], a.normals[a.valid] @ M[:3, :3].T, atol=1e-9)
    batch = grasps_with_contacts(mesh, T, GRIPPER)
    assert np.array_equal(batch.valid, a.valid) and len(batch) == n


def test_ray_caster_first_hits_and_cache():
    caster = ray_caster(BOX)
    assert ray_caster(BOX) is caster
    face, dist = caster.first_hits(np.array([[-1.0, 0, 0], [-1.0, 0.5, 0]]), np.array([[1.0, 0, 0], [1.0, 0, 0]]))
    assert dist[0] == pytest.approx(1 - 0.015) and np.allclose(caster.face_normals[face[0]], [-1, 0, 0])
    assert face[1] == -1 and np.isinf(dist[1])
    face, _ = caster.first_hits(np.array([[-1.0, 0, 0]]), np.array([[1.0, 0, 0]]), max_distance=0.5)
    assert face[0] == -1
    with pytest.raises(ValueError, match="ray_backend"):
        RayCaster(BOX, "optix")


# ------------------------------------------------------------------------------------------ collision


def _down(z: float, x: float = 0.0) -> np.ndarray:
    """Top grasp across the 3 cm side, approaching along -z (from above)."""
    return grasp_pose([x, 0.0, z], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0])


def test_palm_inside_the_box_collides_and_clear_grasps_do_not():
    T = np.stack([
        grasp_pose([0, 0, 0], [1, 0, 0], [0, 0, 1]),  # centred, from below: palm face at z = -4 cm, inside
        _down(0.045),  # near the top from above: palm at z = 8.5 cm, above the box
        _down(0.2),  # far above
        grasp_pose([0, 0, 0], [1, 0, 0], [0, 1, 0]),  # centred, from -y: palm at y = -4 cm, box ends at -2.5 cm
    ])
    hit = in_collision(BOX, T, GRIPPER)
    assert hit.tolist() == [True, False, False, False]
    # a finger landing on the box top (jaw centred over the +x half) collides
    assert in_collision(BOX, _down(0.05, x=0.04), GRIPPER).tolist() == [True]


def test_the_approach_path_is_swept():
    # grasp 15 cm up approaching along +z: the pose is clear but the 5 cm pregrasp path crosses the box top
    T = grasp_pose([0.0, 0.0, 0.15], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    assert in_collision(BOX, T, GRIPPER, CollisionConfig(approach_distance=0.05)).tolist() == [True]
    assert in_collision(BOX, T, GRIPPER, CollisionConfig(approach_distance=0.0)).tolist() == [False]


def test_table_collision():
    T_table_obj = np.eye(4)
    T_table_obj[2, 3] = 0.05  # the box stands on its 3 x 5 cm end
    side = grasp_pose([0, 0, 0.0], [1, 0, 0], [0, 1, 0])  # horizontal approach at mid height
    low = grasp_pose([0, 0, -0.045], [1, 0, 0], [0, 1, 0])  # same, 5 mm above the table: fingers go below
    from_below = grasp_pose([0, 0, -0.07], [1, 0, 0], [0, 0, 1])  # under the box: clear of it, inside the table
    checker = CollisionChecker(BOX, GRIPPER)
    assert checker(np.stack([side, low, from_below])).tolist() == [False, False, False]
    assert checker(np.stack([side, low, from_below]), T_table_obj).tolist() == [False, True, True]


def test_corner_poke_between_sparse_samples():
    big = trimesh.creation.box(extents=(0.3, 0.3, 0.3))
    # both finger tips poke 15 mm into the middle of the top face; with only the 8 vertices as samples the
    # point test cannot see it, the leading-corner test does
    T = grasp_pose([0.0, 0.0, 0.145], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0])
    sparse = CollisionConfig(surface_spacing=10.0, corner_test=False)
    assert in_collision(big, T, GRIPPER, sparse).tolist() == [False]
    assert in_collision(big, T, GRIPPER, CollisionConfig(surface_spacing=10.0)).tolist() == [True]
    assert in_collision(big, T, GRIPPER, CollisionConfig(corner_test=False)).tolist() == [True]


def test_surface_points_cover_the_surface():
    pts = surface_points(BOX, 0.01)
    assert len(pts) > 100
    on_face = np.isclose(np.abs(pts), [0.015, 0.025, 0.05]).any(axis=1)
    assert on_face.all() and (np.abs(pts) <= [0.015 + 1e-12, 0.025 + 1e-12, 0.05 + 1e-12]).all()
    assert np.array_equal(pts, surface_points(BOX, 0.01))  # deterministic
