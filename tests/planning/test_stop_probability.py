"""The stop-aware expected entropy: its probability of stopping against Monte Carlo draws of the belief's own
prediction through the filter (states from the belief, detections from the likelihood model), its score by
its definition (what it saves in trials: docs/headroom.md)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.planning import after_views

from avp_cli.planning.methods import Method
from avp_cli.planning.mutual_information import sample_probabilities
from avp_cli.planning.stop_probability import STOP_WEIGHT, stops_after


@pytest.fixture(scope="module")
def after_two_views(tiny_two_objects):
    """The criterion for the stop rule 0.5 / 30° and the filter of trial 3 of the two-object config after two
    views (as the oracle's test: some candidates can stop the trial, others not)."""
    setup, _, est = after_views(tiny_two_objects)
    criterion = setup.strategy(Method("gmm", "planned", "stop_expected_entropy")).criterion
    return criterion.for_stop(0.5, np.deg2rad(30.0)), est, setup


def test_the_probability_of_stopping_is_that_of_the_beliefs_prediction_through_the_filter(after_two_views):
    criterion, est, setup = after_two_views
    out = criterion.outcome_model.outcomes(est)
    assert (out.features >= 0).sum(1).min() == setup.table.floor.size  # every feature enumerated: P(o | a) exact
    stop = criterion.stop_probabilities(est, out.detected, out.probability)
    interior = np.flatnonzero((stop > 0.05) & (stop < 0.95))
    assert interior.size >= 2
    rng = np.random.default_rng(11)
    n = 600
    classes, states, _ = est.sample(n, rng)  # the belief's states, equally weighted
    p = sample_probabilities(setup.table, classes, states)  # (n, V, F) the model's P(f | state, class, a)
    for a in interior[:3]:
        draws = rng.random(p[:, a].shape) < p[:, a]
        frequency = np.mean([stops_after(est, a, d, criterion.rule)[0] for d in draws])
        assert abs(frequency - stop[a]) <= 4 * np.sqrt(stop[a] * (1 - stop[a]) / n)


def test_the_score_is_the_expected_entropy_less_kappa_times_the_stop_probability(after_two_views):
    criterion, est, _ = after_two_views
    out = criterion.outcome_model.outcomes(est)
    stop = criterion.stop_probabilities(est, out.detected, out.probability)
    np.testing.assert_array_equal(criterion.scores(est), out.expected - STOP_WEIGHT * stop)
    unset = type(criterion)(criterion.outcome_model, criterion.angular_dim)  # no stop rule: no score
    with pytest.raises(AssertionError, match="for_stop first"):
        unset.scores(est)
