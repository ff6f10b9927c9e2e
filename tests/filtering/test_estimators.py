"""The estimators' update against the belief's Bayes' rule: only detected features multiply in (eq. 4)."""

from __future__ import annotations

import numpy as np

from avp_cli import Belief
from avp_cli.planning.methods import Method


def _assert_same_belief(a: Belief, b: Belief) -> None:
    for x, y in zip(a.mixtures, b.mixtures, strict=True):
        np.testing.assert_array_equal(x.log_weights, y.log_weights)
        np.testing.assert_array_equal(x.means, y.means)
        np.testing.assert_array_equal(x.covariances, y.covariances)


def test_gmm_update_multiplies_in_the_detected_features_only(tiny_two_objects):
    setup = tiny_two_objects.setup()
    est = setup.estimator(Method("gmm", "planned"))
    prior = est.belief
    n_f = setup.table.features.__len__()
    for f in range(n_f):
        detected = np.zeros(n_f, dtype=bool)
        detected[f] = True
        est = setup.estimator(Method("gmm", "planned"))
        est.update(3, detected)
        by_hand, _ = prior.update(est.likelihoods(3, f))
        _assert_same_belief(est.belief, by_hand.reduced(*est.reduction))


def test_gmm_update_with_two_detections_is_two_sequential_updates(tiny_two_objects):
    setup = tiny_two_objects.setup()
    est = setup.estimator(Method("gmm", "planned"))
    prior = est.belief
    est.update(1, np.array([False, True, False, True]))
    one, _ = prior.update(est.likelihoods(1, 1))
    two, _ = one.reduced(*est.reduction).update(est.likelihoods(1, 3))
    _assert_same_belief(est.belief, two.reduced(*est.reduction))


def test_no_detection_leaves_the_belief_unchanged(tiny_two_objects):
    setup = tiny_two_objects.setup()
    for kind in ("gmm", "particles"):
        est = setup.estimator(Method(kind, "planned"), np.random.default_rng(0))
        before = est.merged(), est.class_probabilities
        est.update(2, np.zeros(4, dtype=bool))
        np.testing.assert_array_equal(est.merged()[0], before[0][0])
        np.testing.assert_array_equal(est.merged()[1], before[0][1])
        np.testing.assert_array_equal(est.class_probabilities, before[1])
