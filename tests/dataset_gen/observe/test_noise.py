"""Sensor noise models: the per-image gamma factor, GIGA's dex noise, structured-light triangulation, presets."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np
import pytest
from scipy import ndimage

from dataset_gen.config import ConfigError, from_dict, to_dict
from dataset_gen.observe.noise import (
    NOISE_PRESETS,
    NoiseConfig,
    TriangulationConfig,
    apply_depth_noise,
    bilinear_grid_field,
    make_noise,
    pick_noise,
    projector_shadow,
    quantize_disparity,
)
from dataset_gen.observe.viewpoints import RenderError

PRIMESENSE_TRI = TriangulationConfig()  # f b = 525 px x 0.075 m = 39.375 px m, 1/8 px disparity steps


def scene() -> np.ndarray:
    """96 x 128: a tilted plane 0.8-0.88 m, a box top at 0.7 m, a missing strip and one NaN."""
    v, u = np.mgrid[0:96, 0:128]
    d = (0.8 + 0.0005 * u + 0.0002 * v).astype(np.float32)
    d[30:60, 40:90] = 0.7
    d[:, :5] = 0.0
    d[10, 100] = np.nan
    return d


def step_scene() -> np.ndarray:
    """20 x 200: background 0.8 m, a foreground bar at 0.7 m in columns 100-139."""
    d = np.full((20, 200), 0.8, dtype=np.float32)
    d[:, 100:140] = 0.7
    return d


# --- what did not change ---------------------------------------------------------------------------------------


def test_configs_without_gamma_give_the_bytes_of_before():
    """Pinned from the code before this change (per-pixel gamma, no presets): the noise of policy_pretrained.yaml,
    of the clutter-planning tests' Primesense model and clean depth draw the same numbers in the same order."""
    pins = {
        "62ba9736ca4b29d8a9b63ab083b4b745b1e3ea8c132658c56256126835aaa164": NoiseConfig(),
        "8ab370176ac7e1177f978126c3699db0a63ee62b4457befbd2e494fcc891eea1":
            NoiseConfig(gaussian_sigma=0.001, edge_dropout_prob=0.3, dropout_prob=0.005),
        "0ddfb25de3703dda1d05b55984eaf8c32d15a4922e235018d9dfcd7ebb89b445":
            NoiseConfig(gaussian_sigma=0.0015, gaussian_corr_length=4.0, dropout_prob=0.01, edge_dropout_prob=0.3),
    }
    for digest, cfg in pins.items():
        out = apply_depth_noise(scene(), cfg, np.random.default_rng(7))
        assert hashlib.sha256(out.tobytes()).hexdigest() == digest, cfg


# --- gamma: one factor per image -------------------------------------------------------------------------------


def test_gamma_factor_is_one_per_image_with_mean_1_and_variance_1_over_k():
    k, n = 1000.0, 4000
    d = scene()
    valid = np.isfinite(d) & (d > 0)
    rng = np.random.default_rng(0)
    factors = np.empty(n)
    for i in range(n):
        ratio = apply_depth_noise(d, NoiseConfig(gamma_shape=k), rng)[valid] / d[valid]
        assert np.ptp(ratio) < 1e-6  # the same factor on every pixel (float32 rounding only)
        factors[i] = ratio.mean()
    assert factors.mean() == pytest.approx(1.0, abs=4 * np.sqrt(1 / k / n))
    assert factors.var() == pytest.approx(1 / k, rel=0.1)  # 1/k = 0.001; the estimate's rel. s.e. is 2.2 %


def test_gamma_factor_is_the_one_draw_giga_makes():
    out = apply_depth_noise(step_scene(), NoiseConfig(gamma_shape=1000.0), np.random.default_rng(3))
    g = np.random.default_rng(3).gamma(1000, 0.001)  # GIGA: np.random.gamma(gamma_shape=1000, gamma_scale=0.001)
    np.testing.assert_array_equal(out, (step_scene().astype(np.float64) * g).astype(np.float32))


# --- GIGA's dex noise ------------------------------------------------------------------------------------------


def giga_apply_dex_noise(img: np.ndarray, rng: np.random.Generator, gamma_shape=1000, gamma_scale=0.001,
                         gp_sigma=0.005, gp_scale=4.0, gp_rate=0.5) -> np.ndarray:
    """GIGA's src/vgn/utils/misc.py::apply_dex_noise, np.random replaced by ``rng`` and skimage's
    resize(order=1, anti_aliasing=False, mode="constant") by the scipy call it makes."""
    img = img * rng.gamma(gamma_shape, gamma_scale)
    if rng.random() < gp_rate:
        h, w = img.shape[:2]
        gp_noise = rng.standard_normal((int(h / gp_scale), int(w / gp_scale))) * gp_sigma
        zoom = (h / gp_noise.shape[0], w / gp_noise.shape[1])
        img = img + ndimage.zoom(gp_noise, zoom, order=1, mode="grid-constant", cval=0.0, grid_mode=True)
    return img


@pytest.mark.parametrize("shape", [(48, 64), (386, 516)])
def test_giga_dex_matches_gigas_apply_dex_noise(shape):
    img = np.random.default_rng(1).uniform(0.5, 0.9, shape)
    applied = 0
    for seed in range(6 if shape[0] < 100 else 2):
        ours = apply_depth_noise(img, make_noise("giga_dex"), np.random.default_rng(seed))
        ref = giga_apply_dex_noise(img, np.random.default_rng(seed))
        np.testing.assert_allclose(ours, ref.astype(np.float32), rtol=0, atol=1e-7)
        applied += not np.allclose(ours / img, (ours / img).mean(), atol=1e-6)
    assert 0 < applied < (6 if shape[0] < 100 else 3)  # both branches of the coin were exercised (48 x 64)


def test_bilinear_grid_field_by_hand():
    """2 x 2 nodes to 8 x 8: output pixel i sits at x = (i + 0.5) / 4 - 0.5 of the grid, zeros outside."""

    class Fixed:
        def standard_normal(self, shape):
            return np.array([[1.0, 3.0], [5.0, 7.0]])

    f = bilinear_grid_field((8, 8), 4.0, 0.01, Fixed())
    # row 0 / col 0: x = -0.375 -> 0.625 of node 0 (and 0.375 of the zero beyond the border)
    assert f[0, 0] == pytest.approx(0.01 * 0.625 * 0.625 * 1.0)
    # row 3, col 3: x = 0.375 -> 0.625 node 0 + 0.375 node 1 on both axes
    w = np.array([0.625, 0.375])
    assert f[3, 3] == pytest.approx(0.01 * w @ np.array([[1.0, 3.0], [5.0, 7.0]]) @ w)
    # row 4, col 7: x = 0.625 and 1.375 -> (0.375, 0.625) and (0, 0.625 of node 1)
    assert f[4, 7] == pytest.approx(0.01 * np.array([0.375, 0.625]) @ np.array([[1.0, 3.0], [5.0, 7.0]])
                                    @ np.array([0.0, 0.625]))


def test_dex_gaussian_is_applied_in_about_half_of_the_images():
    d = np.full((16, 16), 0.7)
    rng = np.random.default_rng(11)
    n = 1000
    with_gaussian = 0
    for _ in range(n):
        ratio = apply_depth_noise(d, make_noise("giga_dex"), rng) / 0.7
        with_gaussian += np.ptp(ratio) > 1e-4  # the gamma factor alone scales every pixel alike
    assert with_gaussian / n == pytest.approx(0.5, abs=4 * np.sqrt(0.25 / n))


def test_gaussian_prob_zero_and_one():
    d = np.full((32, 32), 0.7)
    never = apply_depth_noise(d, NoiseConfig(gaussian_sigma=0.005, gaussian_prob=0.0), np.random.default_rng(0))
    assert np.array_equal(never, d.astype(np.float32))
    assert not NoiseConfig(gaussian_sigma=0.005, gaussian_prob=0.0).enabled


# --- structured light: quantisation and projector shadows -----------------------------------------------------


def test_disparity_quantisation_by_hand():
    """Levels z_n = f b / (n / 8) = 315 / n m: 0.7 m is n = 450, its neighbours n = 449 and 451."""
    z = np.array([[0.7, 0.7007, 0.7008, 0.6992, 1.0, 1.0016, 0.0]])
    q = quantize_disparity(z, PRIMESENSE_TRI)
    # the disparity midpoint between n = 450 and 449 is z = 315 / 449.5 = 0.700779
    np.testing.assert_allclose(q[0], [0.7, 0.7, 315 / 449, 315 / 451, 1.0, 315 / 314, 0.0], rtol=0, atol=1e-12)
    assert 315 / 449 - 0.7 == pytest.approx(1.559e-3, abs=1e-6)  # ~1.56 mm steps at 0.7 m
    assert PRIMESENSE_TRI.depth_step(0.7) == pytest.approx(0.49 * 0.125 / 39.375)  # 1.556 mm, first order


def test_structured_light_steps_are_1_to_2_mm_at_0_7_m_and_grow_with_z_squared():
    quiet = make_noise("structured_light", gaussian_sigma=0.0, dropout_prob=0.0, edge_dropout_prob=0.0)
    ramp = np.linspace(0.65, 1.05, 40001)[None, :]
    out = apply_depth_noise(ramp, quiet, np.random.default_rng(0)).astype(np.float64)[0]
    levels = np.unique(out)
    steps = np.diff(levels)
    at = levels[:-1]
    step_07 = steps[np.argmin(np.abs(at - 0.7))]
    step_10 = steps[np.argmin(np.abs(at - 1.0))]
    assert 1e-3 <= step_07 <= 2e-3
    assert step_10 / step_07 == pytest.approx((1.0 / 0.7) ** 2, rel=0.02)
    assert np.max(np.abs(out - ramp[0])) <= 0.5 * steps.max() + 1e-6  # rounding to the nearest level


def test_projector_shadow_beside_the_foreground_edge_by_hand():
    """Disparities 39.375 / 0.7 = 56.25 and / 0.8 = 49.22 px: the shadow is 7.03 px wide. Projector on the right:
    background column u is hidden when u - 49.22 > 100 - 56.25, i.e. u = 93 ... 99."""
    d = step_scene()
    s = projector_shadow(d, PRIMESENSE_TRI)
    assert np.array_equal(np.flatnonzero(s[0]), np.arange(93, 100)) and (s == s[0]).all()
    left = projector_shadow(d, TriangulationConfig(projector_side="left"))
    assert np.array_equal(np.flatnonzero(left[0]), np.arange(140, 147))  # u + 49.22 < 139 + 56.25
    holes = d.copy()
    holes[:, 100:140] = 0.0  # missing pixels cast no shadow
    assert not projector_shadow(holes, PRIMESENSE_TRI).any()


def test_structured_light_preset_drops_the_shadow_and_keeps_the_bar():
    out = apply_depth_noise(step_scene(), make_noise("structured_light"), np.random.default_rng(2))
    assert (out[:, 93:100] == 0).all()
    inner = out[:, 105:135]
    assert (inner > 0).mean() > 0.95 and np.abs(inner[inner > 0] - 0.7).max() < 0.01


def test_industrial_dropout_fraction_and_low_noise():
    d = np.full((300, 300), 0.7)
    ind = make_noise("industrial")
    out = apply_depth_noise(d, ind, np.random.default_rng(5)).astype(np.float64)
    p = ind.dropout_prob
    assert (out == 0).mean() == pytest.approx(p, abs=4 * np.sqrt(p * (1 - p) / d.size))
    rms = np.sqrt(np.mean((out[out > 0] - 0.7) ** 2))
    assert rms == pytest.approx(ind.gaussian_sigma, rel=0.05)
    sl = apply_depth_noise(d, make_noise("structured_light"), np.random.default_rng(5)).astype(np.float64)
    assert np.sqrt(np.mean((sl[sl > 0] - 0.7) ** 2)) > 3 * rms
    assert ind.gaussian_sigma <= 0.25 * make_noise("structured_light").gaussian_sigma


# --- presets and configs ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Holder:
    noise: NoiseConfig = field(default_factory=NoiseConfig)


def test_presets_resolve_from_config_values():
    assert set(NOISE_PRESETS) >= {"clean", "giga_dex", "structured_light", "industrial"}
    assert from_dict(Holder, {"noise": "giga_dex"}).noise == NOISE_PRESETS["giga_dex"]
    assert from_dict(Holder, {"noise": "structured_light"}).noise.triangulation == PRIMESENSE_TRI
    got = from_dict(Holder, {"noise": {"preset": "industrial", "dropout_prob": 0.02}}).noise
    assert got.dropout_prob == 0.02 and got.gaussian_sigma == NOISE_PRESETS["industrial"].gaussian_sigma
    nested = from_dict(Holder, {"noise": {"preset": "structured_light", "triangulation": {"disparity_step": 0.25}}})
    assert nested.noise.triangulation == TriangulationConfig(disparity_step=0.25)  # the rest kept from the preset
    plain = from_dict(Holder, {"noise": {"gaussian_sigma": 0.002, "triangulation": {"shadow": False}}}).noise
    assert plain == NoiseConfig(gaussian_sigma=0.002, triangulation=TriangulationConfig(shadow=False))
    for name, cfg in NOISE_PRESETS.items():  # the saved (plain) form reads back as the preset
        assert from_dict(Holder, {"noise": to_dict(cfg)}).noise == cfg, name
    g = NOISE_PRESETS["giga_dex"]
    assert (g.gamma_shape, g.gaussian_sigma, g.gaussian_corr_length, g.gaussian_prob, g.gaussian_grid) == (
        1000.0, 0.005, 4.0, 0.5, "bilinear")


def test_bad_noise_config_values_name_the_field():
    with pytest.raises(ConfigError, match=r"x\.yaml\.noise: unknown noise preset 'kinect'.*structured_light"):
        from_dict(Holder, {"noise": "kinect"}, where="x.yaml")
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['bogus'\]"):
        from_dict(Holder, {"noise": {"preset": "industrial", "bogus": 1}})
    with pytest.raises(ConfigError, match="noise: expected a noise preset name"):
        from_dict(Holder, {"noise": 5})
    with pytest.raises(ConfigError, match="gaussian_prob"):
        make_noise("giga_dex", gaussian_prob=1.5)
    with pytest.raises(ConfigError, match="gaussian_grid"):
        from_dict(Holder, {"noise": {"gaussian_grid": "nearest"}})
    with pytest.raises(RenderError, match="focal_baseline"):
        TriangulationConfig(focal_baseline=0.0)
    with pytest.raises(RenderError, match="disparity_step"):
        TriangulationConfig(disparity_step=-1.0)


@pytest.mark.parametrize("preset", sorted(NOISE_PRESETS))
def test_seeded_presets_are_bit_identical(preset):
    cfg = NOISE_PRESETS[preset]
    a = apply_depth_noise(scene(), cfg, np.random.default_rng(9))
    b = apply_depth_noise(scene(), cfg, np.random.default_rng(9))
    assert a.tobytes() == b.tobytes() and a.dtype == np.float32
    assert not np.isnan(a).any() and a[10, 100] == 0 and (a[:, :5] == 0).all()  # missing stays 0
    if preset != "clean":
        c = apply_depth_noise(scene(), cfg, np.random.default_rng(10))
        assert c.tobytes() != a.tobytes()


def test_a_dataset_made_before_the_new_noise_and_camera_fields_still_counts_as_its_config():
    """The tiny dataset's manifest hash from before ``gaussian_prob``, ``gaussian_grid``, ``triangulation`` and
    ``skew`` existed (the config without them) is one the pipeline accepts (``LEGACY_DEFAULTS``)."""
    from pathlib import Path

    from dataset_gen.config import config_hash, load_yaml
    from dataset_gen.job.pipeline import DatasetConfig, accepted_hashes

    cfg = from_dict(DatasetConfig, load_yaml(Path(__file__).parents[3] / "configs/dataset/tiny.yaml"))
    old = to_dict(cfg)
    for key in ("gaussian_prob", "gaussian_grid", "triangulation"):
        del old["noise"][key]
    del old["camera"]["skew"]
    assert old["scenes"]["count"] == 0  # then the manifest's hash is the hash of everything but ``scenes``
    before = config_hash({k: v for k, v in old.items() if k != "scenes"})
    accepted = [h[0] for h in accepted_hashes(cfg)]
    assert before in accepted and before != accepted[0]


# ------------------------------------------------------------------------------------------------ sensor mixtures
def test_pick_noise_draws_nothing_without_a_mixture_and_each_model_of_one():
    rng = np.random.default_rng(3)
    state = rng.bit_generator.state
    clean = NOISE_PRESETS["clean"]
    assert pick_noise(clean, (), rng) is clean and rng.bit_generator.state == state  # no draw: old datasets unchanged
    mix = tuple(NOISE_PRESETS[k] for k in ("structured_light", "industrial", "giga_dex"))
    picks = [pick_noise(clean, mix, rng) for _ in range(300)]
    counts = [sum(p is m for p in picks) for m in mix]
    assert sum(counts) == 300 and min(counts) > 70  # uniform: 100 each expected
    again = np.random.default_rng(3)
    assert [pick_noise(clean, mix, again) for _ in range(300)] == picks  # the same stream, the same choices


def test_dataset_noise_mix_is_typed_from_presets_and_excludes_a_second_noise():
    from dataset_gen.job.config import DatasetConfig

    cfg = from_dict(DatasetConfig, {"noise_mix": ["structured_light", {"preset": "industrial", "dropout_prob": 0.02}]})
    assert cfg.noise_mix[0] == NOISE_PRESETS["structured_light"] and cfg.noise_mix[1].dropout_prob == 0.02
    assert from_dict(DatasetConfig, {}).noise_mix == ()
    with pytest.raises(ConfigError, match="noise must be left clean"):
        from_dict(DatasetConfig, {"noise": "giga_dex", "noise_mix": ["industrial"]})
    with pytest.raises(ConfigError, match="unknown noise preset 'kinect'"):
        from_dict(DatasetConfig, {"noise_mix": ["kinect"]})


def test_render_view_applies_the_drawn_model_of_the_mixture():
    import trimesh

    from dataset_gen.job.config import DatasetConfig
    from dataset_gen.job.render_stage import render_view
    from dataset_gen.observe.render import OBJECT_ID_START, render_depth

    cfg = from_dict(DatasetConfig, {"noise_mix": ["structured_light", "industrial", "giga_dex"],
                                    "camera": {"width": 64, "height": 48, "fx": 60.0, "fy": 60.0}})
    box = trimesh.creation.box((0.05, 0.05, 0.05))
    box.apply_translation((0.0, 0.0, 0.025))
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down from 0.6 m
    T[2, 3] = 0.6
    for seed in range(6):
        _, noisy, _ = render_view(cfg, box, T, np.random.default_rng(seed))
        rng = np.random.default_rng(seed)
        camera = cfg.camera.camera(T)
        clean, _ = render_depth([(box, OBJECT_ID_START)], camera)
        model = pick_noise(cfg.noise, cfg.noise_mix, rng)
        assert np.array_equal(noisy, apply_depth_noise(clean, model, rng))
