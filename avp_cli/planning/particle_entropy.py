"""The paper's criterion (eq. 5, 12) on a particle belief, the sampling-based peer of section II.

For each candidate viewpoint a the predicted detection probability of each feature is
Σ_i w_i P(f | q_i, c_i, a), the estimated observation Ô(a) holds the features with probability ≥ 0.5, the
estimated posterior (eq. 5) reweights the particles by Π_{f ∈ Ô(a)} P(f | q_i, a), and its entropy (the
weighted-covariance bound of eq. 12, or a Parzen estimate) is the score.
"""

from __future__ import annotations

import numpy as np

from avp_cli.core.arrays import logsumexp
from avp_cli.core.entropy import gaussian_entropy, mixed_state_entropy
from avp_cli.core.particle_stats import parzen_entropy, weighted_moments
from avp_cli.filtering.estimators.particles import CRITERIA as BOUNDS
from avp_cli.models.likelihood import feature_probabilities
from avp_cli.planning.base import Criterion, ParticleView

__all__ = ["BOUNDS", "ParticleEntropyCriterion"]  # BOUNDS: those the estimator's own `entropy()` reports


class ParticleEntropyCriterion(Criterion):
    """The paper's score (eq. 5, 12) on a `ParticleEstimator`.

    Args:
        bound: "merged_upper_bound" (eq. 12 on each class's weighted covariance: cheap) or "parzen"
            (resubstitution kernel density estimate of −E[log p] on the estimator's KDE points, bandwidth
            from the current belief, shared by all candidates).
    """

    def __init__(self, bound: str = "merged_upper_bound"):
        if bound not in BOUNDS:
            raise ValueError(f"unknown particle entropy bound {bound!r}; known: {', '.join(BOUNDS)}")
        self.name = bound

    def estimated(self, estimator: ParticleView) -> tuple[np.ndarray, np.ndarray]:
        """(entropy (V,) of each candidate's estimated posterior, estimated observations (V, F))."""
        table, x, lw = estimator.table, estimator.particles, estimator.log_weights
        n_c = lw.shape[0]
        prob = np.stack([feature_probabilities(table, c, x[c]) for c in range(n_c)])  # (C, N, V, F)
        detected = np.einsum("cn,cnvf->vf", np.exp(lw), prob) >= 0.5
        loglik = np.einsum("cnvf,vf->vcn", np.log(prob), detected.astype(float))  # (V, C, N)
        post = lw[None] + loglik
        mass = logsumexp(post, axis=-1)  # (V, C)
        if self.name == "merged_upper_bound":
            h = gaussian_entropy(weighted_moments(post, x[None], estimator.periodic)[2])  # (V, C)
        else:
            h = np.empty(mass.shape)
            for c in range(n_c):  # a loop over classes (few)
                idx, base = estimator.kde_indices(c)
                bw = estimator.kde_bandwidth(c, idx.size)
                h[:, c] = parzen_entropy(x[c][idx], base[None] + loglik[:, c, idx], bw, estimator.periodic)
        return mixed_state_entropy(mass, h), detected

    def scores(self, estimator: ParticleView, rng: np.random.Generator | None = None) -> np.ndarray:
        return self.estimated(estimator)[0]
