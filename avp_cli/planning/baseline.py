"""The baseline of Table I: a viewpoint drawn uniformly among the other viewpoints."""

from __future__ import annotations

import numpy as np


class RandomStrategy:
    """Uniformly among the viewpoints other than the current one."""

    name = "random"
    planner = "random"

    def __init__(self, n_viewpoints: int):
        self.n_viewpoints = n_viewpoints

    def choose(self, estimator, visits: np.ndarray, current: int, rng: np.random.Generator) -> int:
        step = int(rng.integers(1, self.n_viewpoints))
        return (current + step) % self.n_viewpoints
