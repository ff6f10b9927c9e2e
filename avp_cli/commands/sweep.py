"""`avp sweep`: run-trials over the Cartesian product of config values, one CSV with a column per swept key."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated

import typer

from avp_cli import methods
from avp_cli.commands.run_trials import EXIT_INTERRUPTED, whole_number
from avp_cli.errors import UserError, reported_as_exit


def sweep(
    config: Annotated[
        Path,
        typer.Argument(help="Experiment config (YAML), e.g. configs/octagon.yaml.", metavar="CONFIG",
                       show_default=False),
    ],
    sets: Annotated[
        list[str],
        typer.Option(
            "--set",
            help="KEY=V1,V2,… : a config key path (planner.revisit_penalty, trials.stop.angular_std_deg, "
            "sensors[0].detection_probability) and its values (numbers, true/false, names, [lists]); repeat for "
            "several keys: every combination is a point. A scalar for a list key is a one-element list.",
            metavar="KEY=VALUES",
            show_default=False,
        ),
    ],
    likelihoods: Annotated[
        Path | None,
        typer.Option("--likelihoods", help="Trained likelihood file of CONFIG (default: data/likelihoods/NAME.npz). "
                     "A point that changes a training key gets its own, trained once into NAME-HASH.npz beside it.",
                     metavar="FILE", show_default=False),
    ] = None,
    trials: Annotated[
        int | None,
        typer.Option("--trials", help="Trials per point (default: trials.count).", metavar="N", parser=whole_number,
                     show_default=False),
    ] = None,
    strategy: Annotated[
        list[str] | None,
        typer.Option("--strategy", help=f"{' or '.join(methods.STRATEGIES)}; repeat for several (default: "
                     "trials.strategies).", metavar="S", show_default=False),
    ] = None,
    threshold: Annotated[
        list[float] | None,
        typer.Option("--threshold", help="Stop threshold in degrees; repeat for several (default: "
                     "trials.stop.angular_std_deg).", metavar="DEG", show_default=False),
    ] = None,
    estimator: Annotated[
        list[str] | None,
        typer.Option("--estimator", help="State estimator; repeat for several (default: estimator.kind).",
                     metavar="|".join(methods.estimator_names()), show_default=False),
    ] = None,
    planner: Annotated[
        list[str] | None,
        typer.Option("--planner", help="Criterion of the planned strategy; repeat for several (default: "
                     "planner.criterion).", metavar="P", show_default=False),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option("--workers", help="Worker processes of each run (default: all cores).", metavar="N",
                     parser=whole_number, show_default=False),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="Run on a Dask cluster (tcp://HOST:8786, or local:N): one client for "
                     "every point (see `avp run-trials --help`).", metavar="ADDRESS", show_default=False),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Combined results CSV (default: results/NAME_sweep.csv); each run's files go "
                     "to FILE.runs/, FILE.config.yaml and FILE.provenance.json beside it.", metavar="FILE",
                     show_default=False),
    ] = None,
    report: Annotated[
        Path | None,
        typer.Option("--report", help="Also write sweep.md, sweep.csv (views and errors with 95 % CI per point "
                     "and method) and sweep.png (them against each swept value) into DIR.", metavar="DIR",
                     show_default=False),
    ] = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Finish an interrupted sweep: every run keeps its finished trials.")
    ] = False,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing sweep's files.")] = False,
    progress: Annotated[bool, typer.Option("--progress/--no-progress", help="Show progress on stderr.")] = True,
) -> None:
    """Run trials for every combination of the --set values and write them to one CSV, a column per swept
    key before the run-trials columns, points in --set order.

    Each point is validated like a config; points that differ only in thresholds,
    strategies, estimator or planner share one run. Ctrl-C keeps the finished
    trials; the same command with --resume finishes the sweep. The table of
    views and errors per point goes to stdout.
    """
    with reported_as_exit():
        from avp_cli import runner, sweep_report
        from avp_cli.config import load_config
        from avp_cli.sweep import plan_sweep, run_sweep

        if report is not None:
            from avp_cli.outputs import check_directory

            check_directory(report, "--report", sweep_report.REPORT_FILES, replace=True)
        again = _resume_command(config, sets, likelihoods=likelihoods, trials=trials, strategy=strategy,
                                threshold=threshold, estimator=estimator, planner=planner, workers=workers,
                                scheduler=scheduler, out=out)
        plan = plan_sweep(load_config(config), sets, config_path=config, likelihoods=likelihoods, out=out,
                          trials=trials, strategies=strategy, thresholds=threshold, estimators=estimator,
                          planners=planner, workers=workers, scheduler=scheduler, resume=resume,
                          force=force)
        print(f"sweep of {len(plan.points)} points in {len(plan.runs)} runs into {plan.out}", file=sys.stderr)
        try:
            summary = run_sweep(plan, progress=progress)
        except (runner.Interrupted, runner.WorkerDied) as exc:
            what = "interrupted" if isinstance(exc, runner.Interrupted) else f"a worker process died ({exc})"
            print(f"{what}; finish the sweep with: {again}", file=sys.stderr)
            raise typer.Exit(EXIT_INTERRUPTED if isinstance(exc, runner.Interrupted) else 1) from None
        except runner.WriteFailed as exc:
            raise UserError(f"{exc}; the finished trials are kept; once it can be written, finish with: "
                            f"{again}") from None
        trained = f", {summary.trained} likelihood file{'s' * (summary.trained > 1)} trained" if summary.trained else ""
        print(f"wrote {summary.rows} rows ({summary.points} points, {summary.runs} runs{trained}) to {summary.out} "
              f"in {summary.wall_s:.1f} s", file=sys.stderr)
        table = sweep_report.sweep_table(sweep_report.load_sweep(summary.out))
        typer.echo(sweep_report.render(table), nl=False)
        if report is not None:
            for path in sweep_report.write_report(summary.out, report):
                print(f"wrote {path}", file=sys.stderr)


def _resume_command(config: Path, sets: list[str], **options) -> str:
    """The command that finishes this sweep: its arguments, then --resume."""
    parts = ["avp", "sweep", str(config)]
    for s in sets:
        parts += ["--set", s]
    for name, value in options.items():
        for v in value if isinstance(value, list) else [value]:
            if v is not None:
                parts += [f"--{name}", f"{v:g}" if isinstance(v, float) else str(v)]
    return shlex.join([*parts, "--resume"])
