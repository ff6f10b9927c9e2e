"""Monte Carlo mutual information and the particle planners against hand computations and quadrature."""

import numpy as np
import pytest
from scipy import integrate, stats

from avp_cli import Belief, GaussianMixture
from avp_cli.filtering.backend import BACKENDS
from avp_cli.filtering.estimators import GmmEstimator
from avp_cli.filtering.estimators.particles import ParticleEstimator
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.planning import GreedyChooser
from avp_cli.planning.mutual_information import MutualInformationCriterion, detection_mutual_information
from avp_cli.planning.particle_entropy import ParticleEntropyCriterion


def hb(p):
    """Binary entropy in nats."""
    return -(p * np.log(p) + (1 - p) * np.log(1 - p))


def _linear_table():
    """D = 1 (x, linear), 2 viewpoints, 1 feature: P(f | x, v) = 0.05 + s_v N(x; μ_v, σ_v²)."""
    return LikelihoodTable(
        objects=("o",),
        features=("f",),
        floor=np.array([0.05]),
        log_weights=np.log([[[[0.8]], [[0.3]]]]),  # (C, V, F, L)
        means=np.array([[[[[0.5]]], [[[-1.0]]]]]),
        covariances=np.array([[[[[[0.16]]]], [[[[1.0]]]]]]),
        periodic=np.array([False]),
    )


def _two_feature_table():
    """D = 2 (x, θ), 1 viewpoint, 2 features, one component each."""
    return LikelihoodTable(
        objects=("o",),
        features=("a", "b"),
        floor=np.array([0.05, 0.1]),
        log_weights=np.log([[[[2.25], [3.0]]]]),  # peaks ≈ 0.85
        means=np.array([[[[[0.0, 0.0]], [[1.0, 3.0]]]]]),
        covariances=np.array([[[[np.diag([0.5, 0.4])], [[[0.6, 0.1], [0.1, 0.7]]]]]]),
        periodic=np.array([False, True]),
    )


def _lik(table, v, f, x):
    """P(f | x, v) by hand from the table's single component (scipy's normal pdf, wrapped in θ)."""
    m, c = table.means[0, v, f, 0], table.covariances[0, v, f, 0]
    if table.periodic.any():
        dens = sum(stats.multivariate_normal(m + [0, 2 * np.pi * k], c).pdf(x) for k in (-2, -1, 0, 1, 2))
    else:
        dens = stats.multivariate_normal(m, c).pdf(x)
    return table.floor[f] + np.exp(table.log_weights[0, v, f, 0]) * dens


@pytest.mark.parametrize("backend", BACKENDS)
def test_gmm_monte_carlo_mutual_information_matches_quadrature(backend):
    table = _linear_table()
    prior = GaussianMixture([1.0], [[0.0]], [[[1.0]]])
    est = GmmEstimator(Belief.uniform(prior, ["o"]), table, 10, 1e-4, 0.5, backend=backend)
    n = 20000
    mi = MutualInformationCriterion(samples=n).information(est, np.random.default_rng(0))

    def phi(x):
        return np.exp(-0.5 * x**2) / np.sqrt(2 * np.pi)

    for v in range(2):
        scale = np.exp(table.log_weights[0, v, 0, 0])
        mu, var = table.means[0, v, 0, 0, 0], table.covariances[0, v, 0, 0, 0, 0]

        def p(x, scale=scale, mu=mu, var=var):
            return 0.05 + scale * np.exp(-0.5 * (x - mu) ** 2 / var) / np.sqrt(2 * np.pi * var)

        pbar = integrate.quad(lambda x: p(x) * phi(x), -12, 12)[0]
        exact = hb(pbar) - integrate.quad(lambda x: hb(p(x)) * phi(x), -12, 12)[0]
        # delta-method standard error of hb(mean p) − mean hb(p): std of g(x) = hb'(p̄) p(x) − hb(p(x))
        slope = np.log((1 - pbar) / pbar)
        g1 = integrate.quad(lambda x, k=slope: (k * p(x) - hb(p(x))) * phi(x), -12, 12)[0]
        g2 = integrate.quad(lambda x, k=slope: (k * p(x) - hb(p(x))) ** 2 * phi(x), -12, 12)[0]
        se = np.sqrt((g2 - g1**2) / n)
        assert exact > 10 * se  # a real signal
        assert mi[v] == pytest.approx(exact, abs=4 * se)


@pytest.mark.parametrize("backend", BACKENDS)
def test_particle_mutual_information_on_a_two_point_belief_by_hand(backend):
    table = _two_feature_table()
    prior = GaussianMixture([1.0], [[0.0, 1.0]], [np.diag([1.0, 1.0])], [False, True])
    est = ParticleEstimator(prior, ["o"], table, 10, np.random.default_rng(0), backend=backend)
    a, b = np.array([0.1, 6.2]), np.array([1.1, 2.9])  # a near the 0/2π cut
    est.particles[0] = np.where(np.arange(10)[:, None] < 7, a, b)
    est.log_weights[0] = np.log(np.where(np.arange(10) < 7, 0.1, 0.1))  # 0.7 on a, 0.3 on b
    w = np.exp(est.log_weights[0])
    wa, wb = w[:7].sum() / w.sum(), w[7:].sum() / w.sum()
    pa = np.array([_lik(table, 0, f, a) for f in range(2)])
    pb = np.array([_lik(table, 0, f, b) for f in range(2)])
    marg = [
        wa * np.prod(np.where(o, pa, 1 - pa)) + wb * np.prod(np.where(o, pb, 1 - pb))
        for o in ([0, 0], [0, 1], [1, 0], [1, 1])
    ]
    exact = -sum(m * np.log(m) for m in marg) - (wa * hb(pa).sum() + wb * hb(pb).sum())
    mi = MutualInformationCriterion(samples=None).information(est, np.random.default_rng(0))
    assert exact > 0.05
    assert mi[0] == pytest.approx(exact, rel=1e-10)


def test_mutual_information_is_non_negative_and_bounded():
    rng = np.random.default_rng(1)
    for _ in range(50):
        s, v, f = rng.integers(1, 30), rng.integers(1, 5), rng.integers(1, 6)
        p = rng.uniform(0, 1, (s, v, f)) ** rng.uniform(0.2, 5)
        lw = rng.normal(0, 3, s)
        mi = detection_mutual_information(p, lw)
        assert np.all(mi >= 0) and np.all(mi <= f * np.log(2) + 1e-12)
    # identical states carry no information about the observation
    same = np.broadcast_to(rng.uniform(0, 1, (1, 3, 4)), (20, 3, 4))
    np.testing.assert_allclose(detection_mutual_information(same, np.zeros(20)), 0.0, atol=1e-12)


def test_simulated_observations_agree_with_enumeration():
    rng = np.random.default_rng(2)
    p = rng.uniform(0.02, 0.98, (40, 3, 5))
    exact = detection_mutual_information(p, np.zeros(40))
    sim = detection_mutual_information(p, np.zeros(40), max_enumerated_features=0, rng=rng, n_simulated=20000)
    np.testing.assert_allclose(sim, exact, atol=0.03)


def test_mutual_information_planner_is_deterministic_and_penalizes_revisits():
    table = _linear_table()
    prior = GaussianMixture([1.0], [[0.0]], [[[1.0]]])
    est = GmmEstimator(Belief.uniform(prior, ["o"]), table, 10, 1e-4, 0.5)
    criterion = MutualInformationCriterion(samples=300)
    planner = GreedyChooser(criterion, revisit_penalty=1.0)
    a = criterion.information(est, np.random.default_rng(5))
    b = criterion.information(est, np.random.default_rng(5))
    assert np.array_equal(a, b) and not np.array_equal(a, criterion.information(est, np.random.default_rng(6)))
    assert np.array_equal(criterion.scores(est, np.random.default_rng(5)), -a)
    best = int(np.argmax(a))
    assert planner.choose(est, np.zeros(2), 0, np.random.default_rng(5)) == best
    visits = np.zeros(2)
    visits[best] = 1
    assert planner.choose(est, visits, 0, np.random.default_rng(5)) == 1 - best


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("criterion", ["merged_upper_bound", "parzen"])
def test_particle_entropy_planner_scores_equal_the_estimated_posterior_entropy(criterion, backend):
    table = _two_feature_table()
    prior = GaussianMixture([1.0], [[0.0, 1.0]], [np.diag([1.0, 1.5])], [False, True])
    rng = np.random.default_rng(3)
    est = ParticleEstimator(prior, ["o"], table, 800, rng, resample_threshold=0.0, criterion=criterion, backend=backend)
    h, detected = ParticleEntropyCriterion(criterion).estimated(est)
    # the estimated observation: predicted detection probability ≥ 0.5, by the table's own evaluator
    w = np.exp(est.log_weights[0])
    pred = w @ table.probabilities(0, est.particles[0])[:, 0, :]
    assert detected[0].tolist() == (pred >= 0.5).tolist()
    bw = est.kde_bandwidth(0, 800)
    # the same entropy from really updating a copy with that observation (bandwidth of the prior belief)
    est.update(0, detected[0])
    if criterion == "parzen":
        est.kde_bandwidth = lambda c, n: bw
    assert h[0] == pytest.approx(est.entropy(), rel=1e-10)
