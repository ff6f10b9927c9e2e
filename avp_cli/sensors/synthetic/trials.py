"""The synthetic kind's trial setup: the resolved config, the likelihood table and the simulated sensor,
built once per process (`TrialSetup`), the truth a trial draws first from its stream (`draw_truth`) and the
path a viewpoint sequence walks (`path_length`). A kind whose truth or path differs overrides the setup's
`draw_truth` / `path_length` (the table-top's)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from avp_cli.config.schema import Config, TrialSections
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.planning.methods import Method, build_estimator, build_strategy
from avp_cli.sensors.synthetic.sensor import SyntheticSensor


@dataclass
class TrialSetup:
    """Everything a trial needs, built once per process from the resolved config and the likelihoods."""

    config: Config
    table: LikelihoodTable
    sensor: SyntheticSensor
    likelihood_cache: dict = field(default_factory=dict)
    backend: str = "numpy"  # of the GMM estimator and its criterion: numpy | numba (`avp_cli.filtering.backend`)

    @cached_property
    def prior(self):
        """The prior of one class (`Config.prior_mixture`, a `GaussianMixture`), built once per setup."""
        return self.config.prior_mixture()

    @classmethod
    def build(
        cls, config: Config, table: LikelihoodTable, backend: str = "numpy", sensor: SyntheticSensor | None = None
    ) -> TrialSetup:
        """The setup of `config` and `table` observing `sensor` (default the config's `SyntheticSensor`)."""
        return cls(config, table, SyntheticSensor.from_config(config) if sensor is None else sensor, backend=backend)

    def estimator(self, method: Method, rng: np.random.Generator | None = None):
        """A fresh estimator at the prior (`avp_cli.planning.methods`); `rng` drives a particle filter."""
        return build_estimator(self, method, np.random.default_rng([self.config.seed]) if rng is None else rng)

    def strategy(self, method: Method):
        """The viewpoint strategy of `method` with the config's revisit penalty (`avp_cli.planning.methods`)."""
        return build_strategy(self, method)

    def observer(self, truth: Truth, rng: np.random.Generator):
        """The trial's sensor: viewpoint index → detections (F,) bool, drawn from the trial's stream `rng`."""
        return lambda viewpoint: self.sensor.observe(truth.object_index, truth.pose, viewpoint, rng)

    def true_detection_probabilities(self, truth: Truth) -> np.ndarray:
        """(V, F) the sensor's probability of detecting each feature from each viewpoint at the truth (what
        only the oracle strategy reads)."""
        return self.sensor.detection_probability_of(truth.object_index, np.asarray(truth.pose, dtype=float)[None])[0]

    def draw_truth(self, rng: np.random.Generator) -> Truth:
        """The trial's truth, the first draws of its stream (`draw_truth`)."""
        return draw_truth(self.config, rng)

    def path_length(self, sequence: Sequence[int]) -> float:
        """Metres walked along `sequence` (`path_length` between the viewpoints' positions)."""
        return path_length(self.sensor.viewpoints, sequence)


@dataclass(frozen=True)
class Truth:
    object_index: int
    pose: np.ndarray  # (D,) metres / radians
    start_viewpoint: int


def draw_truth(cfg: TrialSections, rng: np.random.Generator) -> Truth:
    """True class uniform over objects, position uniform in `trials.true_pose_region`, angles uniform, start uniform."""
    obj = int(rng.integers(len(cfg.objects)))
    region = cfg.trials.true_pose_region
    pose = np.array(
        [
            rng.uniform(0.0, 2 * np.pi) if periodic else rng.uniform(*region[name])
            for name, periodic in zip(cfg.dim_names, cfg.periodic, strict=True)
        ]
    )
    return Truth(obj, pose, int(rng.integers(cfg.n_viewpoints)))


def path_length(poses: np.ndarray, sequence: Sequence[int]) -> float:
    """Metres travelled along straight lines between the positions (V, ≥2) of consecutive viewpoints."""
    xy = poses[np.asarray(sequence, dtype=int), :2]
    return float(np.sqrt(((xy[1:] - xy[:-1]) ** 2).sum(-1)).sum())
