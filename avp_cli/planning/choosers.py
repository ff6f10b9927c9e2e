"""Choosers: the greedy rule of the paper (eq. 13) over any criterion, and the random baseline of Table I."""

from __future__ import annotations

import numpy as np

from avp_cli.planning.base import Criterion


class GreedyChooser:
    """argmin_a score(a) + `revisit_penalty` × visits(a) (eq. 13; the penalty in nats per earlier visit)."""

    name = "planned"

    def __init__(self, criterion: Criterion, revisit_penalty: float = 1.0):
        self.criterion = criterion
        self.revisit_penalty = float(revisit_penalty)

    @property
    def planner(self) -> str:
        return self.criterion.name

    def choose(self, estimator, visits: np.ndarray, current: int, rng: np.random.Generator) -> int:
        return int(np.argmin(self.criterion.scores(estimator, rng) + self.revisit_penalty * visits))


class RandomChooser:
    """Uniformly among the viewpoints other than the current one (no criterion)."""

    name = "random"
    planner = "random"

    def __init__(self, n_viewpoints: int):
        if n_viewpoints < 2:
            raise ValueError(f"the random strategy needs at least 2 viewpoints, got {n_viewpoints}")
        self.n_viewpoints = n_viewpoints

    def choose(self, estimator, visits: np.ndarray, current: int, rng: np.random.Generator) -> int:
        step = int(rng.integers(1, self.n_viewpoints))
        return (current + step) % self.n_viewpoints
