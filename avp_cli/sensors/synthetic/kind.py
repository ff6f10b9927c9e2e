"""The synthetic prism experiment as an experiment kind (`avp_cli.sensors.base.ExperimentKind`): a config of
`avp_cli.config.schema.Config` (the default kind: any YAML no other kind claims), its likelihood table trained
by sampling the sensor (`training`), the trial setup with that sensor (`trials.TrialSetup`).

A kind that differs only in its sensor subclasses `SyntheticKind` and overrides `config_type`, `claims`,
`validated` and `sensor`: training and trials then sample its sensor.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

from avp_cli.config.load import validated
from avp_cli.config.schema import Config
from avp_cli.errors import UserError
from avp_cli.sensors.base import ExperimentKind, NotTrained, Training

HASH_DIGITS = 12  # of a trained likelihood file's config hash in the name of a sweep's cache file


class SyntheticKind(ExperimentKind):
    """The prism sensor's configs (the paper's §VI.A): one likelihood table per config."""

    name = "synthetic"
    config_type: type[Config] = Config
    peers = True

    def claims(self, data: dict) -> bool:
        return True  # the default: `kinds.kind_of` asks it last

    def validated(self, data: Any, source: str | Path) -> Config:
        return validated(data, source)

    def sensor(self, cfg):
        """The simulated sensor that training samples and trials observe (`SyntheticSensor`)."""
        from avp_cli.sensors.synthetic.sensor import SyntheticSensor

        return SyntheticSensor.from_config(cfg)

    def check_trained(self, cfg, config_path: str | Path, likelihoods: Path) -> None:
        from avp_cli.models.likelihood import load_trained

        try:
            load_trained(cfg, config_path, likelihoods)
        except UserError as exc:
            if os.path.lexists(likelihoods):
                raise
            raise NotTrained(str(exc)) from None

    def stale(self, cfg, path: Path) -> str | None:
        from avp_cli.models.likelihood import retrain_reason

        return retrain_reason(cfg, path)

    def fit(self, cfg, progress: bool = False):
        from avp_cli.sensors.synthetic.training import train_likelihoods

        return train_likelihoods(cfg, progress=progress, sensor=self.sensor(cfg))

    def train(self, cfg, request: Training) -> None:
        """The table, its summary (components, spread, worst calibration) and its fidelity warnings (stderr);
        with ``plot`` two PNGs per object × feature: the fit against the sensor (`fit.write_fit_figures`) and the
        2σ extents (`avp_cli.models.plots.plot_likelihoods`)."""
        from avp_cli.sensors.synthetic.training import summary

        target = request.target
        if request.if_needed and target.is_file():
            reason = self.stale(cfg, target)
            if reason is None:
                request.say_up_to_date(cfg)
                return
            print(f"{target} {reason}: retraining", file=sys.stderr)

        def fit():
            try:
                return self.fit(cfg, progress=request.progress)
            except UserError as exc:  # a config that validates but from which nothing can be learnt
                raise UserError(f"{request.config_path}: {exc}") from None

        table, elapsed = request.fit_and_save(fit)
        request.echo(summary(table))
        request.echo(f"wrote {target} in {elapsed:.1f} s (config hash {table.metadata['config_hash'][:12]})")
        for line in table.metadata.get("warnings", []):  # fidelity where the trials happen
            print(line, file=sys.stderr)
        if request.plot is not None:
            request.draw(lambda plot: f"{len(self._figures(cfg, table, plot))} figures to {plot}")

    def _figures(self, cfg, table, plot: Path) -> list[Path]:
        """The fit figures (fitted against true detection probability) and the 2σ figures, written into `plot`."""
        from avp_cli.models.plots import plot_likelihoods
        from avp_cli.sensors.synthetic.fit import write_fit_figures

        return write_fit_figures(cfg, table, plot, self.sensor(cfg)) + plot_likelihoods(table, cfg, plot)

    def setup(self, cfg, table, backend: str = "numpy"):
        """The `TrialSetup` of `cfg` with the likelihood table `table` and this kind's sensor."""
        from avp_cli.sensors.synthetic.trials import TrialSetup

        return TrialSetup.build(cfg, table, backend, sensor=self.sensor(cfg))

    def trial_setup(self, cfg, likelihoods: str | Path, backend: str = "numpy"):
        from avp_cli.models.likelihood import LikelihoodTable

        return self.setup(cfg, LikelihoodTable.load(likelihoods), backend)

    def bench_setup(self, cfg, config_path: Path, likelihoods: Path | None, backend: str):
        from avp_cli.models.likelihood import load_trained

        return self.setup(cfg, load_trained(cfg, config_path, likelihoods), backend)

    def load_trained(self, cfg, config_path: str | Path, path: Path):
        """The trained file of `cfg` at `path`; `UserError` (naming `config_path`) when it does not serve `cfg`."""
        from avp_cli.models.likelihood import load_trained

        return load_trained(cfg, config_path, path)

    def sweep_likelihoods(self, base, cfg, base_file: Path, config_path: str, index: int, given: bool) -> Path:
        """The base file when `cfg` trains like `base` (a default one that is missing is trained like a cache
        file; a `given` one must exist), else the cache file ``DIR/NAME-HASH.npz`` beside it (refused when it
        exists but does not serve `cfg`)."""
        if cfg.likelihood_hash() == base.likelihood_hash():
            if given or os.path.lexists(base_file):
                self.load_trained(cfg, config_path, base_file)
            return base_file
        path = base_file.parent / f"{cfg.name}-{cfg.likelihood_hash()[:HASH_DIGITS]}.npz"
        if path.exists() and (reason := self.stale(cfg, path)) is not None:
            raise UserError(f"{path} (the likelihoods of sweep run {index}) {reason}; delete it to retrain it")
        return path

    def observation_text(self, cfg, detected) -> str:
        """The detected features' names joined by ';'."""
        return ";".join(f for f, d in zip(cfg.feature_names, detected, strict=True) if d)
