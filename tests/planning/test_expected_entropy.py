"""The expected-entropy criterion against brute-force enumeration of all outcomes on a grid, and the paper's."""

from __future__ import annotations

import numpy as np
import pytest

from avp_cli import Belief, GaussianMixture
from avp_cli.core.arrays import wrap_angle
from avp_cli.filtering.estimators import GmmEstimator
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.planning.expected_entropy import ExpectedEntropyCriterion, outcome_coefficients
from avp_cli.planning.gmm_entropy import GmmEntropyCriterion
from avp_cli.planning.methods import Method

P2 = np.array([False, True])  # (x, θ)
XS = np.linspace(-3.0, 3.0, 241)
TS = np.linspace(0.0, 2 * np.pi, 360, endpoint=False)
GRID = np.column_stack([np.repeat(XS, TS.size), np.tile(TS, XS.size)])
CELL = (XS[1] - XS[0]) * (TS[1] - TS[0])


def small_table(rng, n_c=2, n_v=2, n_f=3, n_l=2, floor=0.05) -> LikelihoodTable:
    """(x, θ) likelihoods whose components peak at 0.85 / L, so that P ≤ floor + 0.85."""
    shape = (n_c, n_v, n_f, n_l)
    means = np.stack([rng.uniform(-1, 1, shape), rng.uniform(0, 2 * np.pi, shape)], -1)
    stds = np.stack([rng.uniform(0.6, 1.2, shape), rng.uniform(0.5, 0.9, shape)], -1)
    lw = np.log(0.85 / n_l) + np.log(2 * np.pi) + np.log(stds).sum(-1)
    return LikelihoodTable(
        tuple(f"o{i}" for i in range(n_c)),
        tuple(f"f{i}" for i in range(n_f)),
        np.full(n_f, floor),
        lw,
        means,
        np.einsum("...i,ij->...ij", stds**2, np.eye(2)),
        P2,
        {},
    )


def small_belief(rng, n_c=2, k=3) -> Belief:
    """Components narrow in θ (≤ 0.35 rad) within ±0.6 rad of 0 — across the 0/2π cut, far from the cut of
    the moments' frame at π — so that wrapped and unwrapped moments agree to 1e-9."""
    mixtures = []
    for _ in range(n_c):
        means = np.column_stack([rng.uniform(-0.5, 0.5, k), np.mod(rng.uniform(-0.6, 0.6, k), 2 * np.pi)])
        covs = np.array([np.diag([rng.uniform(0.1, 0.4) ** 2, rng.uniform(0.15, 0.35) ** 2]) for _ in range(k)])
        mixtures.append(GaussianMixture(rng.uniform(0.3, 1, k), means, covs, P2))
    return Belief(mixtures)


def _estimator(table, belief):
    return GmmEstimator(belief, table, max_components=50, prune_below=0.0, merge_distance=1e-9)


def _grid_entropy(densities) -> float:
    """Mixed-state entropy bound (class entropy + Σ P(c) eq. 12) of per-class grid densities."""
    masses = np.array([d.sum() * CELL for d in densities])
    p = masses / masses.sum()
    h = -np.sum(p * np.log(p))
    for pc, d in zip(p, densities, strict=True):
        w = d / d.sum()
        ref = np.arctan2(w @ np.sin(GRID[:, 1]), w @ np.cos(GRID[:, 1]))
        x = np.column_stack([GRID[:, 0], wrap_angle(GRID[:, 1] - ref)])
        dev = x - w @ x
        h += pc * 0.5 * (2 * np.log(2 * np.pi * np.e) + np.log(np.linalg.det((w[:, None] * dev).T @ dev)))
    return h


def brute_force(table, belief, negative: bool) -> np.ndarray:
    """(V,) Σ over all 2^F outcomes of P(o) × entropy bound of the filter's posterior, all on the grid."""
    prior = [gm.pdf(GRID) for gm in belief.mixtures]
    lik = [table.probabilities(c, GRID) for c in range(belief.n_classes)]  # (N, V, F) each
    n_f = table.floor.size
    out = np.zeros(table.n_viewpoints)
    for v in range(table.n_viewpoints):
        for code in range(2**n_f):
            o = ((code >> np.arange(n_f)) & 1).astype(bool)
            true = [p * np.prod(np.where(o, q[:, v], 1 - q[:, v]), axis=1) for p, q in zip(prior, lik, strict=True)]
            prob = sum(d.sum() for d in true) * CELL
            if negative:
                post = true
            else:
                post = [p * np.prod(np.where(o, q[:, v], 1.0), axis=1) for p, q in zip(prior, lik, strict=True)]
            out[v] += prob * _grid_entropy(post)
    return out


@pytest.mark.parametrize("negative", [False, True])
def test_expected_entropy_equals_brute_force_enumeration(negative):
    rng = np.random.default_rng(1)
    table = small_table(rng)
    belief = small_belief(rng)
    crit = ExpectedEntropyCriterion(negative_information=negative, cap=100_000, epsilon=0.0)
    out = crit.outcomes(_estimator(table, belief))
    assert out.features.shape == (2, 3) and np.all(out.truncation == 0)  # every feature enumerated
    np.testing.assert_allclose(out.probability.sum(1), 1.0)
    expected = brute_force(table, belief, negative)
    np.testing.assert_allclose(out.expected, expected, atol=2e-5)
    assert np.ptp(expected) > 1e-3  # the candidates differ, the test can tell them apart


def test_probabilities_of_the_outcomes_match_the_grid():
    rng = np.random.default_rng(2)
    table = small_table(rng, n_c=1, n_v=1, n_f=3)
    belief = small_belief(rng, n_c=1)
    out = ExpectedEntropyCriterion(cap=100_000, epsilon=0.0).outcomes(_estimator(table, belief))
    prior = belief.mixtures[0].pdf(GRID)
    q = table.probabilities(0, GRID)[:, 0]
    for o in range(8):
        det = out.detected[0, o]
        grid = (prior * np.prod(np.where(det, q, 1 - q), axis=1)).sum() * CELL
        assert out.probability[0, o] == pytest.approx(grid, abs=1e-7)


def test_with_nothing_enumerated_it_is_the_papers_score(tiny_two_objects):
    setup = tiny_two_objects.setup()
    est = setup.estimator(Method("gmm", "planned"))
    for viewpoint, detected in [(0, [False, True, False, False]), (4, [True, False, False, True])]:
        est.update(viewpoint, np.array(detected))
        paper = GmmEntropyCriterion("merged_upper_bound", cap=20).scores(est)
        single = ExpectedEntropyCriterion(cap=20, epsilon=0.5).scores(est)
        np.testing.assert_allclose(single, paper, rtol=1e-10)
        assert not np.allclose(ExpectedEntropyCriterion(cap=20).scores(est), paper)


@pytest.mark.parametrize("floor", [0.0, 1.0])
def test_a_feature_of_probability_exactly_zero_or_one_gives_the_papers_single_outcome(floor):
    """P(f | q) ≡ floor (no components): one outcome only, and its score is the paper's."""
    rng = np.random.default_rng(3)
    table = small_table(rng, n_c=2, n_v=3, n_f=1)
    table = LikelihoodTable(
        table.objects,
        table.features,
        np.array([floor]),
        np.full(table.log_weights.shape, -np.inf),
        table.means,
        table.covariances,
        P2,
        {},
    )
    est = _estimator(table, small_belief(rng))
    out = ExpectedEntropyCriterion().outcomes(est)
    assert out.features.shape[1] == 0 and out.probability.shape == (3, 1)
    assert out.detected[:, 0, 0].tolist() == [floor == 1.0] * 3
    np.testing.assert_allclose(out.expected, GmmEntropyCriterion().scores(est), rtol=1e-10)


def test_a_certain_feature_beside_uncertain_ones_is_fixed_and_the_rest_enumerated():
    rng = np.random.default_rng(4)
    base = small_table(rng, n_c=1, n_v=2, n_f=3)
    lw = base.log_weights.copy()
    lw[:, :, 2] = -np.inf  # feature 2: P ≡ 0, never detected
    table = LikelihoodTable(
        base.objects, base.features, np.array([0.05, 0.05, 0.0]), lw, base.means, base.covariances, P2, {}
    )
    belief = small_belief(rng, n_c=1)
    out = ExpectedEntropyCriterion(cap=100_000).outcomes(_estimator(table, belief))
    assert sorted(out.features[0].tolist()) == [0, 1] and not out.detected[..., 2].any()
    two = LikelihoodTable(
        base.objects,
        base.features[:2],
        base.floor[:2],
        base.log_weights[:, :, :2],
        base.means[:, :, :2],
        base.covariances[:, :, :2],
        P2,
        {},
    )
    np.testing.assert_allclose(out.expected, brute_force(two, belief, negative=False), atol=2e-5)


def test_the_cap_keeps_the_most_uncertain_features_and_states_the_truncation():
    rng = np.random.default_rng(5)
    table = small_table(rng, n_c=1, n_v=2, n_f=3)
    est = _estimator(table, small_belief(rng, n_c=1))
    full = ExpectedEntropyCriterion(cap=100_000).outcomes(est)
    capped = ExpectedEntropyCriterion(cap=100_000, max_features=2).outcomes(est)
    p = np.array([[full.probability[v][full.detected[v, :, f]].sum() for f in range(3)] for v in range(2)])
    uncertainty = -(p * np.log(p) + (1 - p) * np.log(1 - p))
    for v in range(2):
        left_out = int(np.argmin(uncertainty[v]))
        assert left_out not in capped.features[v]
        assert capped.truncation[v] == pytest.approx(min(p[v, left_out], 1 - p[v, left_out]), rel=1e-9)
    # the stated bound holds: |capped − full| ≤ truncation × spread of the full outcome entropies
    spread = full.entropy.max(1) - full.entropy.min(1)
    assert np.all(np.abs(capped.expected - full.expected) <= capped.truncation * spread + 1e-12)


def test_outcome_coefficients_expand_the_products():
    """Σ_T coef[o, T] Π_{f∈T} g_f equals Π_{f∈o} (φ + g) Π_{f∉o} (1 − φ − g) for numbers g."""
    rng = np.random.default_rng(6)
    phi, g = rng.uniform(0, 0.2, (1, 3)), rng.uniform(0, 0.7, 3)
    member = ((np.arange(8)[:, None] >> np.arange(3)) & 1).astype(bool)
    g_t = np.prod(np.where(member, g, 1.0), axis=1)
    for negative in (False, True):
        coef = outcome_coefficients(phi, np.ones((1, 3), bool), negative)[0]
        absent = 1 - phi[0] - g if negative else np.ones(3)
        direct = np.prod(np.where(member, phi[0] + g, absent), axis=1)
        np.testing.assert_allclose(coef @ g_t, direct, rtol=1e-12)
