"""State estimators behind one interface (`base`): the Gaussian-mixture belief (`gmm`, the paper's) and the
particle filter (`particles`). Imports `core`, `models` and the rest of `filtering` only."""

from avp_cli.filtering.estimators.base import Estimator
from avp_cli.filtering.estimators.gmm import GmmEstimator
from avp_cli.filtering.estimators.particles import ParticleEstimator

__all__ = ["Estimator", "GmmEstimator", "ParticleEstimator"]
