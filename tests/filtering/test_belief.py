"""Belief over class × pose: Bayes' rule against hand computations and grid integration."""

import numpy as np
import pytest
from scipy import stats

from avp_cli import Belief, GaussianMixture
from avp_cli.filtering.belief import FeatureLikelihood


def one_d(mean, std, weight=1.0):
    return GaussianMixture([weight], [[mean]], [[[std**2]]])


def test_update_class_probabilities_follow_bayes_rule_by_hand():
    prior = one_d(0.0, 1.0)
    belief = Belief.uniform(prior, ["a", "b"])
    # Class a: P(f|x) = 0.05 + 0.8·N(x; 1, 0.5²)·√(2π)·0.5  (peak 0.85); class b: only the floor.
    scale = 0.8 * np.sqrt(2 * np.pi) * 0.5
    lik_a = FeatureLikelihood(0.05, one_d(1.0, 0.5, scale))
    lik_b = FeatureLikelihood(0.05, GaussianMixture(np.zeros(0), np.zeros((0, 1)), np.zeros((0, 1, 1))))
    post, log_ev = belief.update([lik_a, lik_b])
    ev_a = 0.05 + scale * stats.norm(0, np.sqrt(1.25)).pdf(1.0)
    ev_b = 0.05
    assert post.class_probabilities == pytest.approx([ev_a / (ev_a + ev_b), ev_b / (ev_a + ev_b)], rel=1e-12)
    assert log_ev == pytest.approx(np.log(0.5 * ev_a + 0.5 * ev_b), rel=1e-12)
    assert post.most_probable_class == 0


def test_posterior_moments_match_grid_integration():
    prior = GaussianMixture([1.0], [[0.0, np.pi]], [np.diag([1.0, 2.0**2])], [False, True])
    lik_mix = GaussianMixture(
        [0.6, 0.3], [[0.5, 0.2], [-1.0, 3.0]], [np.diag([0.3, 0.5]), np.diag([0.4, 0.3])], [False, True]
    )
    lik = FeatureLikelihood(0.05, lik_mix)
    post, _ = Belief.uniform(prior, ["o"]).update([lik])
    xs = np.linspace(-6, 6, 401)
    ts = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    g = np.stack(np.meshgrid(xs, ts, indexing="ij"), -1).reshape(-1, 2)
    dens = prior.pdf(g) * lik.probability(g)
    dens /= dens.sum()
    mean_x = (dens * g[:, 0]).sum()
    mean, cov = post.merged()
    assert mean[0, 0] == pytest.approx(mean_x, abs=1e-4)
    var_x = (dens * (g[:, 0] - mean_x) ** 2).sum()
    assert cov[0, 0, 0] == pytest.approx(var_x, rel=1e-3)
    np.testing.assert_allclose(post.mixtures[0].pdf(g) / post.mixtures[0].pdf(g).sum(), dens, atol=1e-7)


def test_reduce_keeps_class_probabilities_and_estimate():
    prior = GaussianMixture([0.5, 0.5], [[0.0], [0.1]], [[[1.0]], [[1.1]]])
    belief = Belief([prior, prior.scaled(np.log(3.0))], ["a", "b"])
    assert belief.class_probabilities == pytest.approx([0.25, 0.75])
    red = belief.reduced(1, 1e-4, 0.5)
    assert red.class_probabilities == pytest.approx([0.25, 0.75])
    assert red.mixtures[1].n_components == 1
    c, mode = red.pose_estimate()
    assert c == 1 and mode[0] == pytest.approx(0.05 * 0.5 / 0.5, abs=1e-9)


def test_entropy_is_chain_rule_of_class_and_pose():
    a, b = one_d(0.0, 1.0), one_d(0.0, 2.0, 3.0)
    belief = Belief([a, b], ["a", "b"])
    p = np.array([0.25, 0.75])
    h = -(p * np.log(p)).sum() + p[0] * stats.norm(0, 1).entropy() + p[1] * stats.norm(0, 2).entropy()
    assert belief.entropy() == pytest.approx(h, rel=1e-12)
