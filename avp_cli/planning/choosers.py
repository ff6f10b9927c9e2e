"""Choosers: the greedy rule of the paper (eq. 13) over any criterion, with a revisit penalty and a cost of
moving, and the random baseline of Table I."""

from __future__ import annotations

import copy

import numpy as np

from avp_cli.planning.base import Chooser, Criterion
from avp_cli.planning.search import ExhaustiveSearch


class StepCosts:
    """What a move to each candidate costs besides its score, in nats: the revisit penalty and the travel.

        cost(a) = (revisit_penalty + 2λD) · visits(a) + λ · ‖x_a − x_current‖

    λ = `movement_cost` (nats per metre of straight line between viewpoint positions), D the largest
    distance between two viewpoints. The 2λD per earlier visit makes a revisit cost more than any move
    to an unvisited viewpoint, so that as λ → ∞ the chooser takes the nearest unvisited viewpoint (staying
    put would otherwise be free); with λ = 0 the cost is the paper's penalty alone.

    Args: positions (V, 2) of the viewpoints in metres (needed when λ > 0).
    """

    def __init__(self, revisit_penalty: float = 1.0, movement_cost: float = 0.0, positions: np.ndarray | None = None):
        if movement_cost < 0 or revisit_penalty < 0:
            raise ValueError(f"revisit_penalty and movement_cost must be ≥ 0 (got {revisit_penalty}, {movement_cost})")
        if movement_cost > 0 and positions is None:
            raise ValueError("a movement cost needs the viewpoint positions")
        self.revisit_penalty = float(revisit_penalty)
        self.movement_cost = float(movement_cost)
        self.distances: np.ndarray | None = None
        if positions is not None:
            p = np.asarray(positions, dtype=float)
            self.distances = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(-1))  # (V, V) metres

    def __call__(self, visits: np.ndarray, current: int) -> np.ndarray:
        """(V,) cost of moving from viewpoint `current` to each candidate, given the visits (V,) so far."""
        if self.movement_cost == 0:
            return self.revisit_penalty * visits
        lam = self.movement_cost
        assert self.distances is not None  # positions are required with a movement cost
        penalty = self.revisit_penalty + 2.0 * lam * self.distances.max()
        return penalty * visits + lam * self.distances[current]


class GreedyChooser(Chooser):
    """argmin_a score(a) + cost(a) (eq. 13; `StepCosts`: the paper's revisit penalty, in nats per earlier
    visit, plus the optional movement cost) over the candidates its search scores.

    Args: positions (V, 2) of the viewpoints (metres), needed with a movement cost; search: which
    candidates the criterion scores (`avp_cli.planning.search`; default every one).
    """

    name = "planned"

    def __init__(
        self,
        criterion: Criterion,
        revisit_penalty: float = 1.0,
        movement_cost: float = 0.0,
        positions: np.ndarray | None = None,
        search=None,
    ):
        self.criterion = criterion
        self.costs = StepCosts(revisit_penalty, movement_cost, positions)
        self.search = ExhaustiveSearch() if search is None else search

    @property
    def criterion_name(self) -> str:
        return self.criterion.name

    @property
    def revisit_penalty(self) -> float:
        return self.costs.revisit_penalty

    @property
    def stop_aware(self) -> bool:
        """Whether the criterion's scores depend on the trial's stop rule (then a trial runs per threshold)."""
        return self.criterion.stop_aware

    def for_stop(self, class_probability: float, angular_std_rad: float) -> GreedyChooser:
        """This chooser with its criterion scoring for that stop rule (only for a `stop_aware` criterion)."""
        out = copy.copy(self)
        out.criterion = self.criterion.for_stop(class_probability, angular_std_rad)
        return out

    def choose(self, estimator, visits: np.ndarray, current: int, rng: np.random.Generator) -> int:
        totals = self.search.totals(lambda e: self.criterion.scores(e, rng), estimator, self.costs(visits, current))
        return int(np.argmin(totals))


class RandomChooser(Chooser):
    """Uniformly among the viewpoints other than the current one (no criterion)."""

    name = "random"
    criterion_name = "random"

    def __init__(self, n_viewpoints: int):
        if n_viewpoints < 2:
            raise ValueError(f"the random strategy needs at least 2 viewpoints, got {n_viewpoints}")
        self.n_viewpoints = n_viewpoints

    def choose(self, estimator, visits: np.ndarray, current: int, rng: np.random.Generator) -> int:
        step = int(rng.integers(1, self.n_viewpoints))
        return (current + step) % self.n_viewpoints
