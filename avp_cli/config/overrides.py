"""``--set KEY=V1,V2,…``: a key path into a config and the values it takes, parsed and checked against the
resolved config (`Config.model_dump(mode="json")`).

* Keys are config paths as in the error messages: ``planner.revisit_penalty``,
  ``sensors[0].detection_probability`` (or ``sensors.0.…``), ``objects[0].faces.3``; an unknown key, an
  index out of range or a path through a number is refused with the keys allowed there.
* Values are split at the commas outside brackets, braces and quotes, and read as numbers (int, else
  float), else as YAML (read as a config file is: `avp_cli.io.yaml_input.load_text`): ``true``/``false``,
  ``[1.0, 1.5]``, ``{x: 0}``, names. A value given twice (1 and 1.0 alike) is refused.
* A scalar for a key that holds a list (``trials.strategies=random,planned``) is a one-element list.
"""

from __future__ import annotations

import contextlib
import copy
import itertools
import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from avp_cli.errors import UserError, shown
from avp_cli.io.yaml_input import YamlProblem, load_text

MAX_POINTS = 4096  # points of one sweep (each is at least one trial per method)
_SEGMENT = re.compile(r"([A-Za-z_][\w-]*)((?:\[\d+\])*)|(\d+)")


@dataclass(frozen=True)
class Setting:
    """One ``--set KEY=V1,V2,…``: the key's path in the config (list indices int, mapping keys str)."""

    text: str  # as typed
    key: str  # canonical: planner.revisit_penalty, sensors[0].detection_probability
    path: tuple[str | int, ...]
    values: tuple  # as parsed; a list key's scalars not yet wrapped
    is_list: bool  # the config holds a list at the key (scalar values become one-element lists)

    def column(self, value) -> str:
        """A value as written in the swept column."""
        if isinstance(value, str):
            return value
        return json.dumps(value, separators=(",", ":"))


def split_values(text: str) -> list[str]:
    """`text` split at the commas outside brackets, braces and quotes. ValueError when unbalanced."""
    out, cur, depth, quote = [], "", 0, None
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
            if depth < 0:
                raise ValueError(f"an unmatched {ch!r}")
        elif ch == "," and depth == 0:
            out.append(cur)
            cur = ""
            continue
        cur += ch
    if depth or quote:
        raise ValueError("an unclosed bracket or quote")
    return [*out, cur]


def parse_value(text: str):
    """A number (int, else float), else the YAML value: true/false, null, [lists], {maps}, names."""
    t = text.strip()
    if not t:
        raise ValueError("an empty value")
    for number in (int, float):
        with contextlib.suppress(ValueError):
            return number(t)
    try:
        return load_text(t)  # the config file's limits: no alias bomb, no repeated keys
    except YamlProblem as exc:
        raise ValueError(f"{shown(t)} is not a valid value ({exc})") from None


def parse_key(key: str) -> tuple[str | int, ...]:
    """``a.b[0].c`` or ``a.b.0.c`` → ("a", "b", 0, "c"); ValueError for anything else."""
    path: list[str | int] = []
    for seg in key.split("."):
        m = _SEGMENT.fullmatch(seg)
        if m is None:
            raise ValueError(f"{shown(key)} is not a key path (names joined by '.', list entries as [i])")
        if m[3] is not None:
            path.append(int(m[3]))
        else:
            path += [m[1], *(int(i) for i in re.findall(r"\d+", m[2]))]
    return tuple(path)


def _resolve(base: dict, path: Sequence[str | int]) -> tuple[tuple[str | int, ...], str, object]:
    """(path typed as the config's nodes, canonical key, the node's value); ValueError when no such key."""
    node: object = base
    out: list[str | int] = []
    key = ""
    for part in path:
        where = key or "the config"
        if isinstance(node, list):
            if not isinstance(part, int):
                raise ValueError(f"{where} is a list: give an entry as {where}[i]")
            if not 0 <= part < len(node):
                raise ValueError(f"{where} has {len(node)} entries (indices 0 to {len(node) - 1}), not [{part}]")
            out.append(part)
            key += f"[{part}]"
            node = node[part]
        elif isinstance(node, dict):
            name = str(part)
            if name not in node:
                raise ValueError(f"unknown key {name!r} in {where} (allowed: {', '.join(map(str, node))})")
            out.append(name)
            key += ("." if key else "") + name
            node = node[name]
        else:
            raise ValueError(f"{where} is {shown(node)}, not a mapping or a list")
    return tuple(out), key, node


def parse_set(text: str, base: dict) -> Setting:
    """One ``--set`` against the resolved config `base` (`Config.model_dump(mode="json")`)."""
    key, eq, values = text.partition("=")
    try:
        if not eq:
            raise ValueError("give KEY=VALUE[,VALUE…], e.g. planner.revisit_penalty=0,0.5,1")
        path, canonical, node = _resolve(base, parse_key(key.strip()))
        parsed = tuple(parse_value(v) for v in split_values(values))
    except ValueError as exc:
        raise UserError(f"--set {text}: {exc}") from None
    s = Setting(text, canonical, path, parsed, isinstance(node, list))
    seen = [_same(v) for v in parsed]
    twice = next((s.column(v) for i, v in enumerate(parsed) if seen[i] in seen[:i]), None)
    if twice is not None:
        raise UserError(f"--set {text}: the value {twice} is given twice")
    return s


def _same(value) -> str:
    """Equal for values the config reads alike (1 and 1.0; not true and 1)."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        value = float(value)
    return json.dumps(value, sort_keys=True)


def parse_sets(texts: Sequence[str], base: dict) -> list[Setting]:
    """Every ``--set``; a key set twice (or inside another set key) is refused."""
    if not texts:
        raise UserError("give at least one --set KEY=V1,V2,… (e.g. --set planner.revisit_penalty=0,1,2)")
    settings = [parse_set(t, base) for t in texts]
    for a, b in itertools.combinations(settings, 2):
        short, long_ = sorted((a, b), key=lambda s: len(s.path))
        if long_.path[: len(short.path)] == short.path:
            raise UserError(f"--set {long_.text}: {long_.key} is already set by --set {short.text}")
    n = 1
    for s in settings:
        n *= len(s.values)
    if n > MAX_POINTS:
        raise UserError(f"--set: {n} points; a sweep has at most {MAX_POINTS} (split it into several)")
    return settings


def assign(base: dict, settings: Sequence[Setting], values: Sequence) -> dict:
    """A copy of `base` with each setting's value (a list key's scalar as a one-element list)."""
    d = copy.deepcopy(base)
    for s, v in zip(settings, values, strict=True):
        node = d
        for part in s.path[:-1]:
            node = node[part]
        node[s.path[-1]] = [v] if s.is_list and not isinstance(v, list) else v
    return d


def with_columns(base: dict, columns: Mapping[str, str]) -> dict:
    """A copy of `base` with the values of a sweep point as its swept columns hold them (`Setting.column`);
    ValueError for a key that `base` does not have."""
    settings, values = [], []
    for key, text in columns.items():
        path, canonical, node = _resolve(base, parse_key(key))
        settings.append(Setting(f"{key}={text}", canonical, path, (), isinstance(node, list)))
        values.append(parse_value(text))
    return assign(base, settings, values)
