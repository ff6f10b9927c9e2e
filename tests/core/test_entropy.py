"""Entropy bounds against closed forms and Monte Carlo with fixed seeds."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from avp_cli import GaussianMixture
from avp_cli.core import entropy as H


def test_single_gaussian_all_bounds_equal_the_closed_form():
    cov = np.array([[0.5, 0.1, 0.0], [0.1, 0.3, 0.05], [0.0, 0.05, 0.2]])
    gm = GaussianMixture([3.0], [[0.0, 1.0, 2.0]], [cov], [False, False, True])
    exact = stats.multivariate_normal(np.zeros(3), cov).entropy()
    assert H.merged_upper_bound(gm) == pytest.approx(exact, rel=1e-12)
    assert H.huber_upper_bound(gm) == pytest.approx(exact, rel=1e-12)
    # Lower bound of one Gaussian: −log N(0; 0, 2Σ) = ½ log((4π)^D |Σ|).
    assert H.huber_lower_bound(gm) == pytest.approx(0.5 * np.log((4 * np.pi) ** 3 * np.linalg.det(cov)), rel=1e-9)
    # Narrow in the angle: wrapping does not matter, Monte Carlo agrees.
    assert H.monte_carlo(gm, 200_000, np.random.default_rng(0)) == pytest.approx(exact, abs=0.01)


def test_well_separated_components_reach_the_huber_upper_bound():
    w = np.array([0.25, 0.75])
    gm = GaussianMixture(w, [[0.0], [100.0]], [[[1.0]], [[4.0]]])
    exact = -(w * np.log(w)).sum() + (w * [stats.norm(0, 1).entropy(), stats.norm(0, 2).entropy()]).sum()
    assert H.huber_upper_bound(gm) == pytest.approx(exact, rel=1e-12)
    assert H.monte_carlo(gm, 200_000, np.random.default_rng(1)) == pytest.approx(exact, abs=0.01)


@st.composite
def mixtures(draw):
    k = draw(st.integers(1, 6))
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    a = rng.normal(size=(k, 3, 3)) * draw(st.floats(0.1, 0.8))
    cov = a @ a.transpose(0, 2, 1) + 0.01 * np.eye(3)
    means = np.column_stack([rng.uniform(-2, 2, (k, 2)), rng.uniform(0, 2 * np.pi, k)])
    return GaussianMixture(rng.uniform(0.05, 1, k), means, cov, [False, False, True])


@given(mixtures())
@settings(max_examples=25, deadline=None)
def test_bounds_bracket_monte_carlo(gm):
    n = 20_000
    rng = np.random.default_rng(7)
    g = gm.normalized()
    samples = -g.logpdf(g.sample(n, rng))
    mc, se = samples.mean(), samples.std() / np.sqrt(n)
    tol = 5 * se + 1e-3
    assert H.huber_lower_bound(gm) <= mc + tol
    assert mc <= H.huber_upper_bound(gm) + tol
    assert mc <= H.merged_upper_bound(gm) + tol
