"""The revisit penalty is charged per earlier visit (eq. 13: argmin score + penalty · visits), not once per
visited viewpoint: `StepCosts` by hand, and the greedy chooser on a real criterion where charging once would
choose another viewpoint (with and without a movement cost)."""

from __future__ import annotations

import numpy as np

from avp_cli.core.mixture import GaussianMixture
from avp_cli.filtering.belief import Belief
from avp_cli.filtering.estimators import GmmEstimator
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.planning import GreedyChooser
from avp_cli.planning.choosers import StepCosts
from avp_cli.planning.gmm_entropy import GmmEntropyCriterion

PERIODIC = np.array([False, False, True])
POSITIONS = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]])  # metres; largest distance D = 5


def test_step_costs_charge_every_visit_by_hand():
    visits = np.array([2.0, 1.0, 0.0])
    np.testing.assert_array_equal(StepCosts(0.5)(visits, 0), [1.0, 0.5, 0.0])
    # with λ = 0.25 nats/m: (0.5 + 2·0.25·5) per visit + 0.25 × the distance from viewpoint 1 (3, 0, 5 m)
    np.testing.assert_allclose(
        StepCosts(0.5, 0.25, POSITIONS)(visits, 1), [3.0 * 2 + 0.75, 3.0 + 0.0, 1.25], rtol=1e-15
    )


def three_viewpoint_estimator() -> GmmEstimator:
    """One class, one feature; its likelihood (peak 0.9 over the floor 0.05) is centred on the belief seen
    from viewpoint 0, 0.3 m beside it from 1 and 3 m away from 2: the feature is predicted from 0 and 1, not
    from 2, and the three candidates score differently."""
    offsets = np.array([0.0, 0.3, 3.0])  # the likelihood's mean from the belief's, in x (m)
    means = np.array([[[[[0.3 + d, 0.0, 1.0]]] for d in offsets]])  # (C, V, F, L, D) = (1, 3, 1, 1, 3)
    covs = np.broadcast_to(np.diag([0.1, 0.1, 0.2]), (1, 3, 1, 1, 3, 3)).copy()
    lw = np.full((1, 3, 1, 1), np.log(0.9) + 0.5 * (3 * np.log(2 * np.pi) + np.log(0.1 * 0.1 * 0.2)))  # peak 0.9
    table = LikelihoodTable(
        objects=("o0",),
        features=("f0",),
        floor=np.array([0.05]),
        log_weights=lw,
        means=means,
        covariances=covs,
        periodic=PERIODIC,
        metadata={},
    )
    belief = Belief([GaussianMixture([1.0], [[0.3, 0.0, 1.0]], [np.diag([0.02, 0.02, 0.02])], PERIODIC)], ["o0"])
    return GmmEstimator(belief, table, max_components=10, prune_below=1e-4, merge_distance=0.5)


def ranked_case():
    """(estimator, criterion, scores, best, second, third, visits): the best candidate visited twice, the
    others once each."""
    est, crit = three_viewpoint_estimator(), GmmEntropyCriterion()
    h = crit.scores(est)
    best, second, third = (int(i) for i in np.argsort(h))
    assert h[best] < h[second] < h[third]
    visits = np.zeros(3)
    visits[[best, second, third]] = [2.0, 1.0, 1.0]
    return est, crit, h, best, second, third, visits


def test_the_chooser_charges_the_penalty_per_visit():
    est, crit, h, best, second, _, visits = ranked_case()
    penalty = 2.0 * (h[second] - h[best])
    # per visit: best h₁ + 4g, second h₁ + g + 2g, third > h₂ + 2g = h₁ + 3g → second; charged once per
    # visited viewpoint every total would carry one penalty and the best score would win
    assert int(np.argmin(h + penalty * visits)) == second
    assert int(np.argmin(h + penalty * (visits > 0))) == best
    assert GreedyChooser(crit, penalty).choose(est, visits, best, None) == second


def test_the_chooser_with_a_movement_cost_charges_the_penalty_per_visit():
    est, crit, h, best, second, third, visits = ranked_case()
    lam = 0.1 * min(h[second] - h[best], h[third] - h[second]) / 5.0  # λD below both score gaps
    penalty = 2.0 * (h[second] - h[best])
    dist = np.linalg.norm(POSITIONS - POSITIONS[best], axis=1)
    per_visit = h + (penalty + 2 * lam * 5.0) * visits + lam * dist
    once = h + (penalty + 2 * lam * 5.0) * (visits > 0) + lam * dist
    assert int(np.argmin(per_visit)) == second and int(np.argmin(once)) == best
    assert GreedyChooser(crit, penalty, lam, POSITIONS).choose(est, visits, best, None) == second
