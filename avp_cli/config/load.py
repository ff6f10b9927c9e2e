"""Reading and validating a synthetic config: the pydantic schema (`avp_cli.config.schema`), then the
cross-field checks (`avp_cli.config.checks`); every problem one line naming the file and the key path."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import ValidationError
from pydantic_core import ErrorDetails

from avp_cli.config.checks import check
from avp_cli.config.messages import describe, refusal
from avp_cli.config.schema import Config
from avp_cli.errors import UserError
from avp_cli.io.yaml_input import read_yaml


def _fmt_error(err: ErrorDetails) -> tuple[str, str]:
    """(dotted key path, message) of one pydantic error of `Config` (`avp_cli.config.messages.describe`)."""
    return describe(err, Config)


def validated(data: Any, source: str | Path) -> Config:
    """`Config` of the parsed YAML ``data`` after every check; `UserError` naming ``source`` and key paths."""
    if not isinstance(data, dict):
        raise UserError(f"{source}: <top level>: the config must be a mapping of keys (see configs/octagon.yaml)")
    try:
        cfg = Config.model_validate(data)
    except ValidationError as exc:
        raise refusal(str(source), [_fmt_error(e) for e in exc.errors(include_url=False)]) from None
    problems = check(cfg)
    if problems:
        raise refusal(str(source), problems)
    return cfg


def load_config(path: str | Path) -> Config:
    """Read and validate a YAML config. Raises `UserError` (one line per problem, naming file and key
    path).
    """
    return validated(read_yaml(path, "config file"), path)
