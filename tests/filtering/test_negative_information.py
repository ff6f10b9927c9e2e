"""The non-detection update (avp_cli.filtering.negative) against grid posteriors, and in the estimator.

Stated accuracy of the moment-matched update, in L1 between normalized densities (grid reference):
exact masses and merged moments; ≤ 1e-3 for components 8× narrower than the likelihood, shrinking as they
narrow; ≤ 13 % (measured 12.5 %) for components as wide as the likelihood's, the same across 0/2π as away
from it; ≤ 6 % (measured 5.7 %) for components as wide as on the octagon after a few views (std 0.5 m and
0.5 rad against a likelihood's 0.7–1.0 m, 0.6–1.0 rad); ≤ 17 % (measured 16.4 %) for the octagon's wide
prior (8 angular components of std 45°, 1 m in x, y) against a trained likelihood (slow test). The error
is in the shape only: the moments are exact in every case.
"""

from __future__ import annotations

import numpy as np
import pytest

from avp_cli import Belief, GaussianMixture
from avp_cli.core.arrays import merged_moments, wrap_angle
from avp_cli.filtering.belief import FeatureLikelihood
from avp_cli.filtering.negative import non_detection_moments, non_detection_update
from avp_cli.planning.methods import Method

P2 = np.array([False, True])  # (x, θ)
XS = np.linspace(-6.0, 6.0, 481)
TS = np.linspace(0.0, 2 * np.pi, 720, endpoint=False)
GRID = np.column_stack([np.repeat(XS, TS.size), np.tile(TS, XS.size)])
CELL = (XS[1] - XS[0]) * (TS[1] - TS[0])


def _likelihood(means, stds, peak, floor=0.05) -> FeatureLikelihood:
    """A scaled mixture whose components each peak at `peak` (x, θ diagonal covariances)."""
    means, stds = np.asarray(means, float), np.asarray(stds, float)
    covs = np.stack([np.diag(s**2) for s in stds])
    weights = peak * 2 * np.pi * stds.prod(axis=1)
    return FeatureLikelihood(floor, GaussianMixture(weights, means, covs, P2))


def _grid_moments(density):
    """Mass, mean (circular in θ) and covariance (θ unwrapped about the circular mean) of a grid density."""
    mass = density.sum() * CELL
    w = density / density.sum()
    ref = np.arctan2((w * np.sin(GRID[:, 1])).sum(), (w * np.cos(GRID[:, 1])).sum())
    d = np.column_stack([GRID[:, 0], wrap_angle(GRID[:, 1] - ref)])
    mean = w @ d
    dev = d - mean
    return mass, np.array([mean[0], np.mod(ref + mean[1], 2 * np.pi)]), (w[:, None] * dev).T @ dev


def _compare(prior: GaussianMixture, lik: FeatureLikelihood):
    """(L1 distance of the normalized densities, unnormalized posterior, exact grid density) of one
    non-detection."""
    g = lik.mixture
    lw, m, c = non_detection_moments(
        prior.log_weights, prior.means, prior.covariances, lik.floor, g.log_weights, g.means, g.covariances, P2
    )
    post = GaussianMixture.from_log_weights(lw, m, c, P2)
    exact = prior.pdf(GRID) * (1.0 - lik.probability(GRID))
    approx = post.pdf(GRID)
    l1 = np.abs(approx / (approx.sum() * CELL) - exact / (exact.sum() * CELL)).sum() * CELL
    return l1, post, exact


def _mixture(weights, means, stds) -> GaussianMixture:
    return GaussianMixture(weights, means, np.stack([np.diag(np.asarray(s, float) ** 2) for s in stds]), P2)


def test_mass_and_merged_moments_are_exact_across_the_cut():
    # the belief straddles 0/2π, the likelihood's components sit on both sides of the cut
    prior = _mixture([0.5, 0.3, 0.2], [[0.2, 0.1], [-0.4, 6.1], [0.6, 0.4]], [[0.6, 0.4], [0.5, 0.35], [0.7, 0.5]])
    lik = _likelihood([[0.0, 6.2], [0.5, 0.5]], [[1.0, 0.6], [0.8, 0.5]], peak=0.45)
    prior_mass = prior.total_weight
    _, post, exact = _compare(prior, lik)
    mass, mean, cov = _grid_moments(exact)
    assert post.total_weight == pytest.approx(mass, rel=1e-6)  # the evidence of the non-detection (eq. 2)
    assert post.total_weight < 0.95 * prior_mass  # the likelihood did remove mass
    _, m, c = merged_moments(post.log_weights, post.means, post.covariances, P2)
    np.testing.assert_allclose(wrap_angle(m - mean), 0.0, atol=1e-6)
    np.testing.assert_allclose(c, cov, atol=1e-6)


def test_shape_error_across_the_cut_is_that_of_the_same_belief_away_from_it():
    # the belief and likelihood of the test above (components as wide as the likelihood's: L1 12.5 %), and
    # the same turned by π so that nothing straddles 0/2π: the cut changes nothing (to round-off)
    prior = _mixture([0.5, 0.3, 0.2], [[0.2, 0.1], [-0.4, 6.1], [0.6, 0.4]], [[0.6, 0.4], [0.5, 0.35], [0.7, 0.5]])
    lik = _likelihood([[0.0, 6.2], [0.5, 0.5]], [[1.0, 0.6], [0.8, 0.5]], peak=0.45)
    turned = prior.means + [0.0, np.pi]
    prior_t = GaussianMixture(
        prior.weights, np.column_stack([turned[:, 0], np.mod(turned[:, 1], 2 * np.pi)]), prior.covariances, P2
    )
    lik_t = _likelihood([[0.0, 6.2 + np.pi - 2 * np.pi], [0.5, 0.5 + np.pi]], [[1.0, 0.6], [0.8, 0.5]], peak=0.45)
    across, _, _ = _compare(prior, lik)
    away, _, _ = _compare(prior_t, lik_t)
    assert across <= 0.13
    assert across == pytest.approx(away, abs=1e-6)


def test_shape_error_vanishes_for_components_narrower_than_the_likelihood():
    lik = _likelihood([[0.0, 0.2]], [[1.6, 0.8]], peak=0.85)
    errors = []
    for scale in (1.0, 0.5, 0.25, 0.125):
        prior = _mixture([0.6, 0.4], [[0.3, 6.0], [-0.5, 0.6]], [[0.8 * scale, 0.4 * scale]] * 2)
        errors.append(_compare(prior, lik)[0])
    assert errors[-1] <= 1e-3
    assert all(b < a for a, b in zip(errors, errors[1:], strict=False))  # and shrinks as they narrow


def test_octagon_like_belief_within_six_percent():
    # components of a belief after a few views (angular std 0.5 rad) against a likelihood of 0.6–1.0 rad
    rng = np.random.default_rng(4)
    k = 6
    means = np.column_stack([rng.normal(0, 0.4, k), np.mod(1.3 + rng.normal(0, 0.6, k), 2 * np.pi)])
    prior = _mixture(rng.uniform(0.3, 1.0, k), means, [[0.5, 0.5]] * k)
    lik = _likelihood([[0.3, 0.9], [-0.6, 2.2]], [[1.0, 0.6], [0.7, 1.0]], peak=0.42)
    l1, post, _ = _compare(prior, lik)
    assert l1 <= 0.06
    assert np.all(np.isfinite(post.log_weights)) and np.all(np.linalg.eigvalsh(post.covariances) > 0)


def test_stays_a_proper_density_after_reduction():
    rng = np.random.default_rng(11)
    for _ in range(20):
        k = int(rng.integers(1, 12))
        prior = _mixture(
            rng.uniform(0.1, 1, k),
            np.column_stack([rng.normal(0, 1, k), rng.uniform(0, 2 * np.pi, k)]),
            rng.uniform(0.1, 2.0, (k, 2)),
        )
        n_l = int(rng.integers(1, 4))
        lik = _likelihood(
            np.column_stack([rng.normal(0, 1, n_l), rng.uniform(0, 2 * np.pi, n_l)]),
            rng.uniform(0.2, 1.5, (n_l, 2)),
            peak=0.9 / n_l,
        )
        post = non_detection_update(Belief([prior]), [lik]).reduced(5, 1e-4, 0.5).mixtures[0]
        assert np.all(post.weights >= 0) and post.total_weight > 0
        assert np.all(np.linalg.eigvalsh(post.covariances) > 0)
        GaussianMixture(post.weights, post.means, post.covariances, P2)  # validates weights and covariances


def test_class_probabilities_follow_the_evidence_of_each_class():
    a = _mixture([1.0], [[0.0, 1.0]], [[0.5, 0.4]])
    b = _mixture([1.0], [[0.0, 4.0]], [[0.5, 0.4]])
    seen_by_a = _likelihood([[0.0, 1.0]], [[1.0, 0.5]], peak=0.8)
    flat = FeatureLikelihood(0.05, GaussianMixture(np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2, 2)), P2))
    post = non_detection_update(Belief([a, b], ["a", "b"]), [seen_by_a, flat])
    masses = [(a.pdf(GRID) * (1 - seen_by_a.probability(GRID))).sum() * CELL, 0.95 * b.total_weight]
    np.testing.assert_allclose(post.class_probabilities, np.array(masses) / sum(masses), rtol=1e-6)


def test_estimator_multiplies_in_the_missed_features_only_when_asked(tiny_two_objects):
    setup = tiny_two_objects.setup()
    detected = np.array([True, False, False, True])
    plain = setup.estimator(Method("gmm", "planned"))
    neg = setup.estimator(Method("gmm", "planned"))
    neg.negative_information = True
    plain.update(4, detected)
    neg.update(4, detected)
    by_hand = plain.belief
    for f in (1, 2):
        by_hand = non_detection_update(by_hand, plain.likelihoods(4, f)).reduced(*plain.reduction)
    for x, y in zip(neg.belief.mixtures, by_hand.mixtures, strict=True):
        np.testing.assert_array_equal(x.log_weights, y.log_weights)
        np.testing.assert_array_equal(x.means, y.means)
    assert not np.allclose(neg.class_probabilities, plain.class_probabilities)


@pytest.mark.slow
def test_octagon_prior_against_a_trained_likelihood_in_three_dimensions(tiny_two_objects):
    """The wide first belief (8 angular components of std 45°) and a trained likelihood: L1 ≤ 17 %."""
    setup = tiny_two_objects.setup()
    est = setup.estimator(Method("gmm", "planned"))
    prior = est.belief.mixtures[0]
    lik = est.likelihoods(0, 1)[0]
    xs = np.linspace(-4.0, 4.0, 49)
    ts = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    grid = np.stack(np.meshgrid(xs, xs, ts, indexing="ij"), -1).reshape(-1, 3)
    post = non_detection_update(Belief([prior]), [lik]).mixtures[0]
    exact = prior.pdf(grid) * (1 - lik.probability(grid))
    approx = post.pdf(grid)
    l1 = np.abs(approx / approx.sum() - exact / exact.sum()).sum()
    assert l1 <= 0.17
