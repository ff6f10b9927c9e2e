"""Reading a user-written YAML file safely.

`read_yaml` accepts UTF-8 text of at most `MAX_BYTES` and refuses, as `UserError` naming the file (and the
line where there is one): undecodable bytes, directories and unreadable files, YAML syntax errors, a mapping
that repeats a key, and documents that hold more than `MAX_VALUES` values once their aliases are expanded
(an "alias bomb" of nested ``*refs`` expands to billions of values without being long to write), that
refer to themselves, or that nest more than `MAX_DEPTH` levels (PyYAML's parser would recurse). Anchors and
aliases within the limits (``<<: *defaults``) work as usual. `load_text` reads a YAML text (a ``--set`` value)
under the same limits.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from yaml.nodes import MappingNode, Node, SequenceNode

from avp_cli.errors import MAX_SHOWN, UserError, shown

MAX_BYTES = 1_000_000  # a config is a few kilobytes
MAX_VALUES = 100_000  # scalars + lists + mappings after alias expansion (octagon.yaml: about 150)
MAX_DEPTH = 100  # nesting of lists and mappings (octagon.yaml: 5)
_MERGE = "tag:yaml.org,2002:merge"


class _StrictLoader(yaml.SafeLoader):
    """`yaml.SafeLoader` that refuses repeated keys and documents too large after alias expansion."""

    def __init__(self, stream: str):
        super().__init__(stream)
        self._checked: set[int] = set()
        self._depth = 0

    def compose_node(self, parent: Node | None, index: Any) -> Node:
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                problem = f"lists or mappings nested more than {MAX_DEPTH} levels deep"
                raise yaml.composer.ComposerError(None, None, problem, self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def get_single_node(self) -> Node | None:
        node = super().get_single_node()
        if node is not None:
            _check_expanded_size(node)
        return node

    def flatten_mapping(self, node: MappingNode) -> None:
        # called on every mapping before `<<` merges are spliced in; merged keys may be overridden
        if id(node) not in self._checked:
            self._checked.add(id(node))
            seen: dict[Any, Node] = {}
            for key_node, _ in node.value:
                if key_node.tag == _MERGE:
                    continue
                key = self.construct_object(key_node)
                try:
                    first = seen.setdefault(key, key_node)
                except TypeError:  # an unhashable key: the constructor refuses it with its own message
                    continue
                if first is not key_node:
                    problem = f"duplicate key {shown(key)} (first at line {first.start_mark.line + 1})"
                    raise yaml.constructor.ConstructorError(None, None, problem, key_node.start_mark)
        super().flatten_mapping(node)


def _children(node: Node) -> list[Node]:
    if isinstance(node, SequenceNode):
        return list(node.value)
    if isinstance(node, MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def _check_expanded_size(root: Node) -> None:
    """Refuse a node graph that expands to more than `MAX_VALUES` nodes, or that contains itself.

    Counts without expanding: each node once (an alias is the same node object), memoized, iteratively.
    """
    size: dict[int, int] = {}
    open_: set[int] = set()  # nodes whose children are being counted: meeting one again is a cycle
    stack: list[tuple[Node, bool]] = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        key = id(node)
        if children_done:
            size[key] = min(MAX_VALUES + 1, 1 + sum(size[id(c)] for c in _children(node)))
            open_.discard(key)
            if size[key] > MAX_VALUES:
                problem = f"more than {MAX_VALUES:,} values once the aliases (*name) are expanded"
                raise yaml.composer.ComposerError(None, None, problem, root.start_mark)
            continue
        if key in size:
            continue
        if key in open_:
            raise yaml.composer.ComposerError(
                None, None, "an alias refers to a node that contains it (a recursive structure)", node.start_mark
            )
        open_.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in _children(node) if id(c) not in size)


def _read_text(path: Path, what: str) -> str:
    try:
        with path.open("rb") as fh:
            data = fh.read(MAX_BYTES + 1)
    except FileNotFoundError:
        raise UserError(f"{path}: no such {what}") from None
    except IsADirectoryError:
        raise UserError(f"{path}: is a directory, not a {what}") from None
    except PermissionError:
        raise UserError(f"{path}: cannot read the {what} (permission denied)") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
    if len(data) > MAX_BYTES:
        raise UserError(f"{path}: larger than {MAX_BYTES:,} bytes; a {what} is a few kilobytes of YAML")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise UserError(
            f"{path}: line {line}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
            f"save the {what} as UTF-8"
        ) from None


class YamlProblem(ValueError):
    """What is wrong with a YAML text, and where: "invalid YAML at line 3, column 1: duplicate key 'a' …"."""


def load_text(text: str) -> Any:
    """The Python value of the YAML `text`, read as `read_yaml` reads a file (no repeated keys, no alias bombs,
    at most `MAX_DEPTH` levels); `YamlProblem` otherwise. For ``--set`` values as for config files."""
    loader = None
    try:
        loader = _StrictLoader(text)  # the reader refuses control characters here
        return loader.get_single_data()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "somewhere"
        problem = exc.problem or exc.context or "unreadable"
        raise YamlProblem(f"invalid YAML at {where}: {problem}") from None
    except yaml.YAMLError as exc:  # reader errors (control characters) carry a character position
        problem = str(exc).splitlines()[0]
        raise YamlProblem(f"invalid YAML at character {getattr(exc, 'position', '?')}: {problem}") from None
    except RecursionError:
        raise YamlProblem("invalid YAML: lists or mappings nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise YamlProblem(f"invalid YAML: {str(exc)[:MAX_SHOWN]}") from None
    finally:
        if loader is not None:
            loader.dispose()


def read_yaml(path: str | Path, what: str = "config file") -> Any:
    """The Python value of the YAML file at ``path``; `UserError` naming the file (see the module docstring)."""
    path = Path(path)
    text = _read_text(path, what)
    try:
        return load_text(text)
    except YamlProblem as exc:
        raise UserError(f"{path}: {exc}") from None
