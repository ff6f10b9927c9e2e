"""The `avp` command line: thin typer commands that parse, delegate and print.

Each command lives in `avp_cli/commands/<name>.py` and is registered here.
"""

from typing import Annotated

import typer

from avp_cli.commands import bench, report, run_trials, sweep, train

app = typer.Typer(
    help="Active object detection experiments: train feature likelihoods, run planned and random "
    "viewpoint trials, and report the paper's Table I.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    if value:
        from avp_cli.provenance import version_string

        typer.echo(f"avp {version_string()}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_print_version, is_eager=True,
                     help="Print the package version (and the git commit of a checkout) and exit."),
    ] = False,
) -> None:
    """avp — fast parametric viewpoint estimation for active object detection."""


app.command("report")(report.report)
app.command("train-likelihoods")(train.train_likelihoods)
app.command("run-trials")(run_trials.run_trials)
app.command("bench")(bench.bench)
app.command("sweep")(sweep.sweep)
