"""Viewpoint planning: criteria that score candidate viewpoints, apart from the choosers that pick one.

`choosers` (the greedy rule of eq. 13 and the random baseline), `gmm_entropy` (the paper's criterion),
`particle_entropy` (the same on particles), `mutual_information` (Monte Carlo, either estimator), `search`
(which candidates a greedy chooser scores: all, or coarse to fine). Names and factories: `avp_cli.planning.methods`.
"""

from avp_cli.planning.base import Criterion, Strategy
from avp_cli.planning.choosers import GreedyChooser, RandomChooser

__all__ = ["Criterion", "GreedyChooser", "RandomChooser", "Strategy"]
