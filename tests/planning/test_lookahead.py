"""The two-step lookahead against a brute-force evaluation, and never worse than greedy in its own objective."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from avp_cli import Belief, GaussianMixture
from avp_cli.filtering.estimators import GmmEstimator
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.planning.choosers import GreedyChooser, StepCosts
from avp_cli.planning.expected_entropy import ExpectedEntropyCriterion
from avp_cli.planning.lookahead import LookaheadChooser
from avp_cli.planning.methods import Method

P2 = np.array([False, True])
XS = np.linspace(-3.0, 3.0, 121)
TS = np.linspace(0.0, 2 * np.pi, 180, endpoint=False)
GRID = np.column_stack([np.repeat(XS, TS.size), np.tile(TS, XS.size)])
CELL = (XS[1] - XS[0]) * (TS[1] - TS[0])


def random_case(rng, n_v=4, n_f=2, n_l=1, k=3):
    """A one-class (x, θ) likelihood table and a belief of k components around it."""
    shape = (1, n_v, n_f, n_l)
    means = np.stack([rng.uniform(-1, 1, shape), rng.uniform(0, 2 * np.pi, shape)], -1)
    stds = np.stack([rng.uniform(0.5, 1.0, shape), rng.uniform(0.4, 0.9, shape)], -1)
    lw = np.log(0.85 / n_l) + np.log(2 * np.pi) + np.log(stds).sum(-1)
    table = LikelihoodTable(
        ("o",),
        tuple(f"f{i}" for i in range(n_f)),
        np.full(n_f, 0.05),
        lw,
        means,
        np.einsum("...i,ij->...ij", stds**2, np.eye(2)),
        P2,
        {},
    )
    m = np.column_stack([rng.uniform(-0.6, 0.6, k), rng.uniform(0, 2 * np.pi, k)])
    c = np.array([np.diag([rng.uniform(0.2, 0.5) ** 2, rng.uniform(0.2, 0.6) ** 2]) for _ in range(k)])
    belief = Belief([GaussianMixture(rng.uniform(0.3, 1, k), m, c, P2)])
    return table, GmmEstimator(belief, table, max_components=10, prune_below=1e-4, merge_distance=0.5)


def test_two_step_values_equal_a_brute_force_evaluation():
    """J(a₁) = cost(a₁) + Σ_{o₁} P(o₁) min_{a₂} [score(a₂ | filter updated with o₁) + cost(a₂)], with P(o₁) on a
    grid and the filter's own update, every outcome kept."""
    rng = np.random.default_rng(0)
    table, est = random_case(rng)
    crit = ExpectedEntropyCriterion(cap=20, epsilon=0.0)
    positions = rng.uniform(-2, 2, (4, 2))
    costs = StepCosts(0.3, 0.2, positions)
    chooser = LookaheadChooser(crit, crit, costs, candidates=12, dropped=0.0)
    visits, current = np.array([1.0, 0, 0, 0]), 0
    values, greedy = chooser.values(est, visits, current)
    prior = est.belief.mixtures[0].pdf(GRID)
    lik = table.probabilities(0, GRID)  # (N, V, F)
    for a1 in range(4):
        expect = costs(visits, current)[a1]
        after = visits.copy()
        after[a1] += 1
        for code in range(4):
            o = np.array([code & 1, code >> 1], dtype=bool)
            p = (prior * np.prod(np.where(o, lik[:, a1], 1 - lik[:, a1]), axis=1)).sum() * CELL
            nxt = copy.copy(est)
            nxt.update(a1, o)
            expect += p * np.min(crit.scores(nxt) + costs(after, a1))
        assert values[a1] == pytest.approx(expect, abs=2e-4)
    np.testing.assert_allclose(greedy, crit.scores(est) + costs(visits, current))


@pytest.mark.parametrize("seed", range(6))
def test_lookahead_is_never_worse_than_greedy_in_the_two_step_value(seed):
    rng = np.random.default_rng(100 + seed)
    table, est = random_case(rng, n_v=5)
    crit = ExpectedEntropyCriterion(cap=20)
    costs = StepCosts(float(rng.uniform(0, 1)), float(rng.uniform(0, 0.3)), rng.uniform(-2, 2, (5, 2)))
    visits = rng.integers(0, 2, 5).astype(float)
    current = int(rng.integers(5))
    for candidates in (5, 2):  # exhaustive, then pruned to the 2 best first steps
        chooser = LookaheadChooser(crit, crit, costs, candidates=candidates)
        values, greedy = chooser.values(est, visits, current)
        first = int(np.argmin(greedy))  # the greedy choice is always searched
        assert np.isfinite(values[first])
        assert values.min() <= values[first] + 1e-12
        assert chooser.choose(est, visits, current, None) == int(np.argmin(values))
        assert np.isfinite(values).sum() == candidates


def test_lookahead_sometimes_differs_from_greedy():
    """On random small cases the two-step objective changes some first choices (it is not greedy in disguise)."""
    differ = 0
    for seed in range(12):
        rng = np.random.default_rng(200 + seed)
        table, est = random_case(rng, n_v=5)
        crit = ExpectedEntropyCriterion(cap=20)
        costs = StepCosts(0.5)
        chooser = LookaheadChooser(crit, crit, costs)
        values, greedy = chooser.values(est, np.zeros(5), 0)
        differ += int(np.argmin(values) != np.argmin(greedy))
        # and never worse in the two-step value
        assert values[np.argmin(values)] <= values[np.argmin(greedy)] + 1e-12
    assert differ >= 1


def test_registry_builds_the_lookahead_as_its_own_chooser(tiny_two_objects):
    setup = tiny_two_objects.setup()
    method = Method("gmm", "planned", "lookahead_expected_entropy")
    strategy = setup.strategy(method)
    assert isinstance(strategy, LookaheadChooser) and strategy.criterion_name == "lookahead_expected_entropy"
    assert strategy.outcome_model is strategy.criterion
    assert strategy.candidates == setup.config.planner.lookahead_candidates
    strategy.candidates = 2  # keep the test short: two first viewpoints
    est = setup.estimator(method)
    est.update(0, np.array([False, True, False, False]))
    choice = strategy.choose(est, np.eye(10)[0], 0, np.random.default_rng(0))
    assert 0 <= choice < 10 and choice != 0
    assert isinstance(setup.strategy(Method("gmm", "planned", "expected_entropy")), GreedyChooser)
