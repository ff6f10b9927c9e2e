"""Reading and validating a synthetic config: the pydantic schema (`avp_cli.config.schema`), then the
cross-field checks (`avp_cli.config.checks`); every problem one line naming the file and the key path."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from pydantic import ValidationError

from avp_cli.config.checks import check
from avp_cli.config.messages import describe, refusal
from avp_cli.config.schema import Config
from avp_cli.errors import UserError
from avp_cli.io.yaml_input import read_yaml

M = TypeVar("M", bound=Config)


def validated_as(
    model: type[M], data: Any, source: str | Path, checks: Callable[[M], list[tuple[str, str]]], example: str = ""
) -> M:
    """`model` of the parsed YAML ``data`` after its cross-field `checks` ((key path, message) problems);
    `UserError` naming ``source`` and the key paths (one line per problem). ``example``: the shipped config
    a non-mapping is pointed to (``configs/octagon.yaml``), if any."""
    if not isinstance(data, dict):
        see = f" (see {example})" if example else ""
        raise UserError(f"{source}: <top level>: the config must be a mapping of keys{see}")
    try:
        cfg = model.model_validate(data)
    except ValidationError as exc:
        raise refusal(str(source), [describe(e, model) for e in exc.errors(include_url=False)]) from None
    problems = checks(cfg)
    if problems:
        raise refusal(str(source), problems)
    return cfg


def validated(data: Any, source: str | Path) -> Config:
    """`Config` of the parsed YAML ``data`` after every check; `UserError` naming ``source`` and key paths."""
    return validated_as(Config, data, source, check, "configs/octagon.yaml")


def load_config(path: str | Path) -> Config:
    """Read and validate a YAML config. Raises `UserError` (one line per problem, naming file and key
    path).
    """
    return validated(read_yaml(path, "config file"), path)
