"""Readable messages of pydantic validation errors: ``(dotted.key.path, what is wrong / allowed)``.

Shared by every config schema (`avp_cli.config.schema.Config`, the image experiment's `ImageConfig`): a key path
as the user wrote it (``sensors[1].detects``), an unknown key with the keys allowed at that level, a
missing key, a value that is not allowed with the allowed ones, offending values bounded by
`avp_cli.errors.shown`. `refusal` joins the problems of one file into one `UserError`.
"""

from __future__ import annotations

import types
import typing
from typing import Annotated, Any

from pydantic import BaseModel
from pydantic_core import ErrorDetails

from avp_cli.errors import UserError, shown

MAX_REPORTED = 20  # problems listed in one error message


def key_path(loc: tuple[Any, ...]) -> str:
    """The dotted key path of a pydantic error location (list indices in brackets)."""
    out = ""
    for part in loc:
        if part == "[key]":  # the key itself of a mapping is wrong
            out += " (key)"
        elif isinstance(part, int) and out and not out.endswith("faces"):
            out += f"[{part}]"
        else:
            text = str(part)
            out += ("." if out else "") + (text if len(text) <= 64 else shown(text))
    return out or "<top level>"


def unwrap(annotation: Any) -> Any:
    """The annotation without ``Annotated[...]`` and without ``| None``."""
    while True:
        if typing.get_origin(annotation) is Annotated:
            annotation = typing.get_args(annotation)[0]
        elif isinstance(annotation, types.UnionType) or typing.get_origin(annotation) is typing.Union:
            given = [a for a in typing.get_args(annotation) if a is not type(None)]
            if len(given) != 1:
                return annotation
            annotation = given[0]
        else:
            return annotation


def model_at(root: type[BaseModel], loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The pydantic model class reached by following ``loc`` from ``root`` (for listing allowed keys)."""
    ann: Any = root
    for part in loc:
        ann = unwrap(ann)
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            if part not in ann.model_fields:
                return None
            ann = ann.model_fields[part].annotation
        elif typing.get_origin(ann) in (list, dict, tuple):
            args = typing.get_args(ann)
            ann = args[-1] if args else None
        else:
            return None
    ann = unwrap(ann)
    return ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None


def describe(err: ErrorDetails, root: type[BaseModel]) -> tuple[str, str]:
    """(dotted key path, message) of one pydantic error of a ``root`` model; values through `shown`."""
    loc, kind, msg = tuple(err["loc"]), err["type"], err["msg"]
    if kind == "extra_forbidden":
        parent = model_at(root, loc[:-1])
        allowed = ", ".join(parent.model_fields) if parent else "?"
        return key_path(loc), f"unknown key {shown(loc[-1])} (allowed: {allowed})"
    if kind == "missing":
        return key_path(loc), "required key is missing"
    if kind.startswith("literal_error"):
        return key_path(loc), f"{shown(err['input'])} is not allowed; {msg[0].lower() + msg[1:]}"
    msg = msg.removeprefix("Value error, ")
    value = err.get("input")
    if isinstance(value, dict | list):
        return key_path(loc), msg
    if isinstance(value, bool) and kind == "string_type":
        msg += "; YAML reads unquoted yes/no/on/off/true/false as booleans: quote the name"
    return key_path(loc), f"{msg} (got {shown(value)})"


def refusal(source: str, problems: list[tuple[str, str]]) -> UserError:
    """One `UserError`, a line ``source: path: message`` per problem (at most `MAX_REPORTED`)."""
    lines = [f"{source}: {p}: {m}" for p, m in problems[:MAX_REPORTED]]
    if len(problems) > MAX_REPORTED:
        lines.append(f"{source}: ... and {len(problems) - MAX_REPORTED} more problems")
    return UserError("\n".join(lines))
