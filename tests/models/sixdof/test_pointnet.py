import numpy as np
import torch

from models.sixdof.pointnet import (
    PointNet2Backbone,
    PointNetConfig,
    SetAbstraction,
    ball_query,
    farthest_point_sampling,
    farthest_point_sampling_torch,
    gather_points,
)


def _fps_reference(x: np.ndarray, m: int) -> list[int]:
    """Brute force: each step recomputes, for every point, its distance to the whole chosen set."""
    chosen = [0]
    while len(chosen) < m:
        d = np.linalg.norm(x[:, None] - x[chosen][None], axis=-1).min(axis=1)
        chosen.append(int(np.argmax(d)))
    return chosen


def _ball_reference(x: np.ndarray, c: np.ndarray, r: float, k: int) -> np.ndarray:
    out = np.zeros((len(c), k), dtype=int)
    for i, ci in enumerate(c):
        inside = [j for j in range(len(x)) if np.sum((x[j] - ci) ** 2) <= r * r]
        if not inside:
            inside = [int(np.argmin(np.sum((x - ci) ** 2, axis=1)))]
        inside = inside[:k]
        out[i] = inside + [inside[0]] * (k - len(inside))
    return out


def test_fps_matches_brute_force(rng):
    x = rng.random((2, 300, 3)).astype(np.float32)
    idx = farthest_point_sampling(torch.from_numpy(x), 40).numpy()
    for b in range(2):
        assert idx[b].tolist() == _fps_reference(x[b].astype(np.float64), 40)
    assert len(set(idx[0].tolist())) == 40


def test_compiled_fps_equals_the_torch_loop_ties_repeats_and_both_dtypes():
    r = np.random.default_rng(11)
    for trial in range(40):
        n = int(r.integers(1, 1500))
        x = r.normal(size=(2, n, 3)) * r.uniform(1e-3, 1.0)
        if trial % 3 == 0:
            x = np.round(x, 1)  # equal distances and duplicate points
        m = int(r.integers(1, 2 * n + 2))  # m > N repeats index 0
        for dtype in (torch.float32, torch.float64):
            xt = torch.from_numpy(x).to(dtype)
            assert torch.equal(farthest_point_sampling(xt, m), farthest_point_sampling_torch(xt, m)), (trial, dtype)


def test_fps_with_non_finite_points_is_the_torch_loop():
    x = torch.randn(2, 10, 3, generator=torch.Generator().manual_seed(0))
    x[0, 3, 1] = float("nan")
    x[1, 5, 0] = float("inf")
    assert torch.equal(farthest_point_sampling(x, 6), farthest_point_sampling_torch(x, 6))


def test_fps_spreads_points_on_a_line():
    x = torch.linspace(0, 1, 101).reshape(1, 101, 1) * torch.tensor([1.0, 0.0, 0.0])
    idx = farthest_point_sampling(x, 3)[0].tolist()
    assert idx == [0, 100, 50]  # start, the far end, then the middle


def test_ball_query_matches_brute_force(rng):
    x = rng.random((2, 200, 3)).astype(np.float32)
    c = rng.random((2, 30, 3)).astype(np.float32) * 1.4 - 0.2  # some centres far from every point
    for r, k in ((0.15, 8), (0.3, 16), (0.05, 4)):
        got = ball_query(torch.from_numpy(x), torch.from_numpy(c), r, k).numpy()
        for b in range(2):
            assert np.array_equal(got[b], _ball_reference(x[b], c[b], r, k)), (r, k)


def test_gather_and_set_abstraction_shapes_and_translation_invariance(rng):
    torch.manual_seed(0)
    x = torch.from_numpy(rng.random((3, 128, 3)).astype(np.float32)) * 0.1
    f = torch.randn(3, 128, 5)
    assert torch.equal(gather_points(f, torch.tensor([[1, 2], [0, 0], [5, 7]]))[2, 1], f[2, 7])
    sa = SetAbstraction(32, 0.03, 8, 5, (16, 24))
    level = sa(x, f)
    assert level.xyz.shape == (3, 32, 3) and level.features.shape == (3, 32, 24)
    shifted = sa(x + torch.tensor([0.3, -0.2, 0.1]), f)  # only relative coordinates enter the grouped MLP
    assert torch.allclose(shifted.features, level.features, atol=1e-5)


def test_backbone_levels():
    net = PointNet2Backbone(PointNetConfig(npoints=(64, 16), radii=(0.02, 0.04), nsamples=(8, 8),
                                           mlps=((16,), (32, 48))))
    out = net(torch.rand(2, 256, 3) * 0.1)
    assert [lv.features.shape for lv in out] == [(2, 64, 16), (2, 16, 48)]
    assert net.out_features == 48
