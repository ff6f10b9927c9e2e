"""Two-step lookahead: the non-myopic reference for a criterion (the greedy rule of eq. 13 looks one step ahead).

The value of a first viewpoint a₁ is the cost of going there plus the expected best second step:

    J(a₁) = cost(a₁ | visits, current)
            + Σ_{o₁} P(o₁ | a₁) · min_{a₂} [score(a₂ | b(a₁, o₁)) + cost(a₂ | visits + 1_{a₁}, a₁)]

with `StepCosts` the revisit penalty and movement cost, b(a₁, o₁) the belief *the filter* holds after
observing o₁ from a₁ (a copy of the estimator updated by its own rule: reduction, negative information),
score the inner criterion on it, and P(o₁ | a₁) with the outcomes o₁ the enumeration of
`ExpectedEntropyCriterion.outcomes`. The greedy objective is score(a₁) + cost(a₁); with the expected
entropy as score, J(a₁) is the expected criterion value after two steps, which the greedy choice ignores.

Exhaustive over candidate pairs (a₁, a₂) when there are at most `candidates` viewpoints; above, a₁ is
searched among the `candidates` best by the greedy objective (the greedy choice among them, so the
lookahead's J never exceeds the greedy choice's). The outcomes of each a₁ are taken in decreasing
probability until their mass reaches 1 − `dropped` and renormalized, so J is off by at most `dropped` ×
the spread of the second-step values. Cost: Σ_{a₁} (kept outcomes) × (an update + the inner criterion).
"""

from __future__ import annotations

import copy

import numpy as np

from avp_cli.planning.base import Chooser, DeterministicCriterion, OutcomeModel
from avp_cli.planning.choosers import StepCosts

#: Default probability mass of a first step's least likely outcomes left out of J.
DROPPED_MASS = 0.02


class LookaheadChooser(Chooser):
    """argmin_{a₁} J(a₁) (see the module docstring), for an estimator whose `update` rebinds its state
    (the Gaussian-mixture one: a shallow copy is updated per outcome).

    Args:
        criterion: the inner criterion (scores of the second step, and the greedy order of the first); it
            draws nothing, so `values` needs no `rng`.
        outcomes: gives `outcomes(estimator)`: the first step's outcomes and their probabilities (a criterion
            with `provides_outcomes`, `ExpectedEntropyCriterion`; the inner criterion itself when it is one).
        costs: the revisit penalty and movement cost of both steps.
        candidates: first viewpoints searched (all when there are at most this many).
        dropped: probability mass of each first step's least likely outcomes left out.
    """

    name = "planned"

    def __init__(
        self,
        criterion: DeterministicCriterion,
        outcomes: OutcomeModel,
        costs: StepCosts,
        candidates: int = 12,
        dropped: float = DROPPED_MASS,
    ):
        if candidates < 1 or not 0 <= dropped < 1:
            raise ValueError(f"need candidates ≥ 1 and 0 ≤ dropped < 1 (got {candidates}, {dropped})")
        self.criterion = criterion
        self.outcome_model = outcomes
        self.costs = costs
        self.candidates = int(candidates)
        self.dropped = float(dropped)

    @property
    def criterion_name(self) -> str:
        return f"lookahead_{self.criterion.name}"

    def values(self, estimator, visits: np.ndarray, current: int, rng: np.random.Generator | None = None):
        """(J (V,) with +inf for first viewpoints not searched, the greedy objective score + cost (V,))."""
        out = self.outcome_model.outcomes(estimator)
        scores = out.expected if self.criterion is self.outcome_model else self.criterion.scores(estimator, rng)
        cost = self.costs(visits, current)
        greedy = scores + cost
        n_v = greedy.size
        first = np.arange(n_v) if n_v <= self.candidates else np.argsort(greedy, kind="stable")[: self.candidates]
        values = np.full(n_v, np.inf)
        for a1 in first:  # at most `candidates` first viewpoints
            p = out.probability[a1]
            order = np.argsort(-p, kind="stable")
            mass = np.cumsum(p[order])
            kept = order[: int(np.searchsorted(mass, 1.0 - self.dropped - 1e-12)) + 1]
            kept = kept[p[kept] > 0]
            after = visits.copy()
            after[a1] += 1
            second = self.costs(after, int(a1))
            total = 0.0
            for o in kept:  # the likely outcomes of a₁
                est = copy.copy(estimator)
                est.update(int(a1), out.detected[a1, o])
                total += p[o] * float(np.min(self.criterion.scores(est, rng) + second))
            values[a1] = cost[a1] + total / p[kept].sum()
        return values, greedy

    def choose(self, estimator, visits: np.ndarray, current: int, rng: np.random.Generator) -> int:
        return int(np.argmin(self.values(estimator, visits, current, rng)[0]))
