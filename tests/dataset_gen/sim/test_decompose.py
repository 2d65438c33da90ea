"""Fidelity of the simulator's convex decomposition: known-answer distances on a box with a shallow channel."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from dataset_gen.sim import decompose
from dataset_gen.sim.decompose import DecompositionConfig, DecompositionError, convex_pieces, outside_distance

L, H, W = 0.10, 0.03, 0.10  # box 10 x 3 cm in cross-section, 10 cm long
A, B, D = 0.035, 0.065, 0.004  # a 3 cm wide, 4 mm deep channel along the top


def channel_box() -> trimesh.Trimesh:
    """A 10 x 10 x 3 cm box with a 3 cm x 4 mm channel along its top: 96% of its hull's volume."""
    p = np.array([[0, 0], [L, 0], [L, H - D], [L, H], [B, H], [B, H - D], [A, H - D], [A, H], [0, H], [0, H - D]])
    tris = np.array([[0, 1, 2], [0, 2, 5], [0, 5, 6], [0, 6, 9], [5, 2, 3], [5, 3, 4], [9, 6, 7], [9, 7, 8]])
    mesh = trimesh.creation.extrude_triangulation(p, tris, W)  # cross-section in x-y, extruded along z
    mesh.fix_normals()
    assert mesh.is_watertight and mesh.volume > 0
    return mesh


@pytest.fixture(scope="module")
def channel():
    return channel_box()


def test_channel_box_passes_the_volume_rule(channel):
    assert channel.volume / channel.convex_hull.volume == pytest.approx(1 - (B - A) * D / (L * H), rel=1e-6)
    assert channel.volume / channel.convex_hull.volume >= DecompositionConfig().convex_threshold


def test_outside_distance_of_the_bridging_hull_is_the_channel_depth(channel):
    hull = (np.asarray(channel.convex_hull.vertices),)
    # the hull's lid over the channel stands D above its floor, except within D of its rims: min(D, x - A, B - x)
    assert outside_distance(hull, channel, quantile=1.0) == pytest.approx(D, abs=2e-4)
    assert outside_distance(hull, channel, quantile=0.99) == pytest.approx(D, abs=2e-4)  # the lid is 9% of the area
    assert outside_distance(hull, channel, quantile=0.5) == pytest.approx(0.0, abs=1e-6)  # the rest lies on the mesh
    box = trimesh.creation.box(extents=(L, W, H))
    assert outside_distance((np.asarray(box.vertices),), box, quantile=1.0) == pytest.approx(0.0, abs=1e-6)


def test_outside_distance_is_deterministic_and_frame_free(channel):
    hull = (np.asarray(channel.convex_hull.vertices),)
    assert outside_distance(hull, channel, 0.995) == outside_distance(hull, channel, 0.995)
    R = trimesh.transformations.rotation_matrix(0.7, [1, 2, 3])
    moved = channel.copy().apply_transform(R)
    assert outside_distance((np.asarray(moved.convex_hull.vertices),), moved, 1.0) == pytest.approx(D, abs=2e-4)


def test_fidelity_rejects_the_bridging_hull_and_keeps_the_best_found(channel, tmp_path, caplog):
    decompose.clear_memory_cache()
    legacy = convex_pieces(channel, DecompositionConfig(max_outside=None, cache_dir=str(tmp_path)))
    assert legacy.convex and len(legacy.pieces) == 1  # the volume rule alone keeps the 4 mm lid
    # V-HACD does not cut a part whose concavity is below its voxel error (a 3 cm slab's surface voxels): its one
    # piece is the same lid, so the hull stays, and the log says how far out it stands
    cfg = DecompositionConfig(max_outside=0.002, fine_resolutions=(), cache_dir=str(tmp_path))
    with caplog.at_level("INFO", logger="dataset_gen.sim.decompose"):
        kept = convex_pieces(channel, cfg, name="channel")
    assert kept.convex and outside_distance(kept.pieces, channel, 1.0) == pytest.approx(D, abs=2e-4)
    assert "channel: no decomposition within 2.0 mm" in caplog.text and "4.0 mm out" in caplog.text
    assert decompose.mesh_key(channel, cfg) != decompose.mesh_key(channel, DecompositionConfig(max_outside=None))


@pytest.fixture(scope="module")
def torus():
    from dataset_gen.objects import ObjectSetConfig, ObjectSourceConfig, enumerate_objects, load_object

    cfg = ObjectSetConfig(sources=(ObjectSourceConfig(kind="pybullet_data", names=("torus",)),))
    return load_object(enumerate_objects(cfg)[0], cfg)


def test_a_coarse_decomposition_that_bridges_the_hole_is_refined(torus, tmp_path):
    decompose.clear_memory_cache()
    coarse = convex_pieces(torus.mesh, DecompositionConfig(resolution=20_000, max_outside=None,
                                                            cache_dir=str(tmp_path)))
    assert outside_distance(coarse.pieces, torus.mesh) > 0.010  # 20k voxels: ~19 mm of phantom material
    cfg = DecompositionConfig(resolution=20_000, max_outside=0.010, fine_resolutions=(100_000,),
                              cache_dir=str(tmp_path))
    fine = convex_pieces(torus.mesh, cfg)
    assert not fine.convex and outside_distance(fine.pieces, torus.mesh) <= 0.010
    decompose.clear_memory_cache()
    again = convex_pieces(torus.mesh, cfg)
    assert again.source == "disk" and all(np.array_equal(a, b) for a, b in zip(fine.pieces, again.pieces))


def test_a_faithful_hull_is_kept(tmp_path):
    box = trimesh.creation.box(extents=(0.05, 0.04, 0.03))
    pieces = convex_pieces(box, DecompositionConfig(max_outside=0.0005, cache_dir=str(tmp_path)))
    assert pieces.convex and pieces.path is None and not any(tmp_path.iterdir())


def test_legacy_key_ignores_the_fidelity_settings(channel):
    a = DecompositionConfig(max_outside=None)
    assert decompose.mesh_key(channel, a) == decompose.mesh_key(
        channel, DecompositionConfig(max_outside=None, outside_quantile=0.5, fine_resolutions=(20_000,)))


@pytest.mark.parametrize("field,value", [("max_outside", -0.001), ("outside_quantile", 0.0),
                                         ("outside_quantile", 1.5), ("fine_resolutions", (5_000,))])
def test_bad_fidelity_settings_are_refused(field, value):
    with pytest.raises(DecompositionError, match=field):
        DecompositionConfig(**{field: value})


def test_a_recorded_decomposition_without_the_fidelity_key_reads_as_legacy():
    from dataset_gen.sim.decompose import as_recorded

    assert as_recorded({"resolution": 100000}) == {"resolution": 100000, "max_outside": None}
    assert as_recorded({"max_outside": 0.003})["max_outside"] == 0.003


def _box_and_stray_face() -> tuple[trimesh.Trimesh, np.ndarray]:
    """A unit box plus one stray triangle on the forward ray of trimesh's default direction from the box's centre:
    that ray crosses the surface twice, the backward one once, so the centre's parity test is undecided."""
    centre = np.zeros(3)
    q = centre + 2.0 * decompose.RAY_DIRECTIONS[0]
    stray = trimesh.Trimesh([q + [0.1, 0, -0.1], q + [-0.1, 0.1, 0], q + [0, -0.1, 0.1]], [[0, 1, 2]])
    return trimesh.util.concatenate([trimesh.creation.box((1, 1, 1)), stray]), centre


def _rng_states() -> tuple[str, str]:
    """numpy's global state and, where this trimesh has one, its shared generator's (either could feed a retry)."""
    shared = getattr(trimesh.util, "random_generator", None)
    return str(np.random.get_state()[1][:4]), str(shared().bit_generator.state) if shared else ""


def test_points_inside_decides_undecided_points_without_drawing_random_numbers():
    mesh, centre = _box_and_stray_face()
    before = _rng_states()
    mesh.contains([centre])
    assert _rng_states() != before  # trimesh retries such a point along a random direction
    before = _rng_states()
    points = np.array([centre, [0.3, -0.2, 0.1], [0.6, 0.0, 0.0], [0.0, 0.0, -0.55], [5.0, 5.0, 5.0]])
    assert decompose.points_inside(mesh, points).tolist() == [True, True, False, False, False]
    assert _rng_states() == before  # the next fixed direction decided it
    with pytest.raises(ValueError, match=r"expected \(n, 3\) points, got shape \(3,\)"):
        decompose.points_inside(mesh, centre)


def test_points_inside_and_signed_distance_match_trimesh_on_a_closed_mesh(channel):
    """On a closed mesh every point is decided by the first direction (trimesh's default): the same answers as
    ``mesh.contains`` and the same distances as ``trimesh.proximity.signed_distance``."""
    rng = np.random.default_rng(3)
    pts = rng.uniform(channel.bounds[0] - 0.01, channel.bounds[1] + 0.01, size=(2000, 3))
    np.testing.assert_array_equal(decompose.points_inside(channel, pts), channel.contains(pts))
    assert decompose.points_inside(channel, np.zeros((0, 3))).shape == (0,)
    np.testing.assert_array_equal(decompose.signed_distance(channel, pts),
                                  trimesh.proximity.signed_distance(channel, pts))
    np.testing.assert_allclose(np.linalg.norm(decompose.RAY_DIRECTIONS, axis=1), 1.0, atol=1e-9)
