"""The registry of experiment kinds: which kind a config is, and the hooks the runner calls through it.

Each kind (`avp_cli.sensors.base.ExperimentKind`) lives in its folder — the synthetic prism sensor's
(`avp_cli.sensors.synthetic.kind`, §VI.A) and the image experiment's (`avp_cli.sensors.image.kind`, §VI.B)
— and is registered by one line in `KINDS`. A YAML mapping is of the first kind in `KINDS` that claims it
(an image config has a ``detection:`` section); the synthetic kind, the default, takes any other. The
functions below are the hooks of a config's kind, for the modules that hold a config and not its kind:
loading, re-validating an edited copy, the job's config as data, checking the trained files, the methods a
kind runs, and the trial setup a worker builds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from avp_cli.errors import UserError
from avp_cli.io.yaml_input import read_yaml
from avp_cli.planning.methods import own_choosers
from avp_cli.sensors.base import ExperimentKind, NotTrained
from avp_cli.sensors.image.kind import ImageKind
from avp_cli.sensors.synthetic.kind import SyntheticKind
from avp_cli.sensors.tabletop.kind import TabletopKind

__all__ = [
    "DEFAULT",
    "KINDS",
    "NotTrained",
    "check_run",
    "check_trained",
    "from_job",
    "job_config",
    "kind_of",
    "load",
    "revalidated",
    "trial_setup",
]

DEFAULT = "synthetic"  # the kind of a config that no other kind claims
KINDS: dict[str, ExperimentKind] = {"synthetic": SyntheticKind(), "image": ImageKind(), "tabletop": TabletopKind()}


def kind_of(config: Any) -> ExperimentKind:
    """The kind of a YAML mapping (or a job's config data): the first kind in `KINDS` but the default that
    claims it, else the default; of a validated config: the kind whose `config_type` it is."""
    if isinstance(config, dict):
        for name, kind in KINDS.items():
            if name != DEFAULT and kind.claims(config):
                return kind
        return KINDS[DEFAULT]
    for kind in KINDS.values():
        if type(config) is kind.config_type:
            return kind
    raise TypeError(f"no experiment kind has configs of type {type(config).__name__}")


def load(path: str | Path):
    """The validated config of the YAML at `path`, of the kind that claims it."""
    data = read_yaml(path, "config file")
    kind = kind_of(data) if isinstance(data, dict) else KINDS[DEFAULT]
    return kind.validated(data, path)


def revalidated(cfg, data: dict, source: str):
    """`data` (an edited `cfg.model_dump(mode="json")`) validated as a config of `cfg`'s kind."""
    return kind_of(cfg).revalidated(cfg, data, source)


def job_config(cfg) -> dict:
    """The config as data for a worker (`from_job`)."""
    return kind_of(cfg).job_config(cfg)


def from_job(data: dict):
    """The config of `job_config` data."""
    return kind_of(data).from_job(data)


def check_trained(cfg, config_path: str | Path, likelihoods: Path) -> None:
    """Refuse a missing or stale trained file (`ExperimentKind.check_trained`; `NotTrained` when the kind
    trains a missing one on demand)."""
    kind_of(cfg).check_trained(cfg, config_path, likelihoods)


def check_run(cfg, methods, steps_out, config_path: str = "the config") -> None:
    """Refuse a search other than the exhaustive one with a planner that chooses by itself (the lookahead)
    or is a kind's own criterion, a criterion of another kind, and what the config's kind does not run."""
    own = kind_of(cfg)
    criteria = {p: k for k in KINDS.values() for p in k.criteria}
    chooses_itself = own_choosers()
    search = cfg.planner.search
    if search != "exhaustive":
        for m in methods:
            if m.strategy != "random" and (m.criterion in criteria or m.criterion in chooses_itself):
                raise UserError(
                    f"{config_path}: planner.search {search} applies to the greedy criteria over the "
                    f"likelihood table, not to --planner {m.criterion} (use planner.search: exhaustive)"
                )
    for m in methods:
        owner = criteria.get(m.criterion)
        if owner is not None and owner is not own:
            raise UserError(f"--planner {m.criterion} {owner.criteria_need}")
    own.check_run(cfg, methods, steps_out, config_path)


def trial_setup(cfg, likelihoods: str | Path, backend: str = "numpy"):
    """The trial setup of `cfg` and its trained file (`ExperimentKind.trial_setup`)."""
    return kind_of(cfg).trial_setup(cfg, likelihoods, backend)
