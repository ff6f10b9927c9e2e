"""Differential entropy of Gaussian mixtures (eq. 10–12) and its bounds, in nats, on the normalized mixture.

`batched_*` functions take log-weights (..., K), means (..., K, D), covariances (..., K, D, D) and a
periodic mask (D,), so the planner can score all candidate posteriors at once; the public
one-mixture functions wrap them.
"""

from __future__ import annotations

import numpy as np

from avp_cli.core.arrays import LOG_2PI, log_gaussian_overlap, logsumexp, merged_moments
from avp_cli.core.mixture import GaussianMixture

LOG_2PI_E = LOG_2PI + 1.0


def gaussian_entropy(cov: np.ndarray) -> np.ndarray:
    """Eq. 11: ½ log((2πe)^D |Σ|) for covariances (..., D, D) → (...)."""
    dim = cov.shape[-1]
    return 0.5 * (dim * LOG_2PI_E + np.linalg.slogdet(cov)[1])


def batched_merged_upper_bound(lw, m, c, periodic) -> np.ndarray:
    """Eq. 12 for one class: the entropy of the moment-matched (eq. 9) Gaussian, batched → (...)."""
    return gaussian_entropy(merged_moments(lw, m, c, periodic)[2])


def _normalized_weights(lw):
    lw = lw - logsumexp(lw, axis=-1, keepdims=True)
    return lw, np.where(np.isfinite(lw), np.exp(lw), 0.0)


def batched_huber_upper_bound(lw, m, c, periodic) -> np.ndarray:
    """Huber et al. (2008): Σ wᵢ(−log wᵢ + ½ log((2πe)^D |Σᵢ|)), batched → (...)."""
    lw, w = _normalized_weights(lw)
    with np.errstate(invalid="ignore"):  # 0 · inf of −inf-weight pads, masked
        terms = np.where(w > 0, w * (-lw + gaussian_entropy(c)), 0.0)
    return terms.sum(axis=-1)


def batched_huber_lower_bound(lw, m, c, periodic) -> np.ndarray:
    """Huber et al. (2008): −Σᵢ wᵢ log Σⱼ wⱼ N(μᵢ; μⱼ, Σᵢ + Σⱼ) (wrapped in periodic dims), batched → (...)."""
    lw, w = _normalized_weights(lw)
    overlap = log_gaussian_overlap(
        m[..., :, None, :],
        c[..., :, None, :, :],
        m[..., None, :, :],
        c[..., None, :, :, :],
        periodic,
    )  # (..., K, K)
    inner = logsumexp(overlap + lw[..., None, :], axis=-1)
    return -np.where(w > 0, w * inner, 0.0).sum(axis=-1)


def class_entropy(class_log_mass: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """H(class) in nats and the class probabilities from per-class log masses (..., C) → ((...), (..., C))."""
    p = np.exp(class_log_mass - logsumexp(class_log_mass, axis=-1, keepdims=True))
    with np.errstate(divide="ignore", invalid="ignore"):
        return -np.where(p > 0, p * np.log(p), 0.0).sum(axis=-1), p


def mixed_state_entropy(class_log_mass: np.ndarray, class_entropies: np.ndarray) -> np.ndarray:
    """Entropy (nats) of the mixed state class × pose: H(class) + Σ_c P(c)·h_c, batched → (...).

    Args: per-class log masses (..., C) (unnormalized) and pose entropies h_c (..., C) by any criterion.
    With one class this is the paper's eq. 12; with several, the chain rule of entropy — the class term and
    the P(c) weights reward telling the classes apart (the paper's plain sum over classes ignores them).
    """
    class_term, p = class_entropy(class_log_mass)
    return class_term + (p * class_entropies).sum(axis=-1)


def _unpack(gm: GaussianMixture):
    return gm.log_weights, gm.means, gm.covariances, gm.periodic


def merged_upper_bound(gm: GaussianMixture) -> float:
    """Eq. 11/12 for one class: entropy (nats) of the Gaussian with the mixture's mean and covariance (eq. 9)."""
    return float(batched_merged_upper_bound(*_unpack(gm)))


def huber_upper_bound(gm: GaussianMixture) -> float:
    """Huber et al. (2008) upper bound (nats): Σ wᵢ(−log wᵢ + ½ log((2πe)^D |Σᵢ|))."""
    return float(batched_huber_upper_bound(*_unpack(gm)))


def huber_lower_bound(gm: GaussianMixture) -> float:
    """Huber et al. (2008) lower bound (nats): −Σᵢ wᵢ log Σⱼ wⱼ N(μᵢ; μⱼ, Σᵢ + Σⱼ)."""
    return float(batched_huber_lower_bound(*_unpack(gm)))


def monte_carlo(gm: GaussianMixture, n: int, rng: np.random.Generator) -> float:
    """Monte Carlo estimate (nats) of −E[log p(x)] from n samples of the normalized mixture."""
    g = gm.normalized()
    return float(-np.mean(g.logpdf(g.sample(n, rng))))


#: Entropy criteria by name (the config's `planner.criterion`), batched form.
BATCHED_CRITERIA = {
    "merged_upper_bound": batched_merged_upper_bound,
    "huber_upper_bound": batched_huber_upper_bound,
    "huber_lower_bound": batched_huber_lower_bound,
}
