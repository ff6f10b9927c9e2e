"""avp: active object detection with parametric Gaussian-mixture viewpoint planning.

The package is built in layers, each a folder that imports only from the layers below it (`LAYERS`, lowest
first; `tests/test_layers.py` holds the code to it): `core` (the maths on ℝᵐ × Sⁿ), `kernels` (their
compiled mirrors), `io` (files), `models` (likelihood tables), `filtering` (belief and estimators),
`planning` (criteria, choosers, the method registry), `config`, `sensors` (the experiment kinds), `run`
(trials, runner, sweeps, engines), `report`, `studies`, `cli`. The names users import stay here:
`avp_cli.GaussianMixture`, `avp_cli.Belief`, `avp_cli.entropy`, `avp_cli.trials.run_trial`,
`avp_cli.runner.run_trials`, `avp_cli.report`.
"""

from avp_cli.core import entropy
from avp_cli.core.mixture import GaussianMixture
from avp_cli.filtering.belief import Belief
from avp_cli.io.provenance import VERSION as __version__

#: the layers, lowest first; `errors` lies below them all, the modules directly in avp_cli/ above them all
LAYERS = (
    "core",
    "kernels",
    "io",
    "models",
    "filtering",
    "planning",
    "config",
    "sensors",
    "run",
    "report",
    "studies",
    "cli",
)

__all__ = ["Belief", "GaussianMixture", "LAYERS", "__version__", "entropy"]
