"""What a trial of the image experiment needs, built once per process: the config, the running sensor (the
trained model and the cached detection grid), and the estimator and strategies of its methods.

`avp_cli.run.trials.run_trial_thresholds` runs it like the synthetic setup: `observer` draws the trial's condition
variant (light, blur, noise, occluder) once from the trial's stream, right after the truth, so that every
method of a trial sees the same conditions (the paired design).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from avp_cli.errors import UserError
from avp_cli.filtering.belief import Belief
from avp_cli.planning.methods import Method, build_strategy, check
from avp_cli.planning.sparse_expected_entropy import SparseExpectedEntropyCriterion
from avp_cli.sensors.image import IMAGE_CRITERIA
from avp_cli.sensors.image.estimator import ImageGmmEstimator
from avp_cli.sensors.image.grid import DetectionGrid, grid_path
from avp_cli.sensors.image.sensor import ImageSensor
from avp_cli.sensors.image.train import ImageModel, load_trained
from avp_cli.sensors.synthetic.trials import Truth, draw_truth, path_length

if TYPE_CHECKING:
    from avp_cli.sensors.image.settings import ImageConfig


def trained_files(cfg, likelihoods: str | Path | None, config_path: str) -> tuple[ImageModel, Path]:
    """The trained model at `likelihoods` (None: `train.default_path`) and the path of its cached detection
    grid, refused (`UserError`, with the command that makes them) if missing or made for another config."""
    untested = [
        f"objects[{i}] ({o.name})" for i, o in enumerate(cfg.objects) if o.tin is None and o.test_images is None
    ]
    if untested:
        raise UserError(
            f"{config_path}: {', '.join(untested)}: run-trials needs test views of every object; a "
            "photographed object needs test_images (one photograph per detection-grid cell, see "
            "avp_cli/sensors/image/settings.py TestPhotos)"
        )
    make = f"make experiment-b (or: python benchmarks/bench_images.py {config_path})"
    model = load_trained(cfg, likelihoods, config_path, make)
    grid = grid_path(cfg)
    if not grid.is_file():
        raise UserError(f"the detection grid {grid} of {config_path} is not built yet; build it with: {make}")
    return model, grid


@dataclass
class ImageTrialSetup:
    """The resolved image config and its running sensor; `estimator`/`strategy` as `avp_cli.run.trials.TrialSetup`."""

    config: ImageConfig
    sensor: ImageSensor
    backend: str = "numpy"  # of the estimator (update, merge, mode) and the sparse criterion's posterior entropies
    likelihood_cache: dict = field(default_factory=dict)
    table = None  # no per-viewpoint likelihood table: the sensor's model holds the type likelihoods

    @classmethod
    def build(cls, cfg, model: ImageModel, grid_file: str | Path, backend: str = "numpy") -> ImageTrialSetup:
        return cls(cfg, ImageSensor(cfg, model, DetectionGrid.load(grid_file)), backend)

    def estimator(self, method: Method, rng: np.random.Generator | None = None) -> ImageGmmEstimator:
        """A fresh estimator at the prior (every class equally probable)."""
        check(method)
        if method.estimator != "gmm":
            raise ValueError(f"the image experiment runs the gmm estimator only (got {method.estimator!r})")
        cfg, f = self.config, self.config.filter
        return ImageGmmEstimator(
            Belief.uniform(cfg.prior_mixture(), cfg.object_names),
            self.sensor,
            f.max_components,
            f.prune_below,
            f.merge_distance,
            point=cfg.estimator.point,
            backend=self.backend,
        )

    def strategy(self, method: Method):
        """The random chooser, or the greedy chooser over the sparse criterion (`avp_cli.planning.methods`)."""
        if method.strategy != "random" and method.criterion not in IMAGE_CRITERIA:
            raise ValueError(f"the image experiment plans with {', '.join(IMAGE_CRITERIA)} (got {method.criterion!r})")
        return build_strategy(self, method)

    @cached_property
    def sparse_criterion(self):
        """The `SparseExpectedEntropyCriterion` of this sensor, built once (its azimuth tables take seconds)."""
        p = self.config.planning
        return SparseExpectedEntropyCriterion(
            self.sensor.model.likelihoods,
            self.sensor.camera,
            self.sensor.viewpoints,
            p.type_epsilon,
            p.max_types,
            p.belief_components,
            p.product_components,
            self.config.running.kept_matches,
            self.backend,
            p.stop_weight,
        )

    def draw_truth(self, rng: np.random.Generator) -> Truth:
        """The trial's truth, drawn as the synthetic kind's (`avp_cli.sensors.synthetic.trials.draw_truth`)."""
        return draw_truth(self.config, rng)

    def path_length(self, sequence: Sequence[int]) -> float:
        """Metres walked along `sequence`, straight between the viewpoints' positions."""
        return path_length(self.sensor.viewpoints, sequence)

    def observer(self, truth, rng: np.random.Generator):
        """The trial's sensor: its condition variant drawn now from `rng`, then viewpoint index → `Observation`
        (the grid's real matches, thinned to ``running.kept_matches`` with draws from `rng`)."""
        variant = self.sensor.draw_variant(rng)
        sensor, viewpoints, keep = self.sensor, self.sensor.viewpoints, self.config.running.kept_matches

        def observe(viewpoint: int):
            seen = sensor.observe(truth.object_index, truth.pose, viewpoints[viewpoint], variant)
            return sensor.thinned(seen, rng, keep)

        return observe
