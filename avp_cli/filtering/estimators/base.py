"""The interface the trial loop sees: update with an observation, read the class and pose estimates."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from avp_cli.filtering.backend import BeliefForms, check_backend, merged, pose_estimate
from avp_cli.filtering.belief import Belief

#: The pose a point estimate reports: the posterior mean or the paper's mode.
POINTS = ("mean", "mode")


class Estimator(Protocol):
    """A belief over class × pose that the trial loop updates and reads, whatever its representation."""

    kind: str  # its name in `avp_cli.planning.methods.ESTIMATORS`

    def update(self, viewpoint: int, detected: np.ndarray) -> None:
        """Bayes' rule (eq. 1, naive Bayes over the detected features, eq. 4), then any reduction."""

    @property
    def class_probabilities(self) -> np.ndarray:
        """(C,) class probabilities."""

    def merged(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-class merged mean (C, D) and covariance (C, D, D) (eq. 9)."""

    def pose_estimate(self) -> tuple[int, np.ndarray]:
        """(most probable class, its pose estimate (D,): the mode of its density)."""

    def entropy(self) -> float:
        """The entropy bound (nats) of the current belief by the planner's criterion."""

    def sample(self, n: int | None, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """States drawn from the joint belief → (classes (S,), poses (S, D), normalized log-weights (S,));
        n None: the estimator's natural sample (every particle, or a default count)."""

    def posterior(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per class its normalized pose density as a mixture: (weights (K,), means (K, D), covariances (K, D, D))."""


class GmmShell(BeliefForms):
    """What the two Gaussian-mixture estimators (`GmmEstimator`, the image experiment's `ImageGmmEstimator`)
    share: the belief as a `Belief` (``numpy``) or `BeliefArrays` (``numba``, `BeliefForms`), read alike on
    either backend. A subclass does the update.

    Args: belief (one mixture per class); reduction: (max_components, prune_below, merge_distance), see
    `GaussianMixture.reduced`; criterion: the entropy bound of `entropy()` (`core.entropy.BATCHED_CRITERIA`);
    point: the pose `pose_estimate` reports, ``mean`` (merged mean, eq. 9) or ``mode``; backend: ``numpy`` or
    ``numba`` (`avp_cli.filtering.backend`).
    """

    kind = "gmm"

    def __init__(self, belief: Belief, reduction: tuple[int, float, float], criterion: str, point: str, backend: str):
        if point not in POINTS:
            raise ValueError(f"unknown point estimate {point!r}; known: {', '.join(POINTS)}")
        check_backend(backend)
        self.belief = belief
        self.reduction = reduction
        self.criterion = criterion
        self.point = point
        self.backend = backend

    @property
    def class_probabilities(self) -> np.ndarray:
        if self.backend == "numba":
            return self.arrays.class_probabilities
        return self.belief.class_probabilities

    def merged(self) -> tuple[np.ndarray, np.ndarray]:
        if self.backend == "numba":
            return merged(self.arrays, "numba")
        return self.belief.merged()

    def pose_estimate(self) -> tuple[int, np.ndarray]:
        """(most probable class, its pose (D,)): merged mean (eq. 9) or mode of its mixture, by `point`.

        The mean is the least-squares estimate under the belief; the mode jumps between the lobes of a
        broad posterior and lands further from the truth on average (docs/estimate.md).
        """
        if self.point == "mean":
            c = int(np.argmax(self.class_probabilities))
            return c, self.merged()[0][c]
        if self.backend == "numba":
            return pose_estimate(self.arrays, "numba")
        return self.belief.pose_estimate()

    def entropy(self) -> float:
        return self.belief.entropy(self.criterion)

    def sample(self, n: int | None, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """n states of the joint belief → (classes (n,), poses (n, D), log-weights (n,), equal).

        Class counts are multinomial in the class probabilities, poses `GaussianMixture.sample` of each
        class's normalized mixture; n None means 200.
        """
        belief = self.belief
        n = 200 if n is None else n
        counts = rng.multinomial(n, belief.class_probabilities)
        states = [gm.normalized().sample(int(k), rng) for gm, k in zip(belief.mixtures, counts, strict=True) if k]
        classes = np.repeat(np.arange(belief.n_classes), counts)
        return classes, np.concatenate(states), np.full(n, -np.log(n))

    def posterior(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per class its normalized mixture: (weights (K,), means (K, D), covariances (K, D, D))."""
        return [(gm.normalized().weights, gm.means, gm.covariances) for gm in self.belief.mixtures]
