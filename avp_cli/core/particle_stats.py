"""Statistics of weighted point sets (particles, Monte Carlo samples) on ℝᵐ × Sⁿ.

Log-weights (..., N) need not be normalized; angles are the periodic dimensions of a mask (D,).
"""

from __future__ import annotations

import numpy as np

from avp_cli.core.arrays import LOG_2PI, inv_logdet, logsumexp, merged_moments


def weighted_moments(lw: np.ndarray, x: np.ndarray, periodic: np.ndarray):
    """Eq. 9 on weighted points: (total log-weight (...), mean (..., D), covariance (..., D, D)).

    Args: log-weights (..., N) (need not be normalized; −inf allowed), points (..., N, D) broadcastable
    against them. Periodic dims: the weighted circular mean is the reference, deviations are wrapped about
    it, and the mean is the reference plus the mean wrapped deviation (`avp_cli.core.arrays.merged_moments`).
    """
    x = np.broadcast_to(x, (*np.shape(lw), x.shape[-1]))
    return merged_moments(lw, x, None, periodic)


def effective_sample_size(lw: np.ndarray) -> np.ndarray:
    """(Σw)² / Σw² of log-weights (..., N) → (...)."""
    return np.exp(2.0 * logsumexp(lw, axis=-1) - logsumexp(2.0 * lw, axis=-1))


def systematic_indices(lw: np.ndarray, n: int, offset: float) -> np.ndarray:
    """Systematic resampling: n indices into log-weights (N,) at the points (offset + k)/n, offset ∈ [0, 1)."""
    w = np.exp(lw - logsumexp(lw))
    cdf = np.cumsum(w)
    cdf[-1] = 1.0
    return np.minimum(np.searchsorted(cdf, (offset + np.arange(n)) / n, side="right"), lw.size - 1)


def silverman_factor(n: int, dim: int) -> float:
    """Silverman's rule of thumb for a Gaussian kernel: h = (4 / (n (D + 2)))^(1/(D + 4)) (times the std)."""
    return float((4.0 / (max(n, 1) * (dim + 2))) ** (1.0 / (dim + 4)))


def regularized(cov: np.ndarray) -> np.ndarray:
    """cov with a tiny ridge so that a collapsed particle set still has a Cholesky factor."""
    dim = cov.shape[-1]
    ridge = 1e-12 * np.maximum(np.trace(cov, axis1=-2, axis2=-1)[..., None, None], 1e-12)
    return cov + ridge * np.eye(dim)


def kde_kernel_matrix(points: np.ndarray, sources: np.ndarray, bandwidth: np.ndarray, periodic) -> np.ndarray:
    """K[i, j] = N(points_i − sources_j; 0, bandwidth) (nearest 2π-copy in angles) → (M, J)."""
    inv, logdet = inv_logdet(regularized(bandwidth))
    dim = points.shape[-1]
    d = [points[:, j, None] - sources[None, :, j] for j in range(dim)]  # (M, J) planes
    for j in np.flatnonzero(periodic):
        d[j] = (d[j] + np.pi) % (2.0 * np.pi) - np.pi
    maha = sum(inv[i, i] * d[i] * d[i] for i in range(dim))
    maha = maha + sum(2.0 * inv[i, j] * d[i] * d[j] for i in range(dim) for j in range(i + 1, dim))
    return np.exp(-0.5 * maha - 0.5 * (dim * LOG_2PI + logdet))


def parzen_entropy(x: np.ndarray, lw: np.ndarray, bandwidth: np.ndarray, periodic: np.ndarray) -> np.ndarray:
    """Parzen (resubstitution) estimate of −E[log p] in nats of weighted points, batched over weight sets.

    h = −Σ_i w_i log p̂(x_i), p̂(x) = Σ_j w_j N(x − x_j; 0, bandwidth).

    Args: points (M, D); log-weights (..., M) (normalized here); bandwidth (D, D), shared by the batch.
    """
    k = kde_kernel_matrix(x, x, bandwidth, periodic)  # (M, M), symmetric
    w = np.exp(lw - logsumexp(lw, axis=-1, keepdims=True))
    dens = w @ k  # (..., M): p̂(x_i) = Σ_j w_j K[j, i]
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(w > 0, w * np.log(dens), 0.0)
    return -terms.sum(axis=-1)
