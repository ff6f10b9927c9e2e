"""The particle-filter estimator against the Gaussian-mixture filter, Monte Carlo error bars and invariants."""

import numpy as np
import pytest
from scipy import stats

from avp_cli import Belief, GaussianMixture
from avp_cli.core.arrays import merged_moments, wrap_angle
from avp_cli.core.particle_stats import parzen_entropy, silverman_factor, systematic_indices, weighted_moments
from avp_cli.filtering.backend import BACKENDS
from avp_cli.filtering.belief import FeatureLikelihood
from avp_cli.filtering.estimators.particles import ParticleEstimator
from avp_cli.models.likelihood import LikelihoodTable, feature_probabilities

PERIODIC = np.array([False, True])


def _table(n_classes=2, periodic=PERIODIC):
    """A hand-made table: D = 2 (x, θ), 2 viewpoints, 2 features, ≤ 2 components; class 1 lacks feature 1."""
    d = periodic.size
    lw = np.full((n_classes, 2, 2, 2), -np.inf)
    means = np.zeros((n_classes, 2, 2, 2, d))
    covs = np.broadcast_to(np.eye(d), (n_classes, 2, 2, 2, d, d)).copy()
    lw[0, 0, 0] = np.log([0.6, 0.3])
    means[0, 0, 0] = [[0.5, 0.2], [-1.0, 6.0]]  # the second straddles the 0/2π cut
    covs[0, 0, 0] = [np.diag([0.3, 0.5]), np.diag([0.4, 0.3])]
    lw[0, 0, 1, 0] = np.log(0.8)
    means[0, 0, 1, 0] = [1.0, 3.0]
    covs[0, 0, 1, 0] = [[0.5, 0.1], [0.1, 0.8]]
    lw[0, 1, :, 0] = np.log(0.5)
    means[0, 1, :, 0] = [[-0.5, 1.0], [0.0, 4.0]]
    if n_classes > 1:
        lw[1, :, 0, 0] = np.log(0.4)
        means[1, :, 0, 0] = [2.0, 5.0]
    return LikelihoodTable(
        objects=tuple(f"o{c}" for c in range(n_classes)),
        features=("f0", "f1"),
        floor=np.array([0.05, 0.1]),
        log_weights=lw,
        means=means,
        covariances=covs,
        periodic=periodic,
    )


def _prior(theta=0.3, theta_std=0.6):
    return GaussianMixture([1.0], [[0.0, theta]], [np.diag([1.0, theta_std**2])], PERIODIC)


def _weighted_se(lw, x, periodic):
    """Monte Carlo standard errors of the weighted mean (D,) and covariance (D, D) of normalized weights."""
    _, mean, cov = weighted_moments(lw, x, periodic)
    w = np.exp(lw - np.logaddexp.reduce(lw))
    dev = x - mean
    dev[:, periodic] = wrap_angle(dev[:, periodic])
    se_mean = np.sqrt((w[:, None] ** 2 * dev**2).sum(0))
    prod = dev[:, :, None] * dev[:, None, :] - cov
    se_cov = np.sqrt((w[:, None, None] ** 2 * prod**2).sum(0))
    return se_mean, se_cov


def test_feature_probabilities_match_the_mixture_pdf():
    table = _table()
    x = np.random.default_rng(0).uniform([-3, 0], [3, 2 * np.pi], size=(300, 2))
    n_v, n_f = table.log_weights.shape[1:3]
    for c in range(2):
        ref = np.stack(
            [
                np.stack(
                    [
                        table.floor[f]
                        + (table.mixture(c, v, f).pdf(x) if table.mixture(c, v, f).n_components else np.zeros(len(x)))
                        for f in range(n_f)
                    ],
                    -1,
                )
                for v in range(n_v)
            ],
            1,
        )  # (N, V, F) through GaussianMixture.pdf
        np.testing.assert_allclose(feature_probabilities(table, c, x), ref, rtol=1e-10, atol=1e-15)
        np.testing.assert_allclose(feature_probabilities(table, c, x, [1], [1, 0]), ref[:, [1]][:, :, [1, 0]])
    # a class without the feature gets exactly the floor
    assert np.all(feature_probabilities(table, 1, x, [0], [1]) == 0.1)


@pytest.mark.parametrize("backend", BACKENDS)
def test_single_feature_update_agrees_with_the_gaussian_mixture_filter(backend):
    table = _table()
    prior = _prior()
    n = 20000
    est = ParticleEstimator(
        prior, table.objects, table, n, np.random.default_rng(1), resample_threshold=0.0, backend=backend
    )
    est.update(0, np.array([True, False]))
    likelihoods = [FeatureLikelihood(float(table.floor[0]), table.mixture(c, 0, 0)) for c in range(2)]
    gmm, _ = Belief.uniform(prior, table.objects).update(likelihoods)

    # class probabilities within 4 standard errors
    w = np.exp(est.log_weights.reshape(-1))
    in_a = np.repeat([1.0, 0.0], n)
    pa = est.class_probabilities[0]
    se_p = np.sqrt((w**2 * (in_a - pa) ** 2).sum())
    assert abs(pa - gmm.class_probabilities[0]) <= 4 * se_p
    # per-class means and covariances within 4 standard errors (computed from the particle weights)
    means, covs = est.merged()
    for c, gm in enumerate(gmm.mixtures):
        _, ref_mean, ref_cov = merged_moments(gm.log_weights, gm.means, gm.covariances, gm.periodic)
        se_mean, se_cov = _weighted_se(est.log_weights[c], est.particles[c], PERIODIC)
        diff = means[c] - ref_mean
        diff[PERIODIC] = wrap_angle(diff[PERIODIC])
        assert np.all(np.abs(diff) <= 4 * se_mean), (diff, se_mean)
        assert np.all(np.abs(covs[c] - ref_cov) <= 4 * se_cov), (covs[c] - ref_cov, se_cov)
    # the update really moved class 0 (the check above could not pass trivially)
    _, prior_mean, prior_cov = merged_moments(prior.log_weights, prior.means, prior.covariances, PERIODIC)
    assert abs(means[0, 0] - prior_mean[0]) > 5 * se_mean[0]


def test_predicted_detection_probability_agrees_with_the_gaussian_mixture_planner():
    table = _table()
    prior = _prior(theta=6.0)
    n = 20000
    est = ParticleEstimator(prior, table.objects, table, n, np.random.default_rng(2))
    p_particles = np.stack([feature_probabilities(table, c, est.particles[c]) for c in range(2)])  # (C, N, V, F)
    w = np.exp(est.log_weights)
    pred = np.einsum("cn,cnvf->vf", w, p_particles)
    se = np.sqrt(np.einsum("cn,cnvf->vf", w**2, (p_particles - pred) ** 2))
    belief = Belief.uniform(prior, table.objects)
    ref = np.array(
        [
            [
                np.exp(
                    belief.update([FeatureLikelihood(float(table.floor[f]), table.mixture(c, v, f)) for c in range(2)])[
                        1
                    ]
                )
                for f in range(2)
            ]
            for v in range(2)
        ]
    )  # the evidence of each single-feature update (eq. 2)
    assert np.all(np.abs(pred - ref) <= 4 * se + 1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
def test_systematic_resampling_preserves_the_weighted_mean(backend):
    table = _table()
    n = 5000
    for roughening in (0.0, 0.5):
        est = ParticleEstimator(
            _prior(theta=6.1),
            table.objects,
            table,
            n,
            np.random.default_rng(3),
            resample_threshold=0.0,
            roughening=roughening,
            backend=backend,
        )
        est.update(0, np.array([True, True]))
        mass = est.class_probabilities.copy()
        _, m0, c0 = weighted_moments(est.log_weights[0], est.particles[0], PERIODIC)
        est.resample_class(0)
        _, m1, _ = weighted_moments(est.log_weights[0], est.particles[0], PERIODIC)
        h = roughening * silverman_factor(n, 2)
        tol = 4 * np.sqrt(np.diag(c0) * (1 + h**2) / n)
        diff = m1 - m0
        diff[PERIODIC] = wrap_angle(diff[PERIODIC])
        assert np.all(np.abs(diff) <= tol), (roughening, diff, tol)
        np.testing.assert_allclose(est.class_probabilities, mass, rtol=1e-12)
        assert np.ptp(est.log_weights[0]) == 0.0  # equal weights after resampling
        assert est.resample_count == 1


def test_systematic_indices_follow_the_weights():
    lw = np.log([0.5, 0.25, 0.125, 0.125])
    idx = systematic_indices(lw, 8, 0.5)
    assert np.bincount(idx, minlength=4).tolist() == [4, 2, 1, 1]


@pytest.mark.parametrize("backend", BACKENDS)
def test_roughening_keeps_angles_in_range_across_the_cut(backend):
    table = _table()
    prior = _prior(theta=0.02, theta_std=0.05)
    est = ParticleEstimator(
        prior, table.objects, table, 4000, np.random.default_rng(4), roughening=3.0, backend=backend
    )
    est.resample_class(0)
    theta = est.particles[0, :, 1]
    assert np.all((theta >= 0) & (theta < 2 * np.pi))
    assert (theta > 6.0).any() and (theta < 0.3).any()  # some were jittered across the cut, and wrapped


@pytest.mark.parametrize("backend", BACKENDS)
def test_degenerate_weights_trigger_resampling_and_an_informative_update_does(backend):
    table = _table(n_classes=1)
    rng = np.random.default_rng(5)
    est = ParticleEstimator(_prior(), table.objects, table, 2000, rng, resample_threshold=0.9, backend=backend)
    est.update(0, np.array([True, True]))
    assert est.resample_count == 1
    est.update(0, np.zeros(2, bool))  # a non-detection carries no update
    assert est.resample_count == 1


def test_deterministic_for_a_seed():
    table = _table()

    def run(seed):
        est = ParticleEstimator(
            _prior(), table.objects, table, 1000, np.random.default_rng(seed), resample_threshold=0.9
        )
        for v, det in [(0, [True, False]), (1, [True, True]), (0, [True, True])]:
            est.update(v, np.array(det))
        return est

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a.particles, b.particles) and np.array_equal(a.log_weights, b.log_weights)
    assert a.resample_count > 0
    assert np.array_equal(a.pose_estimate()[1], b.pose_estimate()[1])
    assert a.entropy() == b.entropy()
    assert not np.array_equal(a.particles, c.particles)


@pytest.mark.parametrize("backend", BACKENDS)
def test_pose_estimate_is_the_heavier_mode_across_the_cut(backend):
    table = _table(n_classes=1)
    prior = GaussianMixture(
        [0.65, 0.35], [[-2.0, 0.05], [2.0, 3.0]], [np.diag([0.09, 0.04]), np.diag([0.09, 0.04])], PERIODIC
    )
    est = ParticleEstimator(prior, table.objects, table, 5000, np.random.default_rng(6), backend=backend)
    c, mode = est.pose_estimate()
    assert c == 0
    assert mode[0] == pytest.approx(-2.0, abs=0.1)
    assert abs(wrap_angle(mode[1] - 0.05)) < 0.1
    # the merged mean lies between the modes: the mode estimate is not the mean
    assert abs(est.merged()[0][0, 0] - (-2.0)) > 0.5


@pytest.mark.parametrize("backend", BACKENDS)
def test_entropies_agree_with_the_gaussian_closed_form(backend):
    table = _table(n_classes=1)
    cov = np.diag([0.5, 0.3])
    prior = GaussianMixture([1.0], [[0.0, 2.0]], [cov], PERIODIC)
    exact = stats.multivariate_normal(np.zeros(2), cov).entropy()
    est = ParticleEstimator(prior, table.objects, table, 1000, np.random.default_rng(9), backend=backend)
    assert est.entropy() == pytest.approx(exact, abs=0.1)  # merged bound on the sample covariance
    est.criterion = "parzen"
    assert est.entropy() == pytest.approx(exact, abs=0.15)  # resubstitution KDE: a small, known bias
    # batched Parzen: the same value for every copy of the weights
    x, lw = est.kde_sample(0)
    h = parzen_entropy(x, np.stack([lw, lw]), est.kde_bandwidth(0, x.shape[0]), PERIODIC)
    assert h[0] == h[1] == pytest.approx(est.entropy(), rel=1e-12)


def test_bad_arguments_say_what_is_allowed():
    table = _table()
    with pytest.raises(ValueError, match="unknown particle entropy criterion 'nope'; known: merged_upper_bound"):
        ParticleEstimator(_prior(), table.objects, table, 100, np.random.default_rng(0), criterion="nope")
    with pytest.raises(ValueError, match="1 class names for a likelihood table of 2 classes"):
        ParticleEstimator(_prior(), ["a"], table, 100, np.random.default_rng(0))
