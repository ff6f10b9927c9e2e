"""The one place that tells the two kinds of experiment config apart (`avp run-trials`, and the loading of
`train-likelihoods`, `sweep` and `bench`).

A YAML with a ``detection:`` section (the precomputed detection grid) is an image experiment (the paper's
§VI.B, `avp_cli.sensors.image.settings.ImageConfig`); any other is the synthetic prism sensor's
(`avp_cli.config.schema.Config`, §VI.A). Everything the runner does differently for them goes through here:
loading, re-validating an edited copy, the job's config as data, checking the trained files, the methods a
kind supports, and the trial setup a worker builds.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from avp_cli.config.load import validated
from avp_cli.config.schema import Config
from avp_cli.errors import UserError
from avp_cli.io.yaml_input import read_yaml
from avp_cli.planning.methods import OWN_CHOOSERS
from avp_cli.planning.sparse_expected_entropy import SparseExpectedEntropyCriterion

IMAGE_SECTION = "detection"
IMAGE_CRITERIA = (SparseExpectedEntropyCriterion.name,)  # the criteria of the image estimator
_SOURCE = "_source"  # the config file's path, carried in a job's config data (image paths are relative to it)


def is_image(cfg_or_data: Any) -> bool:
    if isinstance(cfg_or_data, dict):
        return IMAGE_SECTION in cfg_or_data
    return not isinstance(cfg_or_data, Config)


def load(path: str | Path):
    """The validated config of the YAML at `path`: an `ImageConfig` or a `Config` (see the module docstring)."""
    data = read_yaml(path, "config file")
    if isinstance(data, dict) and is_image(data):
        from avp_cli.sensors.image.settings import image_validated

        return image_validated(data, Path(path))
    return validated(data, path)


def revalidated(cfg, data: dict, source: str):
    """`data` (an edited `cfg.model_dump(mode="json")`) validated as a config of `cfg`'s kind."""
    if is_image(cfg):
        from avp_cli.sensors.image.settings import image_validated

        try:
            return image_validated(data, cfg.source)
        except UserError as exc:
            raise UserError(f"{source}: {exc}") from None
    return validated(data, source)


def job_config(cfg) -> dict:
    """The config as data for a worker (`from_job`): its dump, with the file's path for an image config."""
    data = cfg.model_dump(mode="json")
    if is_image(cfg):
        data[_SOURCE] = str(cfg.source)
    return data


def from_job(data: dict):
    """The config of `job_config` data."""
    if is_image(data):
        from avp_cli.sensors.image.settings import image_validated

        data = dict(data)
        return image_validated(data, data.pop(_SOURCE, "<config>"))
    return Config.model_validate(data)


class NotTrained(UserError):
    """The likelihood file of a (non-image) config does not exist: `avp train-likelihoods` would make it."""


def check_trained(cfg, config_path: str | Path, likelihoods: Path) -> None:
    """Refuse a missing or stale likelihood file (and, for images, a missing detection grid); `NotTrained`
    when the likelihood file of a non-image config does not exist (nothing at its path, not even a link)."""
    if is_image(cfg):
        from avp_cli.sensors.image.trials import trained_files

        trained_files(cfg, likelihoods, str(config_path))
        return
    from avp_cli.models.likelihood import load_trained

    try:
        load_trained(cfg, config_path, likelihoods)
    except UserError as exc:
        if os.path.lexists(likelihoods):
            raise
        raise NotTrained(str(exc)) from None


def check_run(cfg, methods, steps_out, config_path: str = "the config") -> None:
    """Refuse methods or outputs that the config's kind does not support, and a search other than the
    exhaustive one with a planner that chooses by itself (the lookahead) or scores the image feature types."""
    search = cfg.planner.search
    if search != "exhaustive":
        for m in methods:
            if m.strategy != "random" and (m.planner in IMAGE_CRITERIA or m.planner in OWN_CHOOSERS):
                raise UserError(f"{config_path}: planner.search {search} applies to the greedy criteria over the "
                                f"likelihood table, not to --planner {m.planner} (use planner.search: exhaustive)")
    if is_image(cfg):
        for m in methods:
            if m.estimator != "gmm":
                raise UserError(f"the image experiment runs the gmm estimator only (got --estimator {m.estimator})")
            if m.strategy != "random" and m.planner not in IMAGE_CRITERIA:
                raise UserError(f"the image experiment plans with {', '.join(IMAGE_CRITERIA)} (got --planner "
                                f"{m.planner}): the paper's estimated observation is empty with thousands of "
                                "rarely matched feature types")
        return
    for m in methods:
        if m.planner in IMAGE_CRITERIA:
            raise UserError(f"--planner {m.planner} plans over image feature types; it needs an image config "
                            "(e.g. configs/jam_tin.yaml)")


def trial_setup(cfg, likelihoods: str | Path, backend: str = "numpy"):
    """The `TrialSetup` (synthetic) or `ImageTrialSetup` of `cfg` and its likelihood file."""
    if is_image(cfg):
        from avp_cli.sensors.image.trials import ImageTrialSetup, trained_files

        model, grid = trained_files(cfg, likelihoods, str(cfg.source))
        return ImageTrialSetup.build(cfg, model, grid, backend)
    from avp_cli.models.likelihood import LikelihoodTable
    from avp_cli.sensors.synthetic.trials import TrialSetup

    return TrialSetup.build(cfg, LikelihoodTable.load(likelihoods), backend=backend)
