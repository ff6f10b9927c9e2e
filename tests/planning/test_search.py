"""The searches of the greedy chooser: the cells, the subset scores, and what the coarse-to-fine search scores."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.planning import belief_mixture, random_table

from avp_cli import Belief
from avp_cli.filtering.estimators import GmmEstimator
from avp_cli.planning.expected_entropy import ExpectedEntropyCriterion
from avp_cli.planning.gmm_entropy import GmmEntropyCriterion
from avp_cli.planning.search import (
    CoarseToFineSearch,
    ExhaustiveSearch,
    OnCandidates,
    cells_of,
    default_cells,
    sub_table,
)


def _estimator(n_v: int, backend: str = "numpy", seed: int = 0) -> GmmEstimator:
    rng = np.random.default_rng(seed)
    table = random_table(rng, n_v=n_v, n_f=3, n_l=2, n_c=2)
    belief = Belief([belief_mixture(rng), belief_mixture(rng).scaled(np.log(0.7))], ["o0", "o1"])
    return GmmEstimator(belief, table, 20, 1e-4, 0.5, backend=backend)


@pytest.mark.parametrize(("n_v", "n_cells"), [(72, 12), (10, 3), (7, 7), (5, 1)])
def test_cells_are_consecutive_runs_covering_every_candidate_once(n_v, n_cells):
    cells = cells_of(n_v, n_cells)
    assert len(cells) == n_cells
    assert np.array_equal(np.concatenate(cells), np.arange(n_v))
    sizes = [len(c) for c in cells]
    assert max(sizes) - min(sizes) <= 1
    assert all(np.all(np.diff(c) == 1) for c in cells)


def test_default_cells_minimize_the_scored_candidates():
    for n_v, refine in ((72, 2), (40, 3), (10, 2)):
        scored = {k: k + refine * (n_v / k - 1) for k in range(1, n_v + 1)}
        best = min(scored.values())
        assert scored[default_cells(n_v, refine)] <= best + 0.5, (n_v, refine)


def test_bad_cell_counts_are_refused():
    with pytest.raises(ValueError, match=r"cells must be in 1\.\.10"):
        cells_of(10, 11)
    with pytest.raises(ValueError, match="refine must be ≥ 1"):
        CoarseToFineSearch(10, 3, refine=0)


@pytest.mark.parametrize(
    "criterion",
    [
        GmmEntropyCriterion(backend="numpy"),
        GmmEntropyCriterion(backend="numba"),
        ExpectedEntropyCriterion(False, cap=20, max_features=3),
        ExpectedEntropyCriterion(True, cap=20, max_features=3),
    ],
    ids=["paper-numpy", "paper-numba", "expected", "expected-negative"],
)
def test_a_subset_scores_as_the_same_candidates_of_the_whole_set(criterion):
    """Each candidate's score depends on its own likelihoods only: scoring a subset (any order) gives the
    whole set's scores at those indices."""
    est = _estimator(9)
    full = criterion.scores(est, None)
    subset = np.array([7, 2, 3, 8])
    part = criterion.scores(OnCandidates(est, sub_table(est.table, subset)), None)
    np.testing.assert_allclose(part, full[subset], rtol=1e-12, atol=1e-12)


def test_coarse_to_fine_scores_the_middles_then_the_most_promising_cells():
    est = _estimator(12)
    criterion = GmmEntropyCriterion()
    full = criterion.scores(est, None)
    costs = np.zeros(12)
    costs[[1, 4]] = 1.0  # revisits
    search = CoarseToFineSearch(12, cells=4, refine=2)  # cells [0..2], [3..5], [6..8], [9..11]
    assert np.array_equal(search.middles, [1, 4, 7, 10])
    totals = search.totals(lambda e: criterion.scores(e, None), est, costs)
    scored = np.isfinite(totals)
    np.testing.assert_allclose(totals[scored], (full + costs)[scored], rtol=1e-12)
    # the cells' lower bounds: the middle's score + the cheapest cost in the cell (0 in each here)
    bound = full[search.middles]
    chosen = np.argsort(bound, kind="stable")[:2]
    expect = np.zeros(12, dtype=bool)
    expect[search.middles] = True
    for i in chosen:
        expect[search.cells[i]] = True
    assert np.array_equal(scored, expect)


def test_coarse_to_fine_with_every_cell_refined_is_the_exhaustive_search():
    est = _estimator(10, seed=3)
    criterion = GmmEntropyCriterion()
    costs = np.linspace(0.0, 0.3, 10)
    score = lambda e: criterion.scores(e, None)  # noqa: E731
    np.testing.assert_allclose(
        CoarseToFineSearch(10, cells=4, refine=4).totals(score, est, costs),
        ExhaustiveSearch().totals(score, est, costs),
        rtol=1e-12,
    )


def test_the_sub_tables_follow_a_new_table():
    """A search reused with another estimator's table scores that table, not the first one's."""
    a, b = _estimator(8, seed=1), _estimator(8, seed=2)
    criterion = GmmEntropyCriterion()
    search = CoarseToFineSearch(8, cells=8, refine=1)  # every candidate a middle
    score = lambda e: criterion.scores(e, None)  # noqa: E731
    search.totals(score, a, np.zeros(8))
    np.testing.assert_allclose(search.totals(score, b, np.zeros(8)), criterion.scores(b, None), rtol=1e-12)
