"""Cross-entropy method: refine candidates of a black-box score by refitting a Gaussian mixture to the elite.

Dex-Net 2.1's cross-entropy grasping policy, as a small pure-numpy unit: score the seeds, keep the best
``elite_frac``, fit a ``num_components`` Gaussian mixture (EM, full covariances, ``reg_covar`` on the diagonal)
to them, draw ``num_samples`` new candidates, repeat ``num_iters`` times. Features are standardised by the
seeds' spread before fitting, so one ``reg_covar`` suits features of any unit (pixels, metres, cos/sin).
Every evaluated candidate is returned, so the best score never gets worse than the seeds' best.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["CEMConfig", "CEMResult", "GaussianMixture", "fit_gmm", "sample_gmm", "cem_maximize"]


@dataclass(frozen=True)
class CEMConfig:
    """Cross-entropy refinement settings (defaults close to Dex-Net 2.1's).

    Attributes:
        num_iters: Refit-and-resample rounds.
        num_samples: Candidates drawn per round.
        elite_frac: Fraction of the scored candidates (of the last round, seeds in round 0) that are refitted.
        num_components: Mixture components (1: a single Gaussian); capped by the elite count.
        reg_covar: Added to the covariance diagonal, in units of the seeds' standard deviation squared.
        em_iters: EM iterations per fit.
    """

    num_iters: int = 3
    num_samples: int = 50
    elite_frac: float = 0.25
    num_components: int = 3
    reg_covar: float = 0.01
    em_iters: int = 10

    def __post_init__(self) -> None:
        if self.num_iters < 0 or self.num_samples < 1 or self.num_components < 1 or self.em_iters < 1:
            raise ValueError(f"CEMConfig: counts must be positive, got {self}")
        if not 0 < self.elite_frac <= 1 or self.reg_covar < 0:
            raise ValueError(f"CEMConfig: need 0 < elite_frac <= 1 and reg_covar >= 0, got {self}")


@dataclass(frozen=True)
class GaussianMixture:
    """weights (C,), means (C, D), covariances (C, D, D)."""

    weights: np.ndarray
    means: np.ndarray
    covs: np.ndarray


@dataclass(frozen=True)
class CEMResult:
    """Every candidate CEM evaluated.

    Attributes:
        samples: (M, D) features (the seeds first).
        scores: (M,) scores (NaN where the score function could not score).
        iteration: (M,) round that produced each sample (0 = seeds).
        best_per_iter: (num_iters + 1,) best finite score so far after each round (-inf if none).
    """

    samples: np.ndarray
    scores: np.ndarray
    iteration: np.ndarray
    best_per_iter: np.ndarray


def _log_gauss(x: np.ndarray, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """(N, C) log densities of C Gaussians N(means[c], covs[c]) at (N, D) points (batched Cholesky)."""
    d = x.shape[1]
    chol = np.linalg.cholesky(covs)  # (C, D, D)
    diff = x[None, :, :] - means[:, None, :]  # (C, N, D)
    z = np.linalg.solve(chol, diff.transpose(0, 2, 1))  # (C, D, N)
    logdet = np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)  # (C,)
    return (-0.5 * (z * z).sum(axis=1) - logdet[:, None] - 0.5 * d * np.log(2 * np.pi)).T


def fit_gmm(x: np.ndarray, num_components: int, rng: np.random.Generator, *, reg_covar: float = 1e-2,
            em_iters: int = 10) -> GaussianMixture:
    """Fit a full-covariance Gaussian mixture by EM (k-means++ seeding).

    Args:
        x: (N, D) points (N >= 1).
        num_components: Components, capped at N.
        rng: Random generator (initial means).
        reg_covar: Added to every covariance diagonal.
        em_iters: EM iterations.
    """
    x = np.asarray(x, dtype=float)
    n, d = x.shape
    c = max(1, min(num_components, n))
    reg = reg_covar * np.eye(d)
    if c == 1:
        cov = np.cov(x, rowvar=False).reshape(d, d) if n > 1 else np.zeros((d, d))
        return GaussianMixture(np.ones(1), x.mean(axis=0, keepdims=True), (cov + reg)[None])
    # k-means++ seeding, then hard-assignment covariances as the EM start
    means = np.empty((c, d))
    means[0] = x[rng.integers(n)]
    d2 = np.sum((x - means[0]) ** 2, axis=1)
    for k in range(1, c):
        p = d2 / d2.sum() if d2.sum() > 0 else np.full(n, 1.0 / n)
        means[k] = x[rng.choice(n, p=p)]
        d2 = np.minimum(d2, np.sum((x - means[k]) ** 2, axis=1))
    label = np.argmin(((x[:, None, :] - means[None]) ** 2).sum(axis=2), axis=1)
    covs = np.empty((c, d, d))
    weights = np.empty(c)
    for k in range(c):
        xk = x[label == k]
        weights[k] = max(len(xk), 1) / n
        covs[k] = (np.cov(xk, rowvar=False).reshape(d, d) if len(xk) > 1 else np.zeros((d, d))) + reg
    weights /= weights.sum()
    for _ in range(em_iters):
        logp = np.log(weights)[None, :] + _log_gauss(x, means, covs)
        logp -= logp.max(axis=1, keepdims=True)
        resp = np.exp(logp)
        resp /= resp.sum(axis=1, keepdims=True)
        nk = resp.sum(axis=0) + 1e-12
        weights = nk / n
        means = (resp.T @ x) / nk[:, None]
        diff = x[None, :, :] - means[:, None, :]  # (C, N, D)
        covs = np.einsum("nc,cni,cnj->cij", resp, diff, diff) / nk[:, None, None] + reg
    return GaussianMixture(weights, means, covs)


def sample_gmm(gmm: GaussianMixture, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, D) samples of a Gaussian mixture."""
    comp = rng.choice(len(gmm.weights), size=n, p=gmm.weights / gmm.weights.sum())
    z = rng.standard_normal((n, gmm.means.shape[1]))
    chol = np.linalg.cholesky(gmm.covs)
    return gmm.means[comp] + np.einsum("nij,nj->ni", chol[comp], z)


def cem_maximize(score_fn: Callable[[np.ndarray], np.ndarray], seeds: np.ndarray, rng: np.random.Generator,
                 cfg: CEMConfig = CEMConfig(), *, seed_scores: np.ndarray | None = None,
                 project: Callable[[np.ndarray], np.ndarray] | None = None) -> CEMResult:
    """Maximise ``score_fn`` by the cross-entropy method, starting from ``seeds``.

    Args:
        score_fn: (M, D) features -> (M,) scores (higher is better; NaN = infeasible, never elite).
        seeds: (N, D) initial candidates.
        rng: Random generator.
        cfg: CEM settings.
        seed_scores: (N,) scores of the seeds if already known (saves one call).
        project: Maps drawn (M, D) features onto the feasible set (e.g. clip, renormalise) before scoring.

    Returns:
        All evaluated candidates with their scores.
    """
    seeds = np.asarray(seeds, dtype=float)
    scores = np.asarray(score_fn(seeds) if seed_scores is None else seed_scores, dtype=float)
    if scores.shape != (len(seeds),):
        raise ValueError(f"score_fn: expected ({len(seeds)},) scores, got shape {scores.shape}")
    samples, all_scores, iters = [seeds], [scores], [np.zeros(len(seeds), dtype=int)]
    finite = np.where(np.isfinite(scores), scores, -np.inf)
    best = [float(finite.max()) if len(finite) else -np.inf]
    mu = seeds.mean(axis=0) if len(seeds) else np.zeros(seeds.shape[1])
    sd = seeds.std(axis=0) if len(seeds) > 1 else np.ones(seeds.shape[1])
    sd = np.where(sd > 1e-9, sd, 1.0)
    cur_x, cur_s = seeds, finite
    for it in range(1, cfg.num_iters + 1):
        ok = np.isfinite(cur_s)
        n_elite = int(np.ceil(cfg.elite_frac * ok.sum()))
        if n_elite < 1:
            best.append(best[-1])
            continue
        elite = cur_x[np.argsort(-cur_s, kind="stable")[:n_elite]]
        gmm = fit_gmm((elite - mu) / sd, cfg.num_components, rng, reg_covar=cfg.reg_covar, em_iters=cfg.em_iters)
        x = sample_gmm(gmm, cfg.num_samples, rng) * sd + mu
        if project is not None:
            x = project(x)
        s = np.asarray(score_fn(x), dtype=float)
        samples.append(x)
        all_scores.append(s)
        iters.append(np.full(len(x), it))
        cur_x, cur_s = x, np.where(np.isfinite(s), s, -np.inf)
        best.append(max(best[-1], float(cur_s.max())))
    return CEMResult(samples=np.concatenate(samples), scores=np.concatenate(all_scores),
                     iteration=np.concatenate(iters), best_per_iter=np.array(best))
