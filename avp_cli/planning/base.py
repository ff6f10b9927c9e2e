"""The interface of a viewpoint strategy."""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Strategy(Protocol):
    """Chooses the next viewpoint from the current estimate."""

    name: str  # the strategy ("random", "planned")
    planner: str  # the criterion it ranks by ("random", "merged_upper_bound", …)

    def choose(self, estimator, visits: np.ndarray, current: int, rng: np.random.Generator) -> int:
        """Next viewpoint index, given the estimator, visits (V,) per viewpoint so far and the current one."""
