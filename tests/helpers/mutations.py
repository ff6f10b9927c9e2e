"""Edits of a config's data (the dict a YAML file loads to) for the tests of bad input, and their check."""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml
from typer.testing import CliRunner

from avp_cli.cli.main import app


def set_at(path: Sequence[Any], value: Any) -> Callable[[dict], None]:
    """A mutation setting data[path] = value (path: tuple of keys / indices)."""

    def mutate(data: dict) -> None:
        node: Any = data
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value

    return mutate


def assert_training_refused(tmp_path: Path, base: dict, mutate: Callable[[dict], None], message: str) -> None:
    """`base` edited by `mutate` and written to tmp_path/bad.yaml: `avp train-likelihoods` exits 2 with
    ``error: FILE: message`` (``{cfg}`` in `message` is that file), no traceback, and writes nothing beside it."""
    data = copy.deepcopy(base)
    mutate(data)
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / "lik" / "out.npz"
    result = CliRunner().invoke(app, ["train-likelihoods", str(cfg), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert result.stderr == f"error: {cfg}: {message.format(cfg=cfg)}\n"
    assert "Traceback" not in result.output
    assert list(tmp_path.iterdir()) == [cfg]
