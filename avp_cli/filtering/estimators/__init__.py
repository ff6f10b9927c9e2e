"""State estimators behind one interface: the Gaussian-mixture belief (the paper's) and the particle filter."""

from avp_cli.filtering.estimators.base import Estimator
from avp_cli.filtering.estimators.gmm import GmmEstimator
from avp_cli.filtering.estimators.particles import ParticleEstimator

__all__ = ["Estimator", "GmmEstimator", "ParticleEstimator"]
