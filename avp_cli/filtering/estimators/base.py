"""The interface the trial loop sees: update with an observation, read the class and pose estimates."""

from __future__ import annotations

from typing import Protocol

import numpy as np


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
