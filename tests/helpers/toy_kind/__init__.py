"""A toy third experiment kind, for the tests of the kind registry: the synthetic prisms seen by a detector
that also misses each visible feature with probability ``toy.miss`` (a YAML with a ``toy:`` section).

Its sensor reports a visible feature with d_f·(1 − miss) and an invisible one with fp_f, so the likelihood
table is trained on it (`SyntheticKind.fit` samples `sensor`) and the trials observe it: the real filter,
planner and rows, by one folder and one registry line (``KINDS["toy"] = ToyKind()``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from avp_cli.config.checks import check
from avp_cli.config.load import validated_as
from avp_cli.config.schema import Config, ConfigModel
from avp_cli.sensors.synthetic.kind import SyntheticKind

SECTION = "toy"


class ToySettings(ConfigModel):
    miss: float  # probability in [0, 1) that the detector misses a visible feature


class ToyConfig(Config):
    """A synthetic config with the toy detector's `toy` section (part of what training depends on)."""

    toy: ToySettings

    def _training_dict(self) -> dict[str, Any]:
        return super()._training_dict() | {SECTION: self.toy.model_dump(mode="json")}


def toy_validated(data: Any, source: str | Path) -> ToyConfig:
    """`ToyConfig` of the parsed YAML `data` after the synthetic checks and the toy's; `UserError` naming
    `source` and the key paths."""
    return validated_as(ToyConfig, data, source, _toy_checks)


def _toy_checks(cfg: ToyConfig) -> list[tuple[str, str]]:
    """The synthetic checks, then the toy's: ``toy.miss`` in [0, 1) and leaving every sensor informative."""
    problems = check(cfg)
    miss = cfg.toy.miss
    if not 0.0 <= miss < 1.0:
        problems.append(("toy.miss", f"{miss:g} must be in [0, 1)"))
    else:
        for i, s in enumerate(cfg.sensors):
            if s.detection_probability * (1.0 - miss) <= s.false_positive_probability:
                problems.append(
                    (
                        "toy.miss",
                        f"{miss:g} leaves sensors[{i}] detecting a visible feature no more often than an invisible one",
                    )
                )
    return problems


class ToyKind(SyntheticKind):
    """The synthetic kind with the missing detector: a config class, a claim, a validation and a sensor."""

    name = "toy"
    config_type = ToyConfig
    peers = False  # `avp bench --compare` builds the synthetic sensor

    def claims(self, data: dict) -> bool:
        return SECTION in data

    def validated(self, data: Any, source: str | Path) -> ToyConfig:
        return toy_validated(data, source)

    def sensor(self, cfg: ToyConfig):
        base = super().sensor(cfg)
        return dataclasses.replace(base, detection_probability=base.detection_probability * (1.0 - cfg.toy.miss))
