"""CLI options shared by several commands (one definition, one help text)."""

from __future__ import annotations

from typing import Annotated

import typer

from avp_cli.backend import BACKENDS


def _backend(value: str) -> str:
    if value not in BACKENDS:
        raise typer.BadParameter(f"must be one of {', '.join(BACKENDS)} (got {value!r})")
    return value


Backend = Annotated[
    str,
    typer.Option(
        "--backend",
        help="How the GMM estimator and its entropy criterion compute: numba (compiled kernels, "
        "avp_cli.kernels) or numpy (the reference implementation). The rows are the same (floats within "
        "1e-9); only the time differs. Recorded in the provenance, not part of the config hash.",
        metavar="|".join(BACKENDS),
        callback=_backend,
    ),
]
