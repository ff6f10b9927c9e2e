"""avp: active object detection with parametric Gaussian-mixture viewpoint planning."""

from avp_cli.belief import Belief
from avp_cli.mixture import GaussianMixture

__all__ = ["Belief", "GaussianMixture", "__version__"]
__version__ = "0.1.0"
