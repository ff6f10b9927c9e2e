"""User-facing errors: one readable message, exit code 2, no traceback."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator

EXIT_USAGE = 2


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
