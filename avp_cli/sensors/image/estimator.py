"""The Gaussian-mixture estimator of the image experiment: a `Belief` updated by every SIFT match of a view.

Each match of a view (`sensor.ImageSensor.likelihoods`: per class λ_t + a scaled mixture over the world
state) is multiplied in (eq. 1, the positive-only naive Bayes of eq. 4), the belief reduced after each
product (`filter.*` of the config), as `avp_cli.estimators.GmmEstimator` does with the synthetic table.
"""

from __future__ import annotations

import numpy as np

from avp_cli.belief import Belief


class ImageGmmEstimator:
    """Belief + the image sensor's likelihoods + reduction settings.

    Args: belief (one mixture per class, the config's class order); sensor (`ImageSensor`); max_components,
    prune_below, merge_distance (see `GaussianMixture.reduced`); criterion: the entropy bound of `entropy()`.
    """

    kind = "gmm"

    def __init__(self, belief: Belief, sensor, max_components: int, prune_below: float, merge_distance: float,
                 criterion: str = "merged_upper_bound"):
        self.belief = belief
        self.sensor = sensor
        self.reduction = (max_components, prune_below, merge_distance)
        self.criterion = criterion

    def update(self, viewpoint: int, observation) -> None:
        """Multiply in the likelihood of each match of `observation` (`sensor.Observation`) seen from
        viewpoint index `viewpoint`, reducing after each product."""
        pose = self.sensor.viewpoints[viewpoint]
        for row in self.sensor.likelihoods(observation, pose):
            belief, _ = self.belief.update(row)
            self.belief = belief.reduced(*self.reduction)

    @property
    def class_probabilities(self) -> np.ndarray:
        return self.belief.class_probabilities

    def merged(self) -> tuple[np.ndarray, np.ndarray]:
        return self.belief.merged()

    def pose_estimate(self) -> tuple[int, np.ndarray]:
        return self.belief.pose_estimate()

    def entropy(self) -> float:
        return self.belief.entropy(self.criterion)

    def posterior(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per class its normalized mixture: (weights (K,), means (K, D), covariances (K, D, D))."""
        return [(gm.normalized().weights, gm.means, gm.covariances) for gm in self.belief.mixtures]
