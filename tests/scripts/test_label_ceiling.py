"""scripts.label_ceiling: the ceiling of a geometry-only score when the density is hidden, on scripted object files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from dataset_gen.job.storage import write_shard
from scripts.label_ceiling import CeilingError, ceiling, hold_probability, main

KEY = "analytic/gfo_margin"
MID = math.sqrt(150.0 * 1000.0)  # the prior's median density: half the masses lie below it


def _dataset(root, objects, prior=(150.0, 1000.0), min_mass=0.02):
    (root / "objects").mkdir(parents=True)
    (root / "config.yaml").write_text(yaml.safe_dump({"objects": {"density_range": list(prior),
                                                                  "min_mass": min_mass}}))
    for i, (mass, density, margins, aligned) in enumerate(objects):
        n = len(margins)
        write_shard(root / "objects" / f"obj_{i:05d}.npz", {
            f"grasps/qualities/{KEY}": np.asarray(margins, np.float32), "grasps/valid": np.ones(n, bool),
            "grasps/aligned_pose": np.asarray(aligned, np.int32), "object/mass": np.float64(mass),
            "object/density": np.float64(density)})


def test_hold_probability_in_closed_form():
    # a margin of 1 at density rho holds any density below rho: P = log(rho / 150) / log(1000 / 150)
    p = hold_probability(np.array([1.0, 1.0, 2.0, 0.5, 100.0]), 0.2, MID, (150.0, 1000.0), 0.02)
    assert p[0] == pytest.approx(0.5) and p[1] == pytest.approx(0.5)
    assert p[2] == pytest.approx(0.5 + math.log(2) / math.log(1000 / 150))  # margin x2: twice the density
    assert p[3] == pytest.approx(0.5 - math.log(2) / math.log(1000 / 150))
    assert p[4] == 1.0  # holds at the heaviest density
    # the mass floor: a grasp that holds only 15 g holds no object (every mass is >= 20 g)
    assert hold_probability(np.array([0.5]), 0.03, MID, (150.0, 1000.0), 0.02)[0] == 0.0


def test_ceiling_is_one_per_object_and_below_one_pooled(tmp_path):
    # a light object whose grasps all fail and a heavy one whose grasps all hold, with margins that interleave:
    # ordered by margin alone, the pooled ranking is wrong; knowing the geometry (not the density) puts the heavy
    # object's small margins where they belong
    _dataset(tmp_path, [(0.1, 150.0, [0.3, 0.5, 0.9, 1.2], [0, 0, -1, 0]),
                        (0.6, 900.0, [0.8, 1.1, 1.5, 3.0], [0, -1, 0, 0])])
    c = ceiling(tmp_path)
    assert (c.grasps, c.objects, c.positive_rate) == (8, 2, 0.5)
    assert c.auc_per_object == 1.0 and c.objects_with_both == 2
    y = np.array([0, 0, 0, 1, 0, 1, 1, 1], bool)
    p = np.concatenate([hold_probability(np.array([0.3, 0.5, 0.9, 1.2]), 0.1, 150.0, (150.0, 1000.0), 0.02),
                        hold_probability(np.array([0.8, 1.1, 1.5, 3.0]), 0.6, 900.0, (150.0, 1000.0), 0.02)])
    pairs = [(i, j) for i in np.flatnonzero(y) for j in np.flatnonzero(~y)]
    expected = np.mean([1.0 if p[i] > p[j] else 0.5 if p[i] == p[j] else 0.0 for i, j in pairs])
    assert c.auc == pytest.approx(expected) and c.auc < 1.0
    assert ceiling(tmp_path, top_down=True).grasps == 6  # the aligned grasps only


def test_cli_and_bad_input(tmp_path, capsys):
    _dataset(tmp_path / "d", [(0.1, MID, [0.5, 1.5], [0, 0])])
    assert main([str(tmp_path / "d"), "--json", str(tmp_path / "c.json")]) == 0
    assert "ceiling ROC-AUC" in capsys.readouterr().out
    assert json.loads((tmp_path / "c.json").read_text())["grasps"] == 2
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty"), "--density-range", "150", "1000"]) == 2
    assert "no object files" in capsys.readouterr().err
    _dataset(tmp_path / "fixed", [(0.1, 500.0, [0.5, 1.5], [0, 0])], prior=(500.0, 500.0))
    with pytest.raises(CeilingError, match="expected 0 < LO < HI"):
        ceiling(tmp_path / "fixed")
