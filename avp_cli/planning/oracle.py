"""The oracle: a chooser that knows the trial's truth, to measure how much any planner could save.

No robot can run it. It reads the sensor's true detection probabilities P(f | truth, a) of every candidate
(`TrialSetup.true_detection_probabilities`) and the filter's own update, and takes the view most likely to
stop the trial at the next step:

    P(stop | a) = Σ_o P_true(o | a) · 1[stop rule holds for the filter's posterior after o from a]

with o over the detection outcomes of the `max_features` most uncertain features of a (those with P in
(ε, 1 − ε); the others fixed at their more probable value), and the stop rule the trial's (most probable
class ≥ `class_probability`, its merged angular std ≤ the threshold). Where no candidate can stop the trial
(P = 0 for all, to rounding) it takes the one whose expected angular std after the view is smallest. Ties go
to the lowest index. So it is stop-aware (a run per threshold) and greedy: a bound on what a one-step planner
with a perfect model could do, not on every policy. The filter is copied per outcome (a shallow copy: the
Gaussian-mixture estimator's update replaces its state), so the oracle runs on the GMM filter only.
"""

from __future__ import annotations

import copy

import numpy as np

from avp_cli.planning.base import Chooser
from avp_cli.planning.expected_entropy import binary_entropy, subset_bits
from avp_cli.planning.stop_probability import stops_after

_TIE = 1e-12  # probabilities of stopping closer than this are equal


class OracleChooser(Chooser):
    """See the module docstring. Args: angular_dim, the state dimension of the stop rule's angle;
    max_features, most features enumerated per candidate (2^n outcomes); epsilon, the enumeration bound."""

    name = "oracle"
    criterion_name = "oracle"
    knows_truth = True

    def __init__(self, angular_dim: int, max_features: int = 6, epsilon: float = 1e-3):
        self.angular_dim = int(angular_dim)
        self.max_features = int(max_features)
        self.epsilon = float(epsilon)
        self.class_probability: float | None = None
        self.angular_std_rad: float | None = None
        self.probabilities: np.ndarray | None = None  # (V, F) the truth's

    @property
    def stop_aware(self) -> bool:
        return True

    def for_stop(self, class_probability: float, angular_std_rad: float) -> OracleChooser:
        out = copy.copy(self)
        out.class_probability, out.angular_std_rad = float(class_probability), float(angular_std_rad)
        return out

    def for_truth(self, probabilities: np.ndarray) -> OracleChooser:
        out = copy.copy(self)
        out.probabilities = np.asarray(probabilities, dtype=float)
        return out

    def outcomes(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The enumerated outcomes of one candidate with true probabilities p (F,): detections (O, F) bool and
        their probabilities (O,) (summing to 1)."""
        uncertain = np.flatnonzero((p > self.epsilon) & (p < 1.0 - self.epsilon))
        order = uncertain[np.argsort(-binary_entropy(p[uncertain]), kind="stable")][: self.max_features]
        member, _, _ = subset_bits(len(order))
        detected = np.repeat((p >= 0.5)[None], len(member), axis=0)
        detected[:, order] = member
        q = p[order]
        probability = np.where(member, q, 1.0 - q).prod(axis=1)
        return detected, probability

    def after(self, estimator, viewpoint: int, detected: np.ndarray) -> tuple[bool, float]:
        """Whether the stop rule holds after the filter's update with `detected` from `viewpoint`, and the
        merged angular std (rad) of the most probable class then (`stop_probability.stops_after`)."""
        assert self.class_probability is not None and self.angular_std_rad is not None, "for_stop first"
        return stops_after(
            estimator, viewpoint, detected, (self.angular_dim, self.class_probability, self.angular_std_rad)
        )

    def stop_probabilities(self, estimator) -> tuple[np.ndarray, np.ndarray]:
        """(V,) P(stop | a) and (V,) the expected angular std (rad) after a, under the true probabilities."""
        assert self.probabilities is not None, "for_truth first"
        n_v = self.probabilities.shape[0]
        stop, std = np.zeros(n_v), np.zeros(n_v)
        for a in range(n_v):
            detected, probability = self.outcomes(self.probabilities[a])
            for o in np.flatnonzero(probability > 0):
                stops, s = self.after(estimator, a, detected[o])
                stop[a] += probability[o] * stops
                std[a] += probability[o] * s
        return stop, std

    def choose(self, estimator, visits: np.ndarray, current: int, rng: np.random.Generator) -> int:
        stop, std = self.stop_probabilities(estimator)
        likely = np.flatnonzero(stop >= stop.max() - _TIE)
        if stop.max() <= _TIE:
            likely = np.arange(len(stop))
        return int(likely[np.argmin(std[likely])])
