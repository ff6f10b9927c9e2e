"""A synthetic experiment's config: the pydantic schema (`schema`; with the base model and the trial sections'
accessors every kind's config shares), the cross-field checks (`checks`), reading and validating a file
(`load`), messages with key paths shared by every schema (`messages`), ``KEY=VALUE`` overrides
(`overrides`), the candidate viewpoint sets (`viewpoints`). Imports `core`, `io` and `planning` (the method
names) only.

`Config`, `load_config` and `validated` are importable from here."""

from avp_cli.config.load import load_config, validated
from avp_cli.config.schema import Config

__all__ = ["Config", "load_config", "validated"]
