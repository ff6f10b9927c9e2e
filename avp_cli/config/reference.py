"""A config reference generated from the pydantic schema: every key with its type, default, bounds and
validation rules, as markdown (`avp config-reference > docs/config.md`).

`model_reference` walks a model class: one section per nested model (its docstring, then a table of its keys);
a key's bounds come from its `annotated_types` constraints (also those inside ``Annotated`` item types), its
rules from its validators and the model's (their docstring, else the message of the ``ValueError`` they
raise). `check_rules` lists the cross-field checks of a validation function: its docstring and the key paths
with the messages it reports (read from its source, so the page cannot drift from the code).
"""

from __future__ import annotations

import ast
import inspect
import textwrap
import types
import typing
from collections.abc import Callable, Iterator
from typing import Any, Literal

from annotated_types import Ge, Gt, Le, Lt, MaxLen, MinLen
from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

from avp_cli.config.schema import MAX_MAGNITUDE, _not_bool

_BOUND_TEXT = ((Ge, "ge", "≥"), (Gt, "gt", ">"), (Le, "le", "≤"), (Lt, "lt", "<"))


def model_reference(model: type[BaseModel], path: str = "", heading: str = "###") -> list[str]:
    """Markdown lines: the section of `model` at key `path` ('' for the top), then its nested models'."""
    lines = [f"{heading} `{path or 'top level'}`", "", _doc(model), ""]
    rules = [_validator_text(d.func) for d in model.__pydantic_decorators__.model_validators.values()]
    rules = [r for r in rules if r]
    if rules:
        lines += ["Checked on the whole section: " + "; ".join(rules) + ".", ""]
    lines += ["| key | type | default | bounds and rules |", "|---|---|---|---|"]
    nested: list[tuple[str, type[BaseModel]]] = []
    for name, field in model.model_fields.items():
        key = f"{path}.{name}" if path else name
        lines.append(f"| `{key}` | {_type(field.annotation)} | {_default(field)} | {_bounds(field)} |")
        nested += [(key + suffix, sub) for suffix, sub in _models_in(field.annotation)]
    lines.append("")
    for key, sub in nested:
        lines += model_reference(sub, key, heading)
    return lines


def check_rules(func: Callable) -> list[str]:
    """Markdown bullet lines of a cross-field check `func`: its docstring's first paragraph and the key paths
    it reports, each with its message (f-string parts shown as …; a message held in a variable as (see the
    message))."""
    doc = (inspect.getdoc(func) or func.__name__).split("\n\n")[0].replace("\n", " ")
    lines = [f"- {doc}"]
    seen = set()
    for where, message in _reported(func):
        if (where, message) not in seen:
            seen.add((where, message))
            lines.append(f"  - `{where}`: {message}")
    return lines


def _doc(model: type) -> str:
    """The model's docstring as one paragraph per blank-line-separated block."""
    return "\n\n".join(p.replace("\n", " ") for p in (inspect.getdoc(model) or "").split("\n\n"))


def _strip(annotation: Any) -> tuple[Any, list]:
    """(the type under ``Annotated``, its metadata)."""
    meta: list = []
    while typing.get_origin(annotation) is typing.Annotated:
        annotation, *extra = typing.get_args(annotation)
        meta = [*extra, *meta]
    return annotation, meta


def _type(annotation: Any) -> str:
    """A reader's name of a type: number, integer, name, list of …, one of …, a section."""
    inner, meta = _strip(annotation)
    origin, args = typing.get_origin(inner), typing.get_args(inner)
    item = _item_bounds(meta)
    if inner is type(None):
        return "null"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type(a) for a in args)
    if origin is Literal:
        return "one of " + ", ".join(f"`{a}`" for a in args)
    if origin is list:
        return f"list of {_type(args[0])}"
    if origin is tuple:
        return "pair [" + ", ".join(_type(a) for a in args) + "]"
    if origin is dict:
        return f"mapping {_type(args[0])} → {_type(args[1])}"
    if isinstance(inner, type) and issubclass(inner, BaseModel):
        return "section"
    names = {bool: "boolean", int: "integer", float: "number", str: "text"}
    name = names.get(inner, getattr(inner, "__name__", str(inner)))
    return f"{name} ({item})" if item else name


def _item_bounds(meta: list) -> str:
    """The constraints and validators of an ``Annotated`` type's metadata, as text."""
    parts = []
    for m in meta:
        for cls, attr, sign in _BOUND_TEXT:
            if isinstance(m, cls):
                parts.append(f"{sign} {_number(getattr(m, attr))}")
        if isinstance(m, FieldInfo):
            parts += [p for p in _constraints(m.metadata)]
        func = getattr(m, "func", None)
        if func is not None:
            parts.append(_validator_text(func))
    return ", ".join(p for p in parts if p and p not in IMPLIED)


def _constraints(metadata: list) -> Iterator[str]:
    """Bounds and lengths of a field's own metadata."""
    for m in metadata:
        for cls, attr, sign in _BOUND_TEXT:
            if isinstance(m, cls):
                yield f"{sign} {_number(getattr(m, attr))}"
        if isinstance(m, MinLen):
            yield f"at least {m.min_length} item{'s' if m.min_length != 1 else ''}"
        if isinstance(m, MaxLen):
            yield f"at most {m.max_length} item{'s' if m.max_length != 1 else ''}"
        pattern = getattr(m, "pattern", None)
        if isinstance(pattern, str):
            yield f"matches `{pattern}`"


def _bounds(field: FieldInfo) -> str:
    parts = list(_constraints(field.metadata))
    inner, meta = _strip(field.annotation)
    for m in field.metadata:
        func = getattr(m, "func", None)
        if func is not None:
            parts.append(_validator_text(func))
    if typing.get_origin(inner) is None and meta:
        parts.append(_item_bounds(meta))
    return ", ".join(p for p in parts if p and p not in IMPLIED).replace("|", "\\|") or "—"


def _default(field: FieldInfo) -> str:
    if field.is_required():
        return "required"
    value = field.get_default(call_default_factory=True)
    if value is PydanticUndefined:
        return "required"
    if isinstance(value, BaseModel):
        try:
            plain = value == type(value)()
        except ValueError:  # a section with required keys
            plain = False
        return "its keys' defaults" if plain else f"`{_flow(value.model_dump(mode='json'))}`"
    if value is None:
        return "none"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, float | int):
        return f"`{_number(value)}`"
    if isinstance(value, tuple | list):
        return f"`{_flow(list(value))}`"
    return f"`{value}`"


def _flow(value: Any) -> str:
    """A JSON value as a YAML flow (``{key: value, …}``, ``[…]``)."""
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_flow(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_flow(v) for v in value) + "]"
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    return _number(value)


def _number(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _models_in(annotation: Any) -> list[tuple[str, type[BaseModel]]]:
    """The nested models of a field's type, with the key suffix that reaches them ('' or '[]')."""
    inner, _ = _strip(annotation)
    if isinstance(inner, type) and issubclass(inner, BaseModel):
        return [("", inner)]
    origin, args = typing.get_origin(inner), typing.get_args(inner)
    if origin in (typing.Union, types.UnionType):
        return [m for a in args for m in _models_in(a)]
    if origin is list:
        return [("[]" + s, m) for s, m in _models_in(args[0])]
    return []


def _validator_text(func: Callable) -> str:
    """A validator's docstring's first line, else the message of the first ``ValueError`` it raises."""
    doc = inspect.getdoc(func)
    if doc:
        return doc.split("\n\n")[0].replace("\n", " ").rstrip(".")
    for node in ast.walk(_tree(func)):
        if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call) and node.exc.args:
            return _text(node.exc.args[0])
    return ""


def _tree(func: Callable) -> ast.AST:
    return ast.parse(textwrap.dedent(inspect.getsource(inspect.unwrap(func))))


def _reported(func: Callable) -> Iterator[tuple[str, str]]:
    """(key path, message) of every 2-tuple of a key path (a string, an f-string or a name bound to one) and
    a message (a string, an f-string, a sum of them or a name bound to one), in the order of the source; a
    name is read at its latest binding above the tuple (an assignment, or a loop over tuples of strings)."""
    tree = _tree(func)
    bindings: dict[str, list[tuple[int, ast.AST]]] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            bindings.setdefault(node.targets[0].id, []).append((node.lineno, node.value))
        if isinstance(node, ast.For) and isinstance(node.target, ast.Tuple) and isinstance(node.iter, ast.Tuple):
            for k, name in enumerate(node.target.elts):
                values = [e.elts[k] for e in node.iter.elts if isinstance(e, ast.Tuple) and len(e.elts) > k]
                if isinstance(name, ast.Name) and values and all(isinstance(v, ast.Constant) for v in values):
                    joined = ast.Constant(" / ".join(str(v.value) for v in values))  # type: ignore[attr-defined]
                    bindings.setdefault(name.id, []).append((node.lineno, joined))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Tuple) and len(node.elts) == 2:
            bound = {n: v for n, b in bindings.items() for line, v in sorted(b, key=_line) if line <= node.lineno}
            where, message = node.elts
            if _is_text(where, bound, path=True) and _is_text(message, bound) and " " in _text(message, bound):
                found.append((node.lineno, node.col_offset, _path(where, bound), _text(message, bound)))
    for *_, key_path, text in sorted(found):
        yield key_path, text


def _line(binding: tuple[int, ast.AST]) -> int:
    return binding[0]


def _is_text(node: ast.AST, bound: dict[str, ast.AST], path: bool = False) -> bool:
    """A string literal, an f-string, a sum of them, or a name bound to one (a key path: any name)."""
    if isinstance(node, ast.Constant):
        return isinstance(node.value, str) and (not path or " " not in node.value)
    if isinstance(node, ast.JoinedStr):
        return True
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        return _is_text(node.left, bound) and _is_text(node.right, bound)
    if isinstance(node, ast.Name):
        return path or (node.id in bound and _is_text(bound[node.id], {}))
    return False


def _path(node: ast.AST, bound: dict[str, ast.AST]) -> str:
    """A key path, its formatted parts as <placeholders> (``objects[<i>].faces.<k>``)."""
    if isinstance(node, ast.Constant):
        return str(node.value)
    if isinstance(node, ast.Name):
        target = bound.get(node.id)
        return _path(target, bound) if isinstance(target, ast.Constant | ast.JoinedStr) else f"<{node.id}>"
    assert isinstance(node, ast.JoinedStr)
    out = []
    for part in node.values:
        if isinstance(part, ast.Constant):
            out.append(str(part.value))
        else:
            assert isinstance(part, ast.FormattedValue)
            value = part.value
            out.append(_path(value, bound) if isinstance(value, ast.Name) else f"<{ast.unparse(value)}>")
    return "".join(out)


def _text(node: ast.AST, bound: dict[str, ast.AST] | None = None) -> str:
    """A message: a literal as is, an f-string with … for its formatted parts, a sum of both, a bound name's."""
    bound = bound or {}
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr):
        return "".join(str(p.value) if isinstance(p, ast.Constant) else "…" for p in node.values)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        return _text(node.left, bound) + _text(node.right, bound)
    if isinstance(node, ast.Name) and node.id in bound:
        return _text(bound[node.id], {})
    return "…"


#: rules every number of the synthetic schema obeys, stated once on the page instead of at every key
IMPLIED = {f"≥ {-MAX_MAGNITUDE:g}", f"≤ {MAX_MAGNITUDE:g}", _validator_text(_not_bool)}
