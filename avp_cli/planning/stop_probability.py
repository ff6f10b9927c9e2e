"""Stop-aware expected entropy: the expected entropy less κ times the chance that the next view stops the trial.

The expected-entropy criterion (`expected_entropy`) scores what the filter will know; the trial stops on a
rule it does not see (the most probable class ≥ p*, its merged angular std ≤ σ*). This criterion scores

    score(a) = Σ_o P(o | a) h(o) − κ · P(stop | a),    P(stop | a) = Σ_o P(o | a) · 1[stop rule after o from a]

with the outcomes o, their probabilities P(o | a) (the belief's own prediction, exact over the enumerated
features) and entropy bounds h(o) those of the expected-entropy criterion, and the stop rule checked on the
filter's own posterior after o (a shallow copy of the GMM estimator updated with o, as the lookahead does:
with its reduction and negative information). Before any candidate can stop the trial P(stop | a) is 0
everywhere and the expected entropy ranks; once one can, a likely stop outweighs a small entropy gain in
what the rule ignores (position). κ = `STOP_WEIGHT` nats, as the image criterion's stop weight of a few nats
(`sparse_expected_entropy`, step 4). The scores depend on the threshold, so a trial runs once per threshold.
The oracle (`oracle`) asks the same question of the true sensor.
"""

from __future__ import annotations

import copy

import numpy as np

from avp_cli.planning.base import Criterion
from avp_cli.planning.expected_entropy import ExpectedEntropyCriterion

STOP_WEIGHT = 3.0  # κ, nats per unit of stopping probability


def stops_after(estimator, viewpoint: int, detected: np.ndarray, rule: tuple[int, float, float]) -> tuple[bool, float]:
    """Whether the stop rule (angular dim, class probability, angular std in rad) holds after the filter's update
    of `estimator` (a shallow copy; the GMM estimator's update replaces its state) with `detected` (F,) from
    `viewpoint`, and the merged angular std (rad) of the most probable class then."""
    angular_dim, class_probability, angular_std = rule
    est = copy.copy(estimator)
    est.update(int(viewpoint), detected)
    p = est.class_probabilities
    best = int(np.argmax(p))
    _, covs = est.merged()
    std = float(np.sqrt(covs[best][angular_dim, angular_dim]))
    return bool(p[best] >= class_probability and std <= angular_std), std


class StopAwareExpectedEntropy(Criterion):
    """See the module docstring. Args: outcomes, the expected-entropy criterion whose outcomes it weighs;
    angular_dim, the state dimension of the stop rule's angle; stop_weight, κ in nats."""

    name = "stop_expected_entropy"
    stop_aware = True

    def __init__(self, outcomes: ExpectedEntropyCriterion, angular_dim: int, stop_weight: float = STOP_WEIGHT):
        self.outcome_model = outcomes
        self.angular_dim = int(angular_dim)
        self.stop_weight = float(stop_weight)
        self.rule: tuple[int, float, float] | None = None

    def for_stop(self, class_probability: float, angular_std_rad: float) -> StopAwareExpectedEntropy:
        out = copy.copy(self)
        out.rule = (self.angular_dim, float(class_probability), float(angular_std_rad))
        return out

    def stop_probabilities(self, estimator, detected: np.ndarray, probability: np.ndarray) -> np.ndarray:
        """(V,) P(stop | a) of the outcomes' detections (V, O, F) and probabilities (V, O)."""
        assert self.rule is not None, "for_stop first: the scores depend on the stop rule"
        stop = np.zeros(probability.shape[0])
        for a, o in zip(*np.nonzero(probability > 0), strict=True):
            stop[a] += probability[a, o] * stops_after(estimator, a, detected[a, o], self.rule)[0]
        return stop

    def scores(self, estimator, rng: np.random.Generator | None = None) -> np.ndarray:
        """(V,) E[h | a] − κ · P(stop | a), lower is better."""
        out = self.outcome_model.outcomes(estimator)
        return out.expected - self.stop_weight * self.stop_probabilities(estimator, out.detected, out.probability)
