"""The two parts of a viewpoint strategy: a criterion that scores every candidate, and a chooser.

A criterion knows the estimator's representation and computes one number per candidate viewpoint, lower
is better (an expected entropy in nats, or minus an information gain). A chooser turns scores into the
next viewpoint (greedy argmin plus a revisit penalty) or, for the random baseline, draws one without a
criterion. `avp_cli.planning.methods` names every criterion once and builds the pairs.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Criterion(Protocol):
    """Scores every candidate viewpoint from the current estimate."""

    name: str  # the registry's name ("merged_upper_bound", "mutual_information", …)

    def scores(self, estimator, rng: np.random.Generator) -> np.ndarray:
        """(V,) score of each candidate viewpoint in nats, lower is better; `rng` for Monte Carlo criteria."""


class DeterministicCriterion(Protocol):
    """A criterion that draws nothing: its scores need no `rng` (None is allowed)."""

    name: str

    def scores(self, estimator, rng: np.random.Generator | None = None) -> np.ndarray:
        """(V,) score of each candidate viewpoint in nats, lower is better."""


class StopAwareCriterion(Criterion, Protocol):
    """A criterion whose scores depend on the trial's stop rule (its `stop_aware` is true)."""

    def for_stop(self, class_probability: float, angular_std_rad: float) -> Criterion:
        """A copy scoring for that stop rule (class probability, merged angular std in rad)."""


class Strategy(Protocol):
    """Chooses the next viewpoint from the current estimate."""

    name: str  # the strategy ("random", "planned")
    planner: str  # the criterion it ranks by ("random" for none)

    def choose(self, estimator, visits: np.ndarray, current: int, rng: np.random.Generator) -> int:
        """Next viewpoint index, given the estimator, visits (V,) per viewpoint so far and the current one."""
