"""`avp build CONFIG`: what an image experiment's trials need (`avp_cli.sensors.image.build.build`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from avp_cli.cli.commands import options
from avp_cli.errors import reported_as_exit


def build(
    config: Annotated[Path, options.config_argument("Image experiment config (YAML), e.g. configs/jam_tin.yaml.")],
    figures: Annotated[
        Path | None,
        typer.Option(
            "--figures",
            help="Also write Figures 6 and 7 into DIR (DIR/figure6.png, DIR/figure7.png, replaced).",
            metavar="DIR",
            show_default=False,
        ),
    ] = None,
    retrain: Annotated[bool, typer.Option("--retrain", help="Train even if the model is up to date.")] = False,
) -> None:
    """Make what an image experiment's trials need, each only if missing or stale, and print what it cost
    (on stderr): the trained model (feature database + type likelihoods) at data/likelihoods/NAME.npz,
    retrained when its config hash differs; the detection grid, cached under data/detections/NAME-HASH.npz;
    with --figures DIR, Figures 6 and 7.

    A bad config or an unreadable photo folder prints one line naming the file and exits 2.
    `python -m avp_cli.sensors.image.build` is the same command, in one process.
    """
    from avp_cli.run.engines import map_tasks
    from avp_cli.sensors.image.build import build as build_image

    with reported_as_exit():
        build_image(config, figures, retrain, map_tasks=map_tasks)
