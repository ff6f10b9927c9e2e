"""User-facing errors: one readable message, exit code 2, no traceback."""

from __future__ import annotations

import contextlib
import reprlib
import sys
from collections.abc import Iterator
from typing import Any

EXIT_USAGE = 2
MAX_SHOWN = 200  # characters of an offending value shown in a message
_repr = reprlib.Repr()
_repr.maxlevel, _repr.maxlist, _repr.maxtuple, _repr.maxdict, _repr.maxset = 3, 6, 6, 6, 6
_repr.maxstring, _repr.maxother, _repr.maxlong = 80, 80, 40


class UserError(Exception):
    """A problem with the user's input (config, file, option); its message says what to do."""


@contextlib.contextmanager
def reported_as_exit() -> Iterator[None]:
    """Turn a `UserError` raised inside into `error: <message>` on stderr and exit code 2."""
    import typer

    try:
        yield
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise typer.Exit(EXIT_USAGE) from None


def shown(value: Any) -> str:
    """``repr(value)`` for a message, at most `MAX_SHOWN` characters (long strings, lists, dicts elided ...)."""
    text = _repr.repr(value)
    return text if len(text) <= MAX_SHOWN else text[: MAX_SHOWN - 3] + "..."
