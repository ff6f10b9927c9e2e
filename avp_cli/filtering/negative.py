"""Negative information: the Bayes update of a Gaussian-mixture belief by a *non*-detection.

A non-detection of feature f from viewpoint a multiplies the belief by

    1 − P(f | q, a) = (1 − fp) − g(q),    g(q) = Σ_l a_l N(q; m_l, S_l)

(g the likelihood's scaled mixture, `avp_cli.filtering.belief.FeatureLikelihood`; (d − fp)·ĝ in the training's
notation), a *difference* of mixtures: the exact posterior has signed weights. Per-component moment
matching replaces every belief component k by one Gaussian with the exact mass, mean and covariance of
N_k·(1 − P), in closed form from the pair products of eq. 8 with signed weights:

    mass  w_k ρ_k,   ρ_k = (1 − fp) − Σ_{l,s} α_kls,   α_kls = a_l N(m_l + 2πs; μ_k, Σ_k + S_l)
    mean  μ_k + δ̄_k,  δ̄_k = −Σ α_kls δ_kls / ρ_k,   δ_kls = Σ_k(Σ_k + S_l)⁻¹(m_l + 2πs − μ_k)
    cov   ((1 − fp)Σ_k − Σ α_kls (P_kl + δ_kls δ_klsᵀ)) / ρ_k − δ̄_k δ̄_kᵀ,   P_kl the product covariance (eq. 8)

in each component's frame, with the 2π copies of every pair (as `GaussianMixture.product`). So the class
masses — hence P(class | non-detection) — and every component's moments are those of the exact posterior,
the merged moments (eq. 9) and the paper's entropy bound (eq. 12) exact up to the truncated 2π copies; only
the shape inside each component is approximated (a component wider than the likelihood gets one Gaussian
where the exact posterior has a dip). `tests/filtering/test_negative_information.py` states that error in L1 against
a grid posterior. (A moment-preserving split of wide components before the product lowers the unreduced
error, but the reduction back to `filter.max_components` then merges the pieces coarsely and the reduced
belief comes out worse — 19 % against 2.6 % L1 on an octagon belief — so there is no split.)

The result is a proper density: ρ_k > 0 whenever 1 − P > 0 on the component's support, which holds for the
trained likelihoods (their peak is capped at d < 1). A component whose ρ_k falls below `MIN_MASS_RATIO`
(a likelihood at 1, or round-off) keeps its mean and covariance at that mass ratio, and a covariance that
round-off left indefinite is replaced by the component's own (neither is observed on trained likelihoods).

`avp_cli.filtering.backend.gmm_non_detection` runs every missed feature of a view with its reduction on a
`BeliefArrays`, on numpy (`avp_cli.filtering.update.non_detection`, the reference) or with the compiled kernel
`avp_cli.kernels.negative.gmm_non_detection`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from avp_cli.core.arrays import matmul, matvec, pair_evidence, symmetrize, wrap_point
from avp_cli.core.mixture import GaussianMixture
from avp_cli.filtering.belief import Belief, FeatureLikelihood

#: The smallest mass ratio ρ_k kept, as a share of (1 − fp); below it a component keeps its mean and covariance.
MIN_MASS_RATIO = 1e-9


def non_detection_moments(lw, m, c, floor, l_lw, l_m, l_c, periodic):
    """Moment-matched components × (1 − P), batched (see the module docstring).

    Args: belief components: log-weights (..., K), means (..., K, D), covariances (..., K, D, D) (−inf pads);
    the likelihood P = floor + Σ_l exp(l_lw) N(l_m, l_c): floor (...) or scalar, log-weights (..., L), means
    (..., L, D), covariances (..., L, D, D) (−inf pads); periodic (D,) bool.
    Returns (log-weights (..., K), means, covariances) of the unnormalized posterior (pads stay −inf).
    """
    keep_mass = 1.0 - np.asarray(floor, dtype=float)[..., None]  # (..., 1)
    # (..., K, L, S), (..., K, L, D, D), (..., K, L, D), (S, D)
    log_n, inv, d, shifts = pair_evidence(
        m[..., :, None, :], c[..., :, None, :, :], l_m[..., None, :, :], l_c[..., None, :, :, :], periodic
    )
    gain = matmul(c[..., :, None, :, :], inv)  # (..., K, L, D, D)
    delta = matvec(gain[..., None, :, :], d[..., None, :] + shifts)  # (..., K, L, S, D)
    pcov = symmetrize(c[..., :, None, :, :] - matmul(gain, c[..., :, None, :, :]))  # (..., K, L, D, D)
    alpha = np.exp(l_lw[..., None, :, None] + log_n)  # (..., K, L, S): share of component k removed
    rho = keep_mass - alpha.sum((-1, -2))  # (..., K)
    ok = rho > MIN_MASS_RATIO * keep_mass
    safe = np.where(ok, rho, MIN_MASS_RATIO * keep_mass)
    shift = -np.einsum("...kls,...klsd->...kd", alpha, delta) / safe[..., None]
    second = (
        keep_mass[..., None, None] * c
        - np.einsum("...kls,...klde->...kde", alpha, pcov)
        - np.einsum("...kls,...klsd,...klse->...kde", alpha, delta, delta)
    )
    cov = symmetrize(second / safe[..., None, None] - shift[..., :, None] * shift[..., None, :])
    definite = np.linalg.eigvalsh(cov)[..., 0] > 0
    cov = np.where((ok & definite)[..., None, None], cov, c)
    return lw + np.log(safe), wrap_point(np.where(ok[..., None], m + shift, m), periodic), cov


def non_detection_update(belief: Belief, likelihoods: Sequence[FeatureLikelihood]) -> Belief:
    """The belief × (1 − P(f | q, c, a)) for one missed feature (one likelihood per class), unreduced."""
    if len(likelihoods) != belief.n_classes:
        raise ValueError(f"{len(likelihoods)} likelihoods for {belief.n_classes} classes")
    periodic = belief.periodic
    new = []
    for gm, lik in zip(belief.mixtures, likelihoods, strict=True):  # a loop over classes (few)
        like = lik.mixture
        if like.n_components == 0:  # P = floor everywhere: a constant factor
            new.append(gm.scaled(np.log(max(1.0 - lik.floor, MIN_MASS_RATIO))))
            continue
        lw, m, c = non_detection_moments(
            gm.log_weights,
            gm.means,
            gm.covariances,
            lik.floor,
            like.log_weights,
            like.means,
            like.covariances,
            periodic,
        )
        new.append(GaussianMixture.from_log_weights(lw, m, c, periodic))
    return Belief(new, belief.names)
