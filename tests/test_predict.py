"""predict.py CLI: outputs (JSON schema and order, overlay), input formats, and the one-line bad-input contract."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

import predict
from tests.models.planning.test_image_sampler import box_scene
from tests.models.planning.test_planner import write_fake_checkpoint, write_gqcnn_checkpoint


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A rendered box scene saved as .npy metres (mm-exact) and 16-bit PNG mm, its K as JSON, a GQ-CNN."""
    root = tmp_path_factory.mktemp("predict")
    depth, K, seg, _, _ = box_scene(yaw=0.3, elevation=math.radians(10), azimuth=0.5)
    mm = np.round(depth * 1000).astype(np.uint16)
    depth_m = (mm.astype(np.float64) / 1000.0).astype(np.float32)
    np.save(root / "depth.npy", depth_m)
    cv2.imwrite(str(root / "depth.png"), mm)
    (root / "K.json").write_text(json.dumps({"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]}))
    (root / "K3.json").write_text(json.dumps({"K": K.tolist()}))
    cv2.imwrite(str(root / "mask.png"), ((seg == 2) * 255).astype(np.uint8))
    write_gqcnn_checkpoint(root / "g.ckpt")
    return {"root": root, "K": K, "seg": seg, "depth": depth_m, "inline": f"{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}"}


def run(argv, capsys):
    rc = predict.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def base(files, depth="depth.npy", intr=None):
    r = files["root"]
    return ["--depth", r / depth, "--intrinsics", intr or r / "K.json", "--checkpoint", r / "g.ckpt"]


def test_json_schema_order_and_overlay(files, capsys):
    r = files["root"]
    rc, out, err = run(base(files) + ["--top-k", 4, "--json", r / "o.json", "--overlay", r / "o.png"], capsys)
    assert rc == 0, err
    assert "4 planar grasp(s)" in out
    data = json.loads((r / "o.json").read_text())
    assert list(data) == ["grasps"] and len(data["grasps"]) == 4
    for g in data["grasps"]:
        assert set(g) == {"u", "v", "angle", "depth", "width", "quality", "pose"}
        T = np.array(g["pose"])
        assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1]) and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3))
        assert np.allclose(T[:3, 3] / T[2, 3] @ files["K"].T, [g["u"], g["v"], 1.0])  # pose projects to (u, v)
        assert T[2, 3] == pytest.approx(g["depth"]) and 0 <= g["quality"] <= 1
        assert files["seg"][round(g["v"]), round(g["u"])] == 2
    q = [g["quality"] for g in data["grasps"]]
    assert q == sorted(q, reverse=True)
    img = cv2.imread(str(r / "o.png"))
    assert img.shape == files["depth"].shape + (3,)
    # something coloured (the grasps) was drawn on the grey depth image, near the best grasp
    colour = np.abs(img.astype(int) - img.mean(axis=2, keepdims=True)).sum(axis=2) > 30
    assert colour.sum() > 20
    best = data["grasps"][0]
    vv, uu = np.nonzero(colour)
    assert np.min(np.hypot(uu - best["u"], vv - best["v"])) < 3


def test_png_millimetres_and_npy_metres_give_the_same_grasps(files, capsys):
    r = files["root"]
    rc1, _, err1 = run(base(files, "depth.npy") + ["--json", r / "a.json"], capsys)
    rc2, _, err2 = run(base(files, "depth.png", files["inline"]) + ["--json", r / "b.json"], capsys)
    rc3, _, err3 = run(base(files, "depth.png", r / "K3.json") + ["--json", r / "c.json"], capsys)
    assert rc1 == rc2 == rc3 == 0, (err1, err2, err3)
    a, b, c = (json.loads((r / n).read_text()) for n in ("a.json", "b.json", "c.json"))
    assert a == b == c and len(a["grasps"]) == 5


def test_mask_png(files, capsys):
    r = files["root"]
    rc, _, err = run(base(files) + ["--mask", r / "mask.png", "--json", r / "m.json"], capsys)
    assert rc == 0, err
    for g in json.loads((r / "m.json").read_text())["grasps"]:
        assert files["seg"][round(g["v"]), round(g["u"])] == 2


def _bad_cases(files):
    r = files["root"]
    d = files["depth"]
    np.save(r / "mm_int.npy", np.round(d * 1000).astype(np.uint16))
    np.save(r / "nan.npy", np.full_like(d, np.nan))
    np.save(r / "cube.npy", np.stack([d, d]))
    cv2.imwrite(str(r / "d8.png"), (d * 100).astype(np.uint8))
    (r / "d.txt").write_text("0.5")
    (r / "broken.png").write_bytes(b"\x89PNG not really")
    (r / "bad.json").write_text("{fx: 1")
    (r / "partial.json").write_text(json.dumps({"fx": 500, "fy": 500}))
    (r / "junk.ckpt").write_bytes(b"junk")
    write_fake_checkpoint(r / "vae.ckpt", "vae")
    cv2.imwrite(str(r / "small_mask.png"), np.ones((10, 10), np.uint8))
    table = np.full_like(d, 0.6)
    np.save(r / "table.npy", table)
    h, w = d.shape
    g = ["--checkpoint", r / "g.ckpt"]
    k = ["--intrinsics", files["inline"]]
    return {
        "missing depth": ["--depth", r / "nope.npy", *k, *g],
        "depth suffix": ["--depth", r / "d.txt", *k, *g],
        "8-bit png": ["--depth", r / "d8.png", *k, *g],
        "broken png": ["--depth", r / "broken.png", *k, *g],
        "integer npy": ["--depth", r / "mm_int.npy", *k, *g],
        "all nan": ["--depth", r / "nan.npy", *k, *g],
        "3-d depth": ["--depth", r / "cube.npy", *k, *g],
        "three numbers": ["--depth", r / "depth.npy", "--intrinsics", "500,500,160", *g],
        "words": ["--depth", r / "depth.npy", "--intrinsics", "a,b,c,d", *g],
        "bad json": ["--depth", r / "depth.npy", "--intrinsics", r / "bad.json", *g],
        "partial json": ["--depth", r / "depth.npy", "--intrinsics", r / "partial.json", *g],
        "missing json": ["--depth", r / "depth.npy", "--intrinsics", r / "nope.json", *g],
        "principal point": ["--depth", r / "depth.npy", "--intrinsics", f"500,500,{w + 50},{h / 2}", *g],
        "negative focal": ["--depth", r / "depth.npy", "--intrinsics", f"-500,500,{w / 2},{h / 2}", *g],
        "mask size": ["--depth", r / "depth.npy", *k, *g, "--mask", r / "small_mask.png"],
        "missing mask": ["--depth", r / "depth.npy", *k, *g, "--mask", r / "nope.png"],
        "missing ckpt": ["--depth", r / "depth.npy", *k, "--checkpoint", r / "nope.ckpt"],
        "corrupt ckpt": ["--depth", r / "depth.npy", *k, "--checkpoint", r / "junk.ckpt"],
        "vae alone": ["--depth", r / "depth.npy", *k, "--checkpoint", r / "vae.ckpt"],
        "no object": ["--depth", r / "table.npy", *k, *g],
        "top-k 0": ["--depth", r / "depth.npy", *k, *g, "--top-k", "0"],
        "top-k word": ["--depth", r / "depth.npy", *k, *g, "--top-k", "many"],
        "no checkpoint flag": ["--depth", r / "depth.npy", *k],
        "unknown flag": ["--depth", r / "depth.npy", *k, *g, "--frobnicate"],
        "json folder": ["--depth", r / "depth.npy", *k, *g, "--json", r / "no" / "dir.json"],
        "overlay suffix": ["--depth", r / "depth.npy", *k, *g, "--overlay", r / "o.jpg"],
        "gripper preset": ["--depth", r / "depth.npy", *k, *g, "--gripper", "octopus"],
    }


BAD = ["missing depth", "depth suffix", "8-bit png", "broken png", "integer npy", "all nan", "3-d depth",
       "three numbers", "words", "bad json", "partial json", "missing json", "principal point", "negative focal",
       "mask size", "missing mask", "missing ckpt", "corrupt ckpt", "vae alone", "no object", "top-k 0",
       "top-k word", "no checkpoint flag", "unknown flag", "json folder", "overlay suffix", "gripper preset"]


@pytest.mark.parametrize("case", BAD)
def test_bad_input_one_line_and_nonzero_exit(files, capsys, case):
    cases = _bad_cases(files)
    assert sorted(cases) == sorted(BAD)
    rc, out, err = run(cases[case], capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("predict.py: error: "), err
    assert "Traceback" not in err and out == ""


def test_help_exits_zero(capsys):
    assert predict.main(["--help"]) == 0
    assert "--evaluator-checkpoint" in capsys.readouterr().out
