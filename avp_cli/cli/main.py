"""The `avp` command line: thin typer commands that parse, delegate and print.

Each command lives in `avp_cli/cli/commands/<name>.py` and is registered here. A standard output that cannot be
written (``avp report … > /dev/full``) ends every command with one line on stderr and exit code 2.
"""

import io
import os
import sys
from typing import Annotated

import typer

from avp_cli.cli.commands import bench, build, config_reference, report, run_trials, sweep, train, zoo
from avp_cli.errors import EXIT_USAGE


class _Stdout(io.TextIOWrapper):
    """A text stream on stdout's file descriptor that remembers a failed write or flush (`failed`)."""

    failed = False

    def write(self, text: str) -> int:
        try:
            return super().write(text)
        except OSError:
            self.failed = True
            raise

    def flush(self) -> None:
        try:
            super().flush()
        except OSError:
            self.failed = True
            raise


def _watched_stdout() -> _Stdout | None:
    """A `_Stdout` on the file descriptor of `sys.stdout` (None when it has none)."""
    out = sys.stdout
    try:
        fd = out.fileno()
    except (AttributeError, OSError, ValueError):
        return None
    return _Stdout(
        open(fd, "wb", closefd=False),
        encoding=out.encoding,
        errors=out.errors,
        line_buffering=bool(out.line_buffering),  # typeshed's TextIO says int; TextIOWrapper takes it as a bool
    )


class _App(typer.Typer):
    """`typer.Typer` whose entry point (``avp``) turns a failed write to stdout into `error: …`, exit 2."""

    def __call__(self, *args, **kwargs):
        original, watched = sys.stdout, _watched_stdout()
        if watched is not None:
            sys.stdout = watched
        try:
            try:
                return super().__call__(*args, **kwargs)
            finally:
                sys.stdout.flush()  # what is still buffered fails here, not at exit (a second message)
        except OSError as exc:
            if watched is None or not watched.failed:
                raise
            print(f"error: cannot write to the standard output ({exc.strerror or exc})", file=sys.stderr)
            devnull = os.open(os.devnull, os.O_WRONLY)  # the interpreter's last flush at exit must not fail
            os.dup2(devnull, watched.fileno())
            os.close(devnull)
            sys.exit(EXIT_USAGE)
        finally:
            sys.stdout = original


app = _App(
    help="Active object detection experiments: train feature likelihoods, run planned and random "
    "viewpoint trials, and report the paper's Table I; build an image experiment, run the zoo.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    if value:
        from avp_cli.io.provenance import version_string

        typer.echo(f"avp {version_string()}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            callback=_print_version,
            is_eager=True,
            help="Print the package version (and the git commit of a checkout) and exit.",
        ),
    ] = False,
) -> None:
    """avp — fast parametric viewpoint estimation for active object detection."""


app.command("report")(report.report)
app.command("train-likelihoods")(train.train_likelihoods)
app.command("run-trials")(run_trials.run_trials)
app.command("bench")(bench.bench)
app.command("sweep")(sweep.sweep)
app.command("build")(build.build)
app.command("config-reference")(config_reference.config_reference)
app.add_typer(zoo.app, name="zoo")
