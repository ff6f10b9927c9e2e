"""`avp report`: Table I, the paired comparison with random, and the paper's figures."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from avp_cli.errors import UserError, reported_as_exit


class Format(StrEnum):
    markdown = "markdown"
    csv = "csv"
    json = "json"


def report(
    results: Annotated[
        list[Path],
        typer.Argument(
            help="Results CSV(s) written by `avp run-trials`; several files (other configs or runs) are "
            "grouped by config.",
            show_default=False,
        ),
    ],
    steps: Annotated[
        Path | None,
        typer.Option(
            "--steps",
            help="Per-step CSV from `avp run-trials --steps`; with --out, draws Figures 4 and 5 of one trial.",
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Directory to write table1.md, table1.csv, paired.csv and the PNG figures (views.png, "
            "errors.png; with --steps figure4.png, figure5.png).",
        ),
    ] = None,
    format: Annotated[
        Format,
        typer.Option(
            "--format",
            "-f",
            help="Table format on stdout: markdown (all tables), csv (Table I with the accuracy columns) "
            "or json (all tables).",
        ),
    ] = Format.markdown,
    paper: Annotated[bool, typer.Option("--paper", help="Add the paper's Table I figures beside ours.")] = False,
    trial: Annotated[
        int | None,
        typer.Option(
            "--trial",
            help="Trial drawn in Figures 4 and 5 (needs --steps; default: the first trial of the first "
            "planned method in the steps file).",
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Replace the tables and figures of an earlier report in --out.")
    ] = False,
) -> None:
    """Print Table I (views with 95 % CI, errors beside those of always answering the prior mean, accuracy,
    calibration, step time) and the paired comparison of each planned method with random; with --out,
    write the tables and figures.

    The constant guess needs the resolved config `<name>.config.yaml` that `avp run-trials` writes beside
    the results; without it the report says so and leaves the baseline out."""
    with reported_as_exit():
        from avp_cli import report as rep

        if trial is not None and steps is None:
            raise UserError("--trial chooses the trial of Figures 4 and 5 and needs --steps STEPS.csv")
        if out is not None:
            from avp_cli.io.outputs import Input, check_directory

            names = [*rep.TABLE_FILES, *rep.FIGURE_FILES, *rep.TRIAL_FIGURE_FILES]
            inputs = [Input(p, "a results file") for p in results]
            inputs += [Input(steps, "the steps file")] if steps is not None else []
            check_directory(out, "--out", names, inputs, replace=force)
        df = rep.load_results(results)
        steps_df = rep.load_steps(steps, df) if steps is not None else None
        if steps_df is not None:
            rep.select_trial(df, steps_df, trial)  # a bad --trial fails before anything is printed or written
        configs = rep.load_configs(results)
        guess = rep.constant_guess(df, configs)
        tables = rep.report_tables(df, paper=paper, guess=guess)
        notes = {"table1": guess.notes}
        if format is not Format.markdown:  # markdown prints the notes under Table I
            for note in guess.left_out:
                typer.echo(f"note: {note}", err=True)
        if tables["paired"].empty:
            typer.echo("note: no planned method has a random baseline on the same trials", err=True)
        if format is Format.csv:
            typer.echo(
                "note: --format csv prints Table I only; the paired comparison is in markdown, json "
                "and paired.csv (--out)",
                err=True,
            )
        typer.echo(rep.render(tables, format.value, notes), nl=False)
        if out is not None:
            if steps_df is None:
                typer.echo("note: without --steps, Figures 4 and 5 are not drawn", err=True)
            written = rep.write_tables(tables, out, notes)
            written += rep.write_figures(df, steps_df, out, trial, configs=configs)
            for path in written:
                typer.echo(f"wrote {path}", err=True)
