"""`avp sweep`: run-trials over the Cartesian product of config values, one CSV with a column per swept key."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated

import typer

from avp_cli.cli.commands import options
from avp_cli.cli.commands.run_trials import stopped
from avp_cli.errors import UserError, reported_as_exit


@options.gathered
def sweep(
    config: options.Config,
    sets: Annotated[
        list[str],
        typer.Option(
            "--set",
            help="KEY=V1,V2,… : a config key path (planner.revisit_penalty, trials.stop.angular_std_deg, "
            "sensors[0].detection_probability) and its values (numbers, true/false, names, \\[lists]); repeat for "
            "several keys: every combination is a point. A scalar for a list key is a one-element list.",
            metavar="KEY=VALUES",
            show_default=False,
        ),
    ],
    run: options.RunOptions,
    out: Annotated[
        Path | None,
        options.out_option(
            "Combined results CSV (default: results/NAME_sweep.csv); each run's files go "
            "to FILE.runs/, FILE.config.yaml and FILE.provenance.json beside it."
        ),
    ] = None,
    *,
    controls: options.RunControls,
) -> None:
    """Run trials for every combination of the --set values and write them to one CSV, a column per swept
    key before the run-trials columns, points in --set order.

    Each point is validated like a config; points that differ only in thresholds,
    strategies, estimator or planner share one run. A point that changes a
    training key gets its own likelihood file, trained once into NAME-HASH.npz
    beside --likelihoods. Ctrl-C keeps the finished trials; the same command
    with --resume finishes the sweep. The table of views and errors per point
    goes to stdout; `avp report FILE --out DIR` draws it against each swept
    value (sweep.png) beside Table I per point. With --steps the per-step rows
    of every point go to one more CSV, the swept keys first.
    """
    with reported_as_exit():
        from avp_cli import report as rep
        from avp_cli.run import runner
        from avp_cli.run.sweep import plan_sweep, run_sweep

        again = _resume_command(
            config,
            sets,
            **vars(run),
            out=out,
            steps=controls.steps,
            backend=controls.backend if controls.backend != "numba" else None,
        )
        for s in sets if run.particles is not None else ():
            if s.partition("=")[0].strip() in ("estimator.count", "estimator"):
                raise UserError(f"--set {s} and --particles both choose estimator.count; give one of them")
        plan = plan_sweep(
            run.load(config),
            sets,
            config_path=config,
            likelihoods=run.likelihoods,
            out=out,
            **run.selection(),
            **controls.writing(),
            steps=controls.steps,
        )
        print(f"sweep of {len(plan.points)} points in {len(plan.runs)} runs into {plan.out}", file=sys.stderr)
        try:
            summary = run_sweep(plan, progress=controls.progress)
        except (runner.Interrupted, runner.WorkerDied) as exc:
            stopped(exc, f"; finish the sweep with: {again}")
        except runner.WriteFailed as exc:
            raise UserError(
                f"{exc}; the finished trials are kept; once it can be written, finish with: {again}"
            ) from None
        trained = f", {summary.trained} likelihood file{'s' * (summary.trained > 1)} trained" if summary.trained else ""
        also = f" (and their steps to {plan.steps})" if plan.steps is not None else ""
        print(
            f"wrote {summary.rows} rows ({summary.points} points, {summary.runs} runs{trained}) to {summary.out}"
            f"{also} in {summary.wall_s:.1f} s",
            file=sys.stderr,
        )
        df = rep.load_results([summary.out])
        typer.echo(rep.render({"sweep": rep.sweep_table(df)}), nl=False)


def _resume_command(config: Path, sets: list[str], **given) -> str:
    """The command that finishes this sweep: its arguments, then --resume."""
    parts = ["avp", "sweep", str(config)]
    for s in sets:
        parts += ["--set", s]
    for name, value in given.items():
        for v in value if isinstance(value, list) else [value]:
            if v is not None:
                parts += [f"--{name}", f"{v:g}" if isinstance(v, float) else str(v)]
    return shlex.join([*parts, "--resume"])
