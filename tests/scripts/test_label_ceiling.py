"""scripts.label_ceiling: the ceiling of a geometry-only score when the density is hidden."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from dataset_gen.config import from_dict
from dataset_gen.job.pipeline import DatasetConfig, run_job
from scripts.label_ceiling import CeilingError, ceiling, hold_probability, main, prior_masses

PRIOR = (150.0, 1000.0)


def test_prior_masses_are_the_priors_quantile_midpoints_with_the_floor():
    m = prior_masses(0.1, 500.0, PRIOR, 0.0, points=4)  # volume 2e-4 m^3
    q = np.exp(np.log(150.0) + (np.arange(4) + 0.5) / 4 * np.log(1000.0 / 150.0))
    assert np.allclose(m, q * 2e-4)
    assert np.all(prior_masses(0.03, 500.0, PRIOR, 0.02, points=4) >= 0.02)  # 60 cm^3: the light end floored
    assert prior_masses(0.03, 500.0, PRIOR, 0.02, points=4)[0] == 0.02


def test_hold_probability_in_closed_form():
    masses = prior_masses(0.2, math.sqrt(150.0 * 1000.0), PRIOR, 0.0, points=1000)
    # every sample at s: the grasp holds every mass up to s x 0.2 kg, i.e. every density up to s x rho
    p = hold_probability(np.full((3, 16), [[1.0], [2.0], [100.0]]), 0.2, masses, 10.0)
    assert p[0] == pytest.approx(0.5, abs=1e-3) and p[2] == 1.0
    assert p[1] == pytest.approx(0.5 + math.log(2) / math.log(1000 / 150), abs=1e-3)
    # the cap: 5 of 64 samples that hold 12x and the rest nothing never average 1 at any mass (mean <= 50 / 64),
    # although their stored mean (0.78) rescaled as if linear would pass at the light end
    few = np.zeros((1, 64))
    few[0, :5] = 12.0
    assert hold_probability(few, 0.2, masses, 10.0)[0] == 0.0
    assert np.isnan(hold_probability(np.full((1, 4), np.nan), 0.2, masses, 10.0)[0])


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("ceiling")
    cfg = from_dict(DatasetConfig, {
        "name": "ceiling", "seed": 3,
        "objects": {"name": "c", "sources": [{"kind": "random_urdfs", "ids": [3]},
                                              {"kind": "primitive", "shape": "box", "size": [0.03, 0.05, 0.08]}],
                    "max_stable_poses": 2},
        "sampling": {"num_grasps": 12},
        "analytic": {"robust": {"num_samples": 2}, "gfo": {"noise": {"num_samples": 8}}},
        "physics_labels": {"enabled": False},
        "camera": {"width": 160, "height": 120, "fx": 131.25, "fy": 131.25, "views_per_pose": 1},
        "max_poses": 2, "image": {"crop_size": 24, "out_size": 16, "planar_tol_deg": 20.0},
        "cloud": {"num_points": 128}, "shard_size": 64})
    run_job(cfg, root, workers=1, progress=False)
    return root


def test_ceiling_on_a_dataset(dataset, tmp_path, capsys):
    c = ceiling(dataset)
    assert c.objects == 2 and c.grasps > 0 and 0 < c.positive_rate < 1
    assert 0.5 <= c.auc <= 1.0 and c.crops > 0 and c.grasps_top_down > 0
    assert ceiling(dataset) == c  # the fresh draw is seeded
    two = ceiling(dataset, draws=2)  # the first draw and another, averaged: the same grasps, another score
    assert (two.grasps, two.crops, two.positive_rate) == (c.grasps, c.crops, c.positive_rate)
    with pytest.raises(CeilingError, match="draws"):
        ceiling(dataset, draws=0)
    assert main([str(dataset), "--json", str(tmp_path / "c.json")]) == 0
    assert "ceiling ROC-AUC" in capsys.readouterr().out
    assert json.loads((tmp_path / "c.json").read_text())["grasps"] == c.grasps


def test_bad_input(dataset, tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty")]) == 2
    assert "config.yaml: not found" in capsys.readouterr().err
    fixed = tmp_path / "fixed"
    (fixed / "objects").mkdir(parents=True)
    cfg = yaml.safe_load((dataset / "config.yaml").read_text())
    cfg["objects"]["density"] = 500.0
    (fixed / "config.yaml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(CeilingError, match="hides nothing"):
        ceiling(fixed)
    odd = tmp_path / "odd"
    (odd / "objects").mkdir(parents=True)
    (odd / "config.yaml").write_text((dataset / "config.yaml").read_text())
    (odd / "objects" / "obj_x.npz").write_bytes(b"")
    with pytest.raises(CeilingError, match="not an object file name"):
        ceiling(odd)
