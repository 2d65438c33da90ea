import logging

import numpy as np
import pytest
import trimesh

from dataset_gen.gripper import GripperSpec
from dataset_gen.objects import (
    ObjectLoadError,
    ObjectSetConfig,
    ObjectSourceConfig,
    ObjectSpec,
    SplitConfig,
    enumerate_objects,
    load_object,
    load_object_set,
    split_objects,
)

GRIPPER = GripperSpec()


def _cfg(*sources, **kw):
    return ObjectSetConfig(sources=tuple(sources), **kw)


def test_random_urdfs_by_ids_and_range():
    specs = enumerate_objects(_cfg(ObjectSourceConfig(kind="random_urdfs", range=(10, 13))))
    assert [s.id for s in specs] == ["random_urdfs/010", "random_urdfs/011", "random_urdfs/012"]
    obj = load_object(specs[0], _cfg(specs and ObjectSourceConfig(kind="random_urdfs", ids=(10,))), GRIPPER)
    # URDF scale 0.015 applied: ~9-12 cm blobs, inside the default size range.
    assert 0.05 <= obj.extents.max() <= 0.15
    assert obj.mesh.is_watertight and obj.mesh.volume > 0
    assert obj.source_path.endswith("010.obj")


@pytest.mark.parametrize("name", ["duck", "teddy", "bunny", "mug", "jenga"])
def test_pybullet_data_meshes(name, caplog):
    cfg = _cfg(ObjectSourceConfig(kind="pybullet_data", names=(name,)))
    with caplog.at_level(logging.WARNING):
        obj = load_object(enumerate_objects(cfg)[0], cfg, GRIPPER)
    assert obj.mesh.is_watertight
    # Fits the gripper in at least one direction.
    assert obj.mesh.bounding_box_oriented.primitive.extents.min() <= 0.8 * GRIPPER.max_opening + 1e-9
    if obj.repair == "convex_hull":  # never silently
        assert "convex hull" in caplog.text


def test_box_primitive_closed_form():
    size = (0.03, 0.05, 0.1)
    cfg = _cfg(ObjectSourceConfig(kind="primitive", shape="box", size=size), density=800.0)
    obj = load_object(enumerate_objects(cfg)[0], cfg)
    vol = np.prod(size)
    assert obj.mass == pytest.approx(800.0 * vol)
    assert np.allclose(obj.center_mass, 0.0, atol=1e-12)
    a, b, c = size
    expected = obj.mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    assert np.allclose(obj.inertia, expected, rtol=1e-9, atol=1e-15)
    assert obj.rho == pytest.approx(0.5 * np.linalg.norm(size))


def test_box_stable_poses_face_down():
    cfg = _cfg(ObjectSourceConfig(kind="primitive", shape="box", size=(0.03, 0.05, 0.1)))
    obj = load_object(enumerate_objects(cfg)[0], cfg)
    assert obj.stable_probs.sum() == pytest.approx(1.0)
    assert np.all(np.diff(obj.stable_probs) <= 1e-12)  # most probable first
    T = obj.stable_poses[0]
    placed = trimesh.transformations.transform_points(obj.mesh.vertices, T)
    assert placed[:, 2].min() == pytest.approx(0.0, abs=1e-9)  # resting on the table
    assert np.ptp(placed[:, 2]) == pytest.approx(0.03, abs=1e-9)  # largest face down
    assert np.allclose(np.linalg.det(obj.stable_poses[:, :3, :3]), 1.0)


@pytest.mark.parametrize(
    "shape,size,volume",
    [
        ("cylinder", (0.02, 0.08), np.pi * 0.02**2 * 0.08),
        ("sphere", (0.03,), 4 / 3 * np.pi * 0.03**3),
        ("capsule", (0.015, 0.06), np.pi * 0.015**2 * 0.06 + 4 / 3 * np.pi * 0.015**3),
        ("cone", (0.03, 0.08), np.pi * 0.03**2 * 0.08 / 3),
    ],
)
def test_primitive_volume_mass_com(shape, size, volume):
    cfg = _cfg(ObjectSourceConfig(kind="primitive", shape=shape, size=size), density=1000.0,
               size_range=(0.01, 0.2))
    obj = load_object(enumerate_objects(cfg)[0], cfg)
    assert obj.mesh.volume == pytest.approx(volume, rel=0.03)  # faceted approximations
    assert obj.mass == pytest.approx(1000.0 * obj.mesh.volume)
    expected_com_z = -size[1] / 2 + size[1] / 4 if shape == "cone" else 0.0
    if shape == "cone":  # trimesh's cone has its base at z = 0: COM at h / 4
        expected_com_z = size[1] / 4
    assert obj.center_mass[2] == pytest.approx(expected_com_z, abs=1e-3)
    assert obj.stable_probs.sum() == pytest.approx(1.0)


def test_sphere_inertia_closed_form():
    cfg = _cfg(ObjectSourceConfig(kind="primitive", shape="sphere", size=(0.03,)), mass=0.2,
               size_range=(0.01, 0.2))
    obj = load_object(enumerate_objects(cfg)[0], cfg)
    assert obj.mass == pytest.approx(0.2)
    assert np.allclose(obj.inertia, np.eye(3) * 0.4 * 0.2 * 0.03**2, rtol=0.03)


def test_size_fitting_scales_into_range():
    cfg = _cfg(ObjectSourceConfig(kind="primitive", shape="box", size=(0.3, 0.01, 0.01)), size_range=(0.05, 0.15))
    obj = load_object(enumerate_objects(cfg)[0], cfg)
    assert obj.extents.max() == pytest.approx(0.15)
    assert obj.scale == pytest.approx(0.5)


def test_user_folder_all_formats(tmp_path):
    base = trimesh.creation.box(extents=(0.04, 0.06, 0.08))
    base.export(tmp_path / "a.obj")
    base.export(tmp_path / "b.stl")
    base.export(tmp_path / "c.ply")
    base.export(tmp_path / "d.glb")
    (tmp_path / "sub").mkdir()
    base.export(tmp_path / "sub" / "e.obj")
    (tmp_path / "e.urdf").write_text(
        '<robot name="e"><link name="l"><collision><geometry>'
        '<mesh filename="sub/e.obj" scale="1 1 1"/></geometry></collision></link></robot>'
    )
    cfg = _cfg(ObjectSourceConfig(kind="folder", path=str(tmp_path), pattern="*.*"))
    objs = load_object_set(cfg, GRIPPER)
    assert [o.id for o in objs] == ["folder/a.obj", "folder/b.stl", "folder/c.ply", "folder/d.glb", "folder/e.urdf"]
    for o in objs:
        assert o.mesh.volume == pytest.approx(0.04 * 0.06 * 0.08, rel=1e-6)


def test_errors_name_file_and_problem(tmp_path):
    cfg = ObjectSetConfig()
    with pytest.raises(ObjectLoadError, match="missing.obj: file not found"):
        load_object(ObjectSpec(id="x", path=str(tmp_path / "missing.obj")), cfg)
    junk = tmp_path / "junk.obj"
    junk.write_text("this is not a mesh\n")
    with pytest.raises(ObjectLoadError, match="junk.obj"):
        load_object(ObjectSpec(id="x", path=str(junk)), cfg)
    txt = tmp_path / "notes.txt"
    txt.write_text("hello")
    with pytest.raises(ObjectLoadError, match="notes.txt: unsupported mesh type"):
        load_object(ObjectSpec(id="x", path=str(txt)), cfg)
    flat = tmp_path / "flat.obj"
    flat.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n")
    with pytest.raises(ObjectLoadError, match="flat.obj: degenerate"):
        load_object(ObjectSpec(id="x", path=str(flat)), cfg)


def test_empty_random_urdf_168_is_named():
    cfg = _cfg(ObjectSourceConfig(kind="random_urdfs", ids=(168,)))
    with pytest.raises(ObjectLoadError, match=r"168\.obj: empty mesh"):
        load_object(enumerate_objects(cfg)[0], cfg)
    # skip_bad turns it into a warning and the set loads the rest.
    cfg = _cfg(ObjectSourceConfig(kind="random_urdfs", ids=(167, 168)), skip_bad=True)
    assert [o.id for o in load_object_set(cfg)] == ["random_urdfs/167"]


def test_far_too_large_or_small(tmp_path):
    big = trimesh.creation.box(extents=(40.0, 50.0, 60.0))  # millimetre mesh read as metres
    big.export(tmp_path / "big.stl")
    with pytest.raises(ObjectLoadError, match="big.stl: mesh far too large"):
        load_object(ObjectSpec(id="b", path=str(tmp_path / "big.stl")), ObjectSetConfig())
    tiny = trimesh.creation.box(extents=(1e-4, 1e-4, 1e-4))
    tiny.export(tmp_path / "tiny.stl")
    with pytest.raises(ObjectLoadError, match="tiny.stl: mesh far too small"):
        load_object(ObjectSpec(id="t", path=str(tmp_path / "tiny.stl")), ObjectSetConfig())
    cfg = ObjectSetConfig(fit_size=False)
    wide = trimesh.creation.box(extents=(0.12, 0.12, 0.12))
    wide.export(tmp_path / "wide.stl")
    with pytest.raises(ObjectLoadError, match="wide.stl: too large for gripper"):
        load_object(ObjectSpec(id="w", path=str(tmp_path / "wide.stl")), cfg, GRIPPER)


def test_bad_source_configs():
    with pytest.raises(ObjectLoadError, match="range must lie"):
        enumerate_objects(_cfg(ObjectSourceConfig(kind="random_urdfs", range=(990, 1005))))
    with pytest.raises(ObjectLoadError, match="known name"):
        enumerate_objects(_cfg(ObjectSourceConfig(kind="pybullet_data", names=("unicorn",))))
    with pytest.raises(ObjectLoadError, match="expected size of 3"):
        enumerate_objects(_cfg(ObjectSourceConfig(kind="primitive", shape="box", size=(0.1,))))
    with pytest.raises(ObjectLoadError, match="duplicate object ids"):
        enumerate_objects(_cfg(ObjectSourceConfig(kind="random_urdfs", ids=(1,)),
                               ObjectSourceConfig(kind="random_urdfs", ids=(1,))))


def test_split_is_deterministic_and_object_wise():
    ids = [f"random_urdfs/{i:03d}" for i in range(40)]
    a = split_objects(ids, SplitConfig(), seed=3)
    b = split_objects(list(reversed(ids)), SplitConfig(), seed=3)
    assert a == b
    counts = {s: sum(v == s for v in a.values()) for s in ("train", "val", "test")}
    assert counts == {"train": 28, "val": 6, "test": 6}
    assert split_objects(ids, SplitConfig(), seed=4) != a
    small = split_objects(["a", "b", "c"], SplitConfig(), seed=0)
    assert sorted(small.values()) == ["test", "train", "val"]


def test_object_array_round_trip(box_object):
    from dataset_gen.objects import object_from_arrays, object_to_arrays

    back = object_from_arrays(object_to_arrays(box_object), box_object.id)
    assert np.array_equal(back.mesh.vertices, box_object.mesh.vertices)
    assert np.array_equal(back.mesh.faces, box_object.mesh.faces)
    assert back.mass == box_object.mass and back.rho == pytest.approx(box_object.rho)
    assert np.array_equal(back.stable_poses, box_object.stable_poses)
    assert back.density == pytest.approx(box_object.density) and back.friction == box_object.friction


# --- material: density and friction drawn per object --------------------------------------------------------


def test_material_is_drawn_per_object_in_range_and_seeded_by_the_id():
    cfg = _cfg(ObjectSourceConfig(kind="random_urdfs", range=(0, 40)))
    draws = [cfg.material(s.id) for s in enumerate_objects(cfg)]
    density, friction = np.array(draws).T
    assert np.all((150.0 <= density) & (density <= 1000.0)) and np.all((0.3 <= friction) & (friction <= 0.6))
    assert density.min() < 250.0 and density.max() > 600.0  # spread over the range, not one value
    assert np.median(density) == pytest.approx(np.sqrt(150.0 * 1000.0), rel=0.35)  # log-uniform
    # The same id gives the same material in another set or order; another seed gives another.
    other = _cfg(ObjectSourceConfig(kind="random_urdfs", ids=(7, 3)))
    assert other.material("random_urdfs/003") == draws[3]
    assert _cfg(seed=1).material("random_urdfs/003") != draws[3]


def test_mass_from_the_drawn_density_and_the_lower_bound():
    size = (0.03, 0.05, 0.1)
    cfg = _cfg(ObjectSourceConfig(kind="primitive", shape="box", size=size))
    spec = enumerate_objects(cfg)[0]
    obj = load_object(spec, cfg)
    rho, mu = cfg.material(spec.id)
    assert obj.mass == pytest.approx(rho * 0.03 * 0.05 * 0.1) and obj.density == pytest.approx(rho)
    assert obj.friction == mu and obj.summary()["friction"] == mu
    fixed = _cfg(ObjectSourceConfig(kind="primitive", shape="box", size=size), density=800.0, friction=0.45)
    got = load_object(enumerate_objects(fixed)[0], fixed)
    assert got.mass == pytest.approx(800.0 * 0.03 * 0.05 * 0.1) and got.friction == 0.45
    tiny = _cfg(ObjectSourceConfig(kind="primitive", shape="box", size=(0.01, 0.01, 0.05)), density=150.0,
                size_range=(0.01, 0.2))
    light = load_object(enumerate_objects(tiny)[0], tiny)
    assert light.mass == cfg.min_mass == 0.02  # 0.75 g raised to the bound; density follows the mass
    assert light.density == pytest.approx(0.02 / light.mesh.volume)


def test_bad_material_configs():
    with pytest.raises(ObjectLoadError, match="density_range"):
        _cfg(density_range=(500.0, 100.0))
    with pytest.raises(ObjectLoadError, match="friction"):
        _cfg(friction=-0.1)
