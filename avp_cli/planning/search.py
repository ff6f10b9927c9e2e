"""Searches: which candidate viewpoints a greedy chooser scores with its criterion at each step.

`ExhaustiveSearch` scores every candidate (the paper's eq. 13 as written). `CoarseToFineSearch` is for large
candidate sets (a 72-pose circle), where a criterion's cost is linear in the candidates:

1. the candidates are cut into ``cells`` runs of consecutive candidates in the set's order (along a ring or
   circle, or a listed path of poses), and each cell's middle candidate is scored;
2. the ``refine`` cells whose lower bound — the middle's score plus the cheapest step cost (revisit penalty,
   movement) among the cell's members — is lowest have their other members scored;
3. the chooser takes the argmin of score + cost over the scored candidates.

With V candidates it scores cells + refine·(V/cells − 1) of them: 22 of 72 with 12 cells and 2 refined. The
search assumes neighbouring candidates score alike (true of the circle's poses 5° apart, whose likelihoods
are the same camera-frame fit moved a little); it can miss a best candidate alone in a poor cell.
`benchmarks/bench_search.py` measures how often it chooses what the exhaustive search chooses, and the
score it gives up when it does not.

A criterion scores a subset through `OnCandidates`: the estimator with its likelihood table restricted to
the subset's viewpoints (every table-based criterion reads its candidates from ``estimator.table``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

SEARCHES = ("exhaustive", "coarse_to_fine")


def default_cells(n_viewpoints: int, refine: int) -> int:
    """Cells minimizing the scored candidates cells + refine·(V/cells − 1): √(refine·V), within 1..V."""
    return int(min(n_viewpoints, max(1, round(math.sqrt(refine * n_viewpoints)))))


def cells_of(n_viewpoints: int, n_cells: int) -> list[np.ndarray]:
    """The candidate indices split into `n_cells` runs of consecutive indices, sizes differing by ≤ 1."""
    if not 1 <= n_cells <= n_viewpoints:
        raise ValueError(f"cells must be in 1..{n_viewpoints} (the candidates), got {n_cells}")
    return [np.asarray(c, dtype=np.int64) for c in np.array_split(np.arange(n_viewpoints), n_cells)]


class OnCandidates:
    """`estimator` seen through a subset of its candidate viewpoints: ``table`` is its likelihood table
    restricted to them (C, V', F, …); every other attribute is the estimator's own."""

    def __init__(self, estimator, table):
        self._estimator = estimator
        self.table = table

    def __getattr__(self, name):
        return getattr(self._estimator, name)


def sub_table(table, candidates: np.ndarray):
    """`table` with only the viewpoints `candidates` (V',), in that order; metadata shared."""
    idx = np.asarray(candidates, dtype=np.int64)
    return dataclasses.replace(
        table,
        log_weights=np.ascontiguousarray(table.log_weights[:, idx]),
        means=np.ascontiguousarray(table.means[:, idx]),
        covariances=np.ascontiguousarray(table.covariances[:, idx]),
    )


class ExhaustiveSearch:
    """Scores every candidate."""

    name = "exhaustive"

    def totals(self, score: Callable, estimator, costs: np.ndarray) -> np.ndarray:
        """(V,) score + cost of every candidate; `score(estimator)` → (V,) the criterion's scores."""
        return score(estimator) + costs


class CoarseToFineSearch:
    """Scores each cell's middle candidate, then every member of the `refine` most promising cells (see
    the module docstring). Candidates left unscored total +inf.

    Args: n_viewpoints V; cells (default √(refine·V)); refine: cells whose members are all scored (≥ 1).
    """

    name = "coarse_to_fine"

    def __init__(self, n_viewpoints: int, cells: int | None = None, refine: int = 2):
        if refine < 1:
            raise ValueError(f"refine must be ≥ 1, got {refine}")
        n_cells = default_cells(n_viewpoints, refine) if cells is None else int(cells)
        self.cells = cells_of(n_viewpoints, n_cells)
        self.refine = min(int(refine), n_cells)
        self.middles = np.array([c[(len(c) - 1) // 2] for c in self.cells])
        self.rests = [c[c != m] for c, m in zip(self.cells, self.middles, strict=True)]
        self._tables: dict[int, tuple[object, object, list]] = {}  # id(table) → (table, middles', rests')

    def _restricted(self, table):
        """The sub-tables of the middles and of each cell's other members, built once per table."""
        hit = self._tables.get(id(table))
        if hit is None or hit[0] is not table:
            hit = (table, sub_table(table, self.middles), [sub_table(table, r) if r.size else None for r in self.rests])
            self._tables = {id(table): hit}
        return hit[1], hit[2]

    def totals(self, score: Callable, estimator, costs: np.ndarray) -> np.ndarray:
        """(V,) score + cost of the scored candidates, +inf elsewhere; `score(estimator)` → its scores."""
        middles, rests = self._restricted(estimator.table)
        out = np.full(costs.shape, np.inf)
        out[self.middles] = score(OnCandidates(estimator, middles)) + costs[self.middles]
        cheapest = np.array([costs[c].min() for c in self.cells])
        bound = out[self.middles] - costs[self.middles] + cheapest
        for i in np.argsort(bound, kind="stable")[: self.refine]:
            if rests[i] is not None:
                out[self.rests[i]] = score(OnCandidates(estimator, rests[i])) + costs[self.rests[i]]
        return out


def build_search(name: str, n_viewpoints: int, cells: int | None = None, refine: int = 2):
    """The search `name` (one of `SEARCHES`) over `n_viewpoints` candidates."""
    if name == "exhaustive":
        return ExhaustiveSearch()
    if name == "coarse_to_fine":
        return CoarseToFineSearch(n_viewpoints, cells, refine)
    raise ValueError(f"unknown search {name!r}; known: {', '.join(SEARCHES)}")
