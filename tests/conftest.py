"""Shared fixtures: small trained configs, built once per test session.

`tiny_two_objects` is `configs/two_objects.yaml` with few likelihood samples (3000), two components and at
most 6 views: two classes, so class probabilities and the mixed-state entropy are exercised.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml
from helpers import ROOT
from hypothesis import settings

from avp_cli.config.load import load_config
from avp_cli.config.schema import Config
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.run.trials import TrialSetup
from avp_cli.sensors.synthetic.training import train_likelihoods

# Property tests draw the same examples on every machine and run (a fresh CI clone has no example database),
# so that a failure reproduces and a passing run means the same everywhere.
settings.register_profile("avp", derandomize=True)
settings.load_profile("avp")


@dataclass(frozen=True)
class Trained:
    """A small config written to disk, its trained likelihoods (in memory and saved) and the raw YAML data."""

    data: dict
    config_path: Path
    config: Config
    table: LikelihoodTable
    likelihoods: Path

    def setup(self, **trials) -> TrialSetup:
        """A trial setup, with `trials.*` keys (e.g. max_views) or `stop` keys overridden."""
        d = copy.deepcopy(self.data)
        stop = trials.pop("stop", {})
        d["trials"].update(trials)
        d["trials"]["stop"].update(stop)
        cfg = Config.model_validate(d)
        return TrialSetup.build(cfg, self.table)


def _trained(tmp_path_factory, name: str, **likelihood) -> Trained:
    d = yaml.safe_load((ROOT / "configs" / f"{name}.yaml").read_text())
    d["likelihood"].update(likelihood)
    d["trials"]["max_views"] = 6
    work = tmp_path_factory.mktemp(f"tiny_{name}")
    path = work / f"{name}.yaml"
    path.write_text(yaml.safe_dump(d))
    cfg = load_config(path)
    table = train_likelihoods(cfg)
    lik = work / f"{name}.npz"
    table.save(lik)
    return Trained(d, path, cfg, table, lik)


@pytest.fixture(scope="session")
def tiny_two_objects(tmp_path_factory) -> Trained:
    return _trained(tmp_path_factory, "two_objects", samples=3000, max_components=2)


# ---- the runner's tiny config (tests/helpers/tiny_run.py): run-trials, resume, outputs, engines


@pytest.fixture(scope="session")
def tiny_trained(tmp_path_factory) -> tuple[Path, Path]:
    """(config path, likelihood path) of `tiny_run.tiny_config_dict`, trained once per session."""
    from helpers.tiny_run import trained_tiny

    return trained_tiny(tmp_path_factory)


@pytest.fixture
def tiny_dir(tmp_path, tiny_trained, monkeypatch) -> Path:
    """The working directory, with tiny.yaml and data/likelihoods/tiny.npz (the default paths)."""
    from helpers.tiny_run import tiny_work

    return tiny_work(tmp_path, tiny_trained, monkeypatch)


@pytest.fixture(scope="session")
def tiny_reference(tmp_path_factory, tiny_trained) -> tuple:
    """(results, steps, summary) of an uninterrupted run of trials 0..5 with a steps file, 2 workers."""
    from helpers.tiny_run import reference_run

    return reference_run(tmp_path_factory)
