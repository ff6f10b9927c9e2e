"""Viewpoint strategies behind one interface: `random` (the baseline) and `planned` (the paper's eq. 13)."""

from avp_cli.planning.base import Strategy
from avp_cli.planning.baseline import RandomStrategy
from avp_cli.planning.planned import EntropyPlanner, predicted_detection_probability

STRATEGIES = ("random", "planned")

__all__ = ["STRATEGIES", "EntropyPlanner", "RandomStrategy", "Strategy", "predicted_detection_probability"]
