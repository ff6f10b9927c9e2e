"""`avp report`: Table I, the paired comparison with random, and the paper's figures."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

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
            "errors.png; with --steps figure4.png, figure5.png); with --html also report.html.",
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
    html: Annotated[
        bool,
        typer.Option(
            "--html",
            help="Also write report.html into --out: one self-contained page (tables, figures, interactive "
            "plots, config, provenance) that opens offline in a browser.",
        ),
    ] = False,
    zoo_runs: Annotated[
        list[Path] | None,
        typer.Option(
            "--zoo",
            help="With --html: a zoo's results (the --out directory of `avp zoo run`, or its CSVs; repeat): "
            "adds the zoo table, as `avp zoo table` prints it.",
        ),
    ] = None,
    likelihoods: Annotated[
        Path | None,
        typer.Option(
            "--likelihoods",
            help="With --html: the run's trained likelihood file (synthetic configs): adds the likelihood fit "
            "figures, fitted against true detection probability per object × feature (as `avp "
            "train-likelihoods --plot` draws them), for the resolved config beside the first results file.",
        ),
    ] = None,
) -> None:
    """Print Table I (views with 95 % CI, errors beside those of always answering the prior mean, accuracy,
    calibration, step time) and the paired comparison of each planned method with random; with --out,
    write the tables and figures, and with --html all of them in one page that opens offline in a browser
    (report.html; docs/report.md).

    The constant guess needs the resolved config `<name>.config.yaml` that `avp run-trials` writes beside
    the results; without it the report says so and leaves the baseline out."""
    with reported_as_exit():
        from avp_cli import report as rep

        if trial is not None and steps is None:
            raise UserError("--trial chooses the trial of Figures 4 and 5 and needs --steps STEPS.csv")
        if html and out is None:
            raise UserError("--html writes report.html into the --out directory; add --out DIR")
        if zoo_runs and not html:
            raise UserError("--zoo adds the zoo table to report.html and needs --html")
        if likelihoods is not None and not html:
            raise UserError("--likelihoods adds the likelihood fit figures to report.html and needs --html")
        zoo_files = _zoo_files(zoo_runs or [])
        if out is not None:
            from avp_cli.io.outputs import Input, check_directory
            from avp_cli.report.html import HTML_FILE

            names = [*rep.TABLE_FILES, *rep.FIGURE_FILES, *rep.TRIAL_FIGURE_FILES, *([HTML_FILE] if html else [])]
            inputs = [Input(p, "a results file") for p in results]
            inputs += [Input(steps, "the steps file")] if steps is not None else []
            inputs += [Input(p, "a zoo results file") for p in zoo_files]
            inputs += [Input(likelihoods, "the likelihood file")] if likelihoods is not None else []
            check_directory(out, "--out", names, inputs, replace=force)
        df = rep.load_results(results)
        steps_df = rep.load_steps(steps, df) if steps is not None else None
        chosen = rep.select_trial(df, steps_df, trial) if steps_df is not None else None  # fails before any output
        zoo_sections = _zoo_sections(zoo_files) if zoo_files else []
        fit = _fit_inputs(results, likelihoods) if likelihoods is not None else None  # checked before any output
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
            if html:
                import tempfile

                from avp_cli.report.html import ReportPage, write_html

                with tempfile.TemporaryDirectory(prefix="avp-fit-") as tmp:
                    fits = _fit_figures(*fit, Path(tmp)) if fit is not None else []
                    page = ReportPage(
                        results,
                        df,
                        tables,
                        notes,
                        figures=written,
                        trial=chosen,
                        zoo=zoo_sections,
                        likelihood_figures=fits,
                    )
                    written.append(write_html(out / HTML_FILE, page))
            for path in written:
                typer.echo(f"wrote {path}", err=True)


def _zoo_files(paths: list[Path]) -> list[Path]:
    """The results CSVs of `--zoo`: a directory's `*.csv` (as `make zoo` passes them to `avp zoo table`),
    or the file itself."""
    files: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted(p.glob("*.csv"))
            if not found:
                raise UserError(f"--zoo {p}: the directory has no results CSVs; give the --out of `avp zoo run`")
            files += found
        else:
            files.append(p)
    return files


def _zoo_sections(files: list[Path]) -> list[tuple[str, str]]:
    """(title, markdown) of the zoo table, its targets and the negative-information effect: what `avp zoo
    table` prints, from the same functions."""
    from avp_cli.studies import zoo

    rows = zoo.load_zoo(files)
    t = zoo.zoo_table(rows)
    notes = "".join(f"- {n}\n" for n in rows.attrs["guess_notes"])
    sections = [("Zoo table", zoo.render_markdown(t) + notes)]
    sections.append(
        (
            f"Targets (best non-lookahead planner ≤ {zoo.TARGET_RATIO:g}× random's views, flipped ≤ random's + "
            f"{100 * zoo.FLIP_SLACK:g} point, within 2σ ≥ random's − {100 * zoo.COVERAGE_SLACK:g} points)",
            zoo.render_targets(zoo.targets(t)),
        )
    )
    effect = zoo.negative_information_effect(t)
    if not effect.empty:
        sections.append(
            (
                "Negative information (paper's filter → negative information, no movement cost)",
                zoo.render_negative(effect),
            )
        )
    return sections


def _fit_inputs(results: list[Path], likelihoods: Path) -> tuple[Any, Any]:
    """(config, likelihood table) of `--likelihoods`: the resolved config beside the first results file that has
    one, and the file checked against it (`models.likelihood.load_trained`)."""
    from avp_cli.models.likelihood import load_trained
    from avp_cli.report.load import config_path
    from avp_cli.sensors import kinds

    found = next((config_path(p) for p in results if config_path(p).is_file()), None)
    if found is None:
        looked = ", ".join(str(config_path(p)) for p in results)
        raise UserError(
            f"--likelihoods {likelihoods}: the fit figures need the run's resolved config beside its results "
            f"(looked for {looked})"
        )
    cfg = kinds.load(found)
    if kinds.kind_of(cfg).name != "synthetic":
        raise UserError(
            f"--likelihoods {likelihoods}: fit figures are drawn for synthetic configs; {found} is of the kind "
            f"{kinds.kind_of(cfg).name}"
        )
    return cfg, load_trained(cfg, found, likelihoods)


def _fit_figures(cfg, table, directory: Path) -> list[Path]:
    """The likelihood fit PNGs (`sensors.synthetic.fit.write_fit_figures`) drawn into `directory`."""
    from avp_cli.sensors.synthetic.fit import write_fit_figures

    return write_fit_figures(cfg, table, directory)
