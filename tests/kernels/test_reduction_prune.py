"""The reduction's prune at its boundary: a component whose weight is exactly `prune_below` × the total
stays (`GaussianMixture.reduced`: keep w ≥ threshold), in the numpy reference and in the numba kernel
(`kernels.update._kept_in_order`, and through the whole `gmm_update`). The weights are binary fractions,
so the log-weights, the log total and the threshold are exact and the tie is exact."""

from __future__ import annotations

import numpy as np
import pytest

from avp_cli.core.arrays import TIE_SCALE
from avp_cli.core.mixture import GaussianMixture
from avp_cli.filtering import backend as B
from avp_cli.filtering.belief import Belief
from avp_cli.kernels.update import _kept_in_order
from avp_cli.models.likelihood import LikelihoodTable

PERIODIC = np.array([False, False, True])
WEIGHTS = np.array([0.5, 0.25, 0.125, 0.125])  # total 1; share of the 0.25 component = prune_below exactly
PRUNE = 0.25
MEANS = np.array([[0.0, 0.0, 0.5], [3.0, 0.0, 1.5], [0.0, 3.0, 2.5], [3.0, 3.0, 3.5]])  # 30 σ apart: no merge
COVS = np.repeat(0.01 * np.eye(3)[None], 4, axis=0)


def boundary_mixture() -> GaussianMixture:
    gm = GaussianMixture(WEIGHTS, MEANS, COVS, PERIODIC)
    # the premise, exactly: log total 0, so the threshold log(0.25) is the second component's log-weight
    assert gm.log_total_weight == 0.0
    assert gm.log_weights[1] == gm.log_total_weight + np.log(PRUNE)
    return gm


def floor_only_table() -> LikelihoodTable:
    """One feature whose likelihood is its floor 1 everywhere (no components): the product is the belief
    itself, and the update is the reduction alone."""
    return LikelihoodTable(
        objects=("o0",),
        features=("f0",),
        floor=np.array([1.0]),
        log_weights=np.full((1, 1, 1, 1), -np.inf),
        means=np.zeros((1, 1, 1, 1, 3)),
        covariances=np.broadcast_to(np.eye(3), (1, 1, 1, 1, 3, 3)).copy(),
        periodic=PERIODIC,
        metadata={},
    )


def test_the_numpy_reduction_keeps_a_component_exactly_at_the_threshold():
    r = boundary_mixture().reduced(10, prune_below=PRUNE, merge_distance=0.5)
    # kept: 0.5 (above) and 0.25 (at); pruned: both 0.125; the survivors rescaled to the total 1
    np.testing.assert_array_equal(r.means, MEANS[:2])
    np.testing.assert_allclose(r.weights, [2 / 3, 1 / 3], rtol=1e-14)


def test_the_kernel_prune_keeps_a_component_exactly_at_the_threshold():
    # in a shuffled order: indices 1 (0.5) and 2, 4 (0.25, at the threshold) stay, heaviest first, ties in
    # index order; 0 and 3 (0.125, 0.0625) go
    lw = np.log(np.array([0.125, 0.5, 0.25, 0.0625, 0.25]))
    log_prune = float(np.log(PRUNE))
    assert lw[2] == 0.0 + log_prune  # the threshold (total 0 + log_prune) is that log-weight exactly
    idx = np.empty(5, dtype=np.int64)
    np.testing.assert_array_equal(_kept_in_order(lw, 5, 0.0, log_prune, TIE_SCALE, idx), [1, 2, 4])
    # without a prune every finite weight stays; with a prune above every share the heaviest alone
    lw_inf = np.append(lw, -np.inf)
    idx = np.empty(6, dtype=np.int64)
    np.testing.assert_array_equal(_kept_in_order(lw_inf, 6, 0.0, -np.inf, TIE_SCALE, idx), [1, 2, 4, 0, 3])
    np.testing.assert_array_equal(_kept_in_order(lw, 5, 0.0, float(np.log(0.75)), TIE_SCALE, idx), [1])


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_an_update_keeps_a_component_exactly_at_the_threshold(backend):
    """The whole filter step (the floor-only likelihood leaves the belief as it is) prunes the same way."""
    state = B.BeliefArrays.from_belief(Belief([boundary_mixture()], ["o0"]))
    out = B.gmm_update(state, floor_only_table(), 0, np.array([True]), (10, PRUNE, 0.5), backend)
    assert out.counts.tolist() == [2]
    np.testing.assert_array_equal(out.means[0, :2], MEANS[:2])
    np.testing.assert_allclose(np.exp(out.log_weights[0, :2]), [2 / 3, 1 / 3], rtol=1e-14)
