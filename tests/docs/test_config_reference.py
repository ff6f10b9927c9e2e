"""docs/config.md, the config reference generated from the pydantic schemas: up to date, covering every key
the shipped configs use, and rendering a key's type, default, bounds and rules as the schema states them."""

from __future__ import annotations

from typing import Literal

import pytest
import yaml
from helpers import ROOT
from pydantic import BaseModel, Field, model_validator
from typer.testing import CliRunner

from avp_cli.cli.commands.config_reference import page
from avp_cli.cli.main import app
from avp_cli.config.reference import check_rules, model_reference

PAGE = ROOT / "docs" / "config.md"


def test_the_checked_in_page_is_the_generated_one():
    assert PAGE.read_text() == page(), "docs/config.md is stale: run `avp config-reference > docs/config.md`"


def test_the_command_prints_the_page():
    result = CliRunner().invoke(app, ["config-reference"])
    assert result.exit_code == 0, result.output
    assert result.stdout == page()


def _keys(data, prefix: str = "") -> set[str]:
    """Dotted key paths of a YAML mapping, list items as ``[]``; mappings keyed by data (faces, regions,
    prior dims) stop at their key."""
    out = set()
    for k, v in data.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        out.add(key)
        if key.endswith(("faces", "region", "true_pose_region", "prior.mean", "prior.std")):
            continue
        if isinstance(v, dict):
            out |= _keys(v, key)
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                out |= _keys(item, key + "[]")
    return out


@pytest.mark.parametrize(
    ("config", "part"),
    [("octagon.yaml", "## Synthetic"), ("zoo/hexagon_green.yaml", "## Synthetic"), ("jam_tin.yaml", "## Image")],
)
def test_every_key_of_a_shipped_config_is_documented_in_its_part(config, part):
    text = PAGE.read_text()
    start = text.index(part)
    end = text.find("\n## ", start + 1)
    section = text[start : end if end > 0 else None]
    documented = {line.split("`")[1] for line in section.splitlines() if line.startswith("| `")}
    keys = _keys(yaml.safe_load((ROOT / "configs" / config).read_text()))
    assert keys - documented == set()


class _Inner(BaseModel):
    """An inner section."""

    kind: Literal["a", "b"] = "a"


class _Toy(BaseModel):
    """A toy section.

    Second paragraph."""

    count: int = Field(ge=2, le=360)
    rate: float = Field(default=0.5, gt=0.0, lt=1.0)
    names: list[str] = Field(default=["x"], min_length=1, max_length=4)
    inner: _Inner = _Inner()

    @model_validator(mode="after")
    def _ordered(self):
        if self.count > 100 and self.rate > 0.9:
            raise ValueError(f"count {self.count} needs rate <= 0.9")
        return self


def test_a_models_keys_render_with_type_default_bounds_and_rules():
    assert model_reference(_Toy, "toy") == [
        "### `toy`",
        "",
        "A toy section.\n\nSecond paragraph.",
        "",
        "Checked on the whole section: count … needs rate <= 0.9.",
        "",
        "| key | type | default | bounds and rules |",
        "|---|---|---|---|",
        "| `toy.count` | integer | required | ≥ 2, ≤ 360 |",
        "| `toy.rate` | number | `0.5` | > 0, < 1 |",
        "| `toy.names` | list of text | `[x]` | at least 1 item, at most 4 items |",
        "| `toy.inner` | section | its keys' defaults | — |",
        "",
        "### `toy.inner`",
        "",
        "An inner section.",
        "",
        "| key | type | default | bounds and rules |",
        "|---|---|---|---|",
        "| `toy.inner.kind` | one of `a`, `b` | `a` | — |",
        "",
    ]


def _toy_check(cfg) -> list[tuple[str, str]]:
    """Two toy rules.

    Not this paragraph."""
    errs = []
    for i, o in enumerate(cfg.objects):
        where = f"objects[{i}]"
        if o.bad:
            errs.append((f"{where}.name", f"name '{o.name}' is bad"))
    why = "a fixed reason"
    errs.append(("camera", why))
    return errs


def test_a_checks_key_paths_and_messages_are_read_from_its_source():
    assert check_rules(_toy_check) == [
        "- Two toy rules.",
        "  - `objects[<i>].name`: name '…' is bad",
        "  - `camera`: a fixed reason",
    ]
