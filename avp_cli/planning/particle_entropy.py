"""The paper's criterion (eq. 5, 12) on a particle belief, the sampling-based peer of section II.

For each candidate viewpoint a the predicted detection probability of each feature is
Σ_i w_i P(f | q_i, c_i, a), the estimated observation Ô(a) holds the features with probability ≥ 0.5, the
estimated posterior (eq. 5) reweights the particles by Π_{f ∈ Ô(a)} P(f | q_i, a), and its entropy (the
weighted-covariance bound of eq. 12, or a Parzen estimate) is the score.

On the numba backend (the estimator's `backend`) the detection probabilities of every particle
(`kernels.information.sample_probabilities`), the estimated observation and its log-likelihood, the moments and
the Parzen sums are compiled (`avp_cli.kernels.particles`); they agree with this numpy reference to rounding.
"""

from __future__ import annotations

import numpy as np

from avp_cli.core.arrays import logsumexp
from avp_cli.core.entropy import gaussian_entropy, mixed_state_entropy
from avp_cli.core.particle_stats import parzen_entropy, weighted_moments
from avp_cli.filtering.estimators.particles import CRITERIA as BOUNDS
from avp_cli.filtering.estimators.particles import parzen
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
        if getattr(estimator, "backend", "numpy") == "numba":
            return self._compiled(estimator)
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

    def _compiled(self, estimator: ParticleView) -> tuple[np.ndarray, np.ndarray]:
        """`estimated` with the compiled kernels (the same operations, see the module docstring)."""
        from avp_cli.kernels import particles as kp
        from avp_cli.planning.mutual_information import sample_probabilities

        x, lw = np.ascontiguousarray(estimator.particles), np.ascontiguousarray(estimator.log_weights)
        (n_c, n_p), dim = lw.shape, x.shape[-1]
        classes = np.repeat(np.arange(n_c), n_p)
        prob = sample_probabilities(estimator.table, classes, x.reshape(n_c * n_p, dim), "numba")
        detected, loglik = kp.estimated_observation(prob.reshape(n_c, n_p, *prob.shape[1:]), lw)
        post = lw[None] + loglik  # (V, C, N)
        if self.name == "merged_upper_bound":
            mass, _, cov = kp.point_moments(post, x, estimator.periodic)
            return mixed_state_entropy(mass, gaussian_entropy(cov)), detected
        mass = logsumexp(post, axis=-1)  # (V, C)
        h = np.empty(mass.shape)
        for c in range(n_c):  # a loop over classes (few)
            idx, base = estimator.kde_indices(c)
            bw = estimator.kde_bandwidth(c, idx.size)
            h[:, c] = parzen(x[c][idx], base[None] + loglik[:, c, idx], bw, estimator.periodic, "numba")
        return mixed_state_entropy(mass, h), detected

    def scores(self, estimator: ParticleView, rng: np.random.Generator | None = None) -> np.ndarray:
        return self.estimated(estimator)[0]
