"""Viewpoint planning: criteria that score candidate viewpoints, apart from the choosers that pick one.

`base` (the `Criterion` and `Strategy` interfaces), `choosers` (the greedy rule of eq. 13 and the random
baseline), `gmm_entropy` (the paper's criterion), `particle_entropy` (the same on particles),
`mutual_information` (Monte Carlo, either estimator), `expected_entropy` (the entropy bound averaged over the
detection outcomes), `lookahead` (two steps), `sparse_expected_entropy` (for thousands of feature types; its
compiled loop in `sparse_kernel`), `search` (which candidates a greedy chooser scores: all, or coarse to
fine). Names and factories: `avp_cli.planning.methods`. Imports `core`, `kernels`, `models` and `filtering`
only.
"""

from avp_cli.planning.base import Criterion, Strategy
from avp_cli.planning.choosers import GreedyChooser, RandomChooser

__all__ = ["Criterion", "GreedyChooser", "RandomChooser", "Strategy"]
