"""`avp run-trials`: the perception–action loop over many trials in parallel, CSV out."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated, NoReturn

import typer

from avp_cli.cli.commands import options, train
from avp_cli.errors import UserError, reported_as_exit

EXIT_INTERRUPTED = 130


@options.gathered
def run_trials(
    config: options.Config,
    run: options.RunOptions,
    out: Annotated[
        Path | None,
        options.out_option(
            "Results CSV (default: results/NAME.csv); FILE.config.yaml (the resolved config) and "
            "FILE.provenance.json are written beside it. An existing file is refused unless --resume or --force; "
            "a second run on the same file is refused while the first runs."
        ),
    ] = None,
    *,
    controls: options.RunControls,
) -> None:
    """Run every strategy × threshold over the same N trials and write one CSV row per trial × strategy ×
    threshold, sorted by strategy, threshold and trial.

    Rows are appended as trials finish: Ctrl-C or a kill keeps the finished
    trials, and the same command with --resume finishes the run. A missing
    default likelihood file is trained first (as train-likelihoods does).
    Errors, progress and the summary go to stderr; an existing output file
    is refused unless --resume or --force.
    """
    with reported_as_exit():
        from avp_cli.run import runner
        from avp_cli.sensors import kinds as experiment_kinds

        cfg = run.load(config)
        likelihoods = run.likelihoods
        default = experiment_kinds.kind_of(cfg).default_likelihoods(cfg)

        def prepare(trained: Path) -> runner.RunPlan:
            return runner.prepare(
                cfg,
                trained,
                config_path=config,
                **run.selection(),
                out=out,
                steps_out=controls.steps,
                **controls.writing(),
            )

        try:
            plan = prepare(likelihoods if likelihoods is not None else default)
        except experiment_kinds.NotTrained:  # everything else is valid: a missing default file is trained
            if likelihoods is not None:
                raise
            plan = prepare(train.train_default(cfg, config, controls.progress))
        for note in plan.notes:
            print(f"note: {note}", file=sys.stderr)
        try:
            summary = runner.execute(plan, progress=controls.progress)
        except (runner.Interrupted, runner.WorkerDied) as exc:
            s = exc.summary
            done = s.trials_run + s.trials_reused
            again = _resume_command(plan, likelihoods)
            stopped(exc, f" after {done} of {s.trials} trials; finish with: {again}")
        except runner.WriteFailed as exc:
            s = exc.summary
            kept = f"{s.trials_run + s.trials_reused} of {s.trials} trials are finished in {plan.out}"
            raise UserError(
                f"{exc}; {kept}; once it can be written, finish with: {_resume_command(plan, likelihoods)}"
            ) from None
        per_trial = len(plan.combos)
        steps_note = f" and {summary.step_rows} step rows to {summary.steps_out}" if summary.steps_out else ""
        reused = f", {summary.trials_reused} trials kept from the earlier run" if summary.trials_reused else ""
        print(
            f"wrote {summary.rows} rows ({summary.trials} trials × {per_trial} strategy/threshold) to "
            f"{summary.out}{steps_note} in {summary.wall_s:.1f} s{reused}",
            file=sys.stderr,
        )


def stopped(exc: Exception, rest: str) -> NoReturn:
    """Say on stderr why a run stopped (Ctrl-C, `runner.Interrupted`; a lost worker, `runner.WorkerDied`)
    followed by `rest` (how to finish it), then exit 130 or 1."""
    from avp_cli.run import runner

    interrupted = isinstance(exc, runner.Interrupted)
    print(f"{'interrupted' if interrupted else f'a worker process died ({exc})'}{rest}", file=sys.stderr)
    raise typer.Exit(EXIT_INTERRUPTED if interrupted else 1) from None


def _resume_command(plan, likelihoods: Path | None) -> str:
    """The command line that finishes `plan` (every selection spelled out)."""
    parts = ["avp", "run-trials", plan.config_path]
    if likelihoods is not None:
        parts += ["--likelihoods", str(plan.likelihoods)]
    parts += ["--trials", str(plan.trials)]
    for option, values in (
        ("--strategy", [m.strategy for m in plan.methods]),
        ("--estimator", [m.estimator for m in plan.methods]),
        ("--planner", [m.criterion for m in plan.methods if m.strategy != "random"]),
    ):
        for v in dict.fromkeys(values):
            parts += [option, v]
    if any(m.estimator == "particles" for m in plan.methods):
        parts += ["--particles", str(plan.config.estimator.count)]
    for t in plan.thresholds:
        parts += ["--threshold", f"{t:g}" if float(f"{t:g}") == t else repr(t)]
    if plan.address is not None:
        parts += ["--scheduler", plan.address]
    if plan.backend != "numba":
        parts += ["--backend", plan.backend]
    parts += ["--out", str(plan.out)]
    if plan.steps_out is not None:
        parts += ["--steps", str(plan.steps_out)]
    parts += ["--resume"]
    return shlex.join(parts)
