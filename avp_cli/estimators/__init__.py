"""State estimators behind one interface: the Gaussian-mixture belief (the paper's) and, later, particles."""

from avp_cli.estimators.base import Estimator
from avp_cli.estimators.gmm import GmmEstimator

__all__ = ["Estimator", "GmmEstimator"]
