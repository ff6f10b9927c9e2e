"""`--set` values are read as a config file is (`avp_cli.io.yaml_input.load_text`): the same limits (an alias
bomb refused at once) and the same messages, naming the --set item; exit 2, nothing written."""

from __future__ import annotations

import pytest
from helpers.tiny_run import tree_digests
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.config.overrides import parse_value
from avp_cli.errors import shown


def _flow_alias_bomb(levels: int, width: int = 10) -> str:
    """One line of flow YAML (a ``--set`` value) whose anchors expand to width**levels strings."""
    text = f"&b0 [{', '.join(['lol'] * width)}]"
    for i in range(1, levels + 1):
        text = f"[{text}, &b{i} [{', '.join([f'*b{i - 1}'] * width)}]]"
    return text


def test_an_alias_bomb_in_a_set_value_is_refused_as_in_a_config_file(tiny_dir):
    bomb = _flow_alias_bomb(6)  # 10^6 values once expanded
    item = f"planner.criterion={bomb}"
    before = tree_digests(tiny_dir)
    result = CliRunner().invoke(app, ["sweep", "tiny.yaml", "--set", item, "--no-progress"])
    assert result.exit_code == 2
    assert result.stderr == (
        f"error: --set {item}: {shown(bomb)} is not a valid value (invalid YAML at line 1, column 1: more than "
        "100,000 values once the aliases (*name) are expanded)\n"
    )
    assert tree_digests(tiny_dir) == before


def test_a_set_value_is_read_by_the_config_files_reader():
    assert parse_value("{x: 0, y: [1, 2]}") == {"x": 0, "y": [1, 2]}
    with pytest.raises(ValueError) as err:
        parse_value("{a: 1, a: 2}")
    assert str(err.value) == (
        "'{a: 1, a: 2}' is not a valid value (invalid YAML at line 1, column 8: duplicate key 'a' (first at line 1))"
    )
