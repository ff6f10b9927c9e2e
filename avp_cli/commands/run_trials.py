"""`avp run-trials`: the perception–action loop over many trials in parallel, CSV out."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated

import typer

from avp_cli import methods
from avp_cli.commands.options import Backend
from avp_cli.errors import UserError, reported_as_exit

EXIT_INTERRUPTED = 130


def whole_number(text: str) -> int:
    """A count as typed: 1000, 1_000 or 1e3 (whole numbers only); the limits are checked by the runner."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text.replace("_", ""))
    except ValueError:
        value = float("nan")
    if not value.is_integer():
        raise typer.BadParameter(f"must be a whole number (got {text!r})")
    return int(value)


def run_trials(
    config: Annotated[
        Path,
        typer.Argument(
            help="Experiment config (YAML), e.g. configs/octagon.yaml.", metavar="CONFIG", show_default=False
        ),
    ],
    likelihoods: Annotated[
        Path | None,
        typer.Option(
            "--likelihoods",
            help="Trained likelihood file (default: data/likelihoods/NAME.npz, where `avp train-likelihoods` "
            "writes it). Refused if it was trained for another config.",
            metavar="FILE",
            show_default=False,
        ),
    ] = None,
    trials: Annotated[
        int | None,
        typer.Option(
            "--trials",
            help="Number of trials, numbered 0..N-1 (default: trials.count of the config). Trial i has the "
            "same truth and starting viewpoint under every strategy and threshold.",
            metavar="N",
            parser=whole_number,
            show_default=False,
        ),
    ] = None,
    strategy: Annotated[
        list[str] | None,
        typer.Option(
            "--strategy",
            help=f"Viewpoint strategy: {' or '.join(methods.STRATEGIES)}; repeat for several (default: "
            "trials.strategies).",
            metavar="S",
            show_default=False,
        ),
    ] = None,
    threshold: Annotated[
        list[float] | None,
        typer.Option(
            "--threshold",
            help="Stop threshold on the merged angular std in degrees (> 0); repeat for several (default: "
            "trials.stop.angular_std_deg).",
            metavar="DEG",
            show_default=False,
        ),
    ] = None,
    estimator: Annotated[
        list[str] | None,
        typer.Option(
            "--estimator",
            help=f"State estimator: {' or '.join(methods.estimator_names())} (gmm is the paper's); repeat for "
            "several (default: estimator.kind).",
            metavar="|".join(methods.estimator_names()),
            show_default=False,
        ),
    ] = None,
    planner: Annotated[
        list[str] | None,
        typer.Option(
            "--planner",
            help="Criterion of the planned strategy, repeat for several (default: planner.criterion; "
            f"{methods.PAPER_CRITERION} is the paper's eq. 12): {methods.criteria_help()}. Each estimator runs "
            "the ones it supports.",
            metavar="P",
            show_default=False,
        ),
    ] = None,
    particles: Annotated[
        int | None,
        typer.Option(
            "--particles",
            help="Particles per class of the particle estimator (default: estimator.count).",
            metavar="N",
            parser=whole_number,
            show_default=False,
        ),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            help="Worker processes (default: all cores); 1 runs in this process. The results do not depend on it.",
            metavar="N",
            parser=whole_number,
            show_default=False,
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="Run the trials on a Dask cluster: a scheduler address (tcp://HOST:8786, started with `dask "
            "scheduler`), or local:N to start N worker processes on this machine (127.0.0.1 only). Needs "
            "avp-cli[cluster]; workers must run the same avp source. The results do not depend on it.",
            metavar="ADDRESS",
            show_default=False,
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Results CSV (default: results/NAME.csv); FILE.config.yaml (the resolved config) and "
            "FILE.provenance.json are written beside it. An existing file is refused unless --resume or --force; "
            "a second run on the same file is refused while the first runs.",
            metavar="FILE",
            show_default=False,
        ),
    ] = None,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="Finish an interrupted run: keep the trials already complete in --out (and --steps), redo "
            "the rest. Refused if the file is of another config, likelihood file or column set.",
        ),
    ] = False,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing --out (and --steps) file.")] = False,
    steps: Annotated[
        Path | None,
        typer.Option(
            "--steps",
            help="Also write a per-step CSV (viewpoint, detections, class probabilities, merged mean and std, "
            "entropy, posterior), for the figures of `avp report --steps`.",
            metavar="FILE",
            show_default=False,
        ),
    ] = None,
    backend: Backend = "numba",
    progress: Annotated[bool, typer.Option("--progress/--no-progress", help="Show a progress bar on stderr.")] = True,
) -> None:
    """Run every strategy × threshold over the same N trials and write one CSV row per trial × strategy ×
    threshold, sorted by strategy, threshold and trial.

    Rows are appended as trials finish: Ctrl-C or a kill keeps the finished
    trials, and the same command with --resume finishes the run.
    Errors, progress and the summary go to stderr; an existing output file
    is refused unless --resume or --force.
    """
    with reported_as_exit():
        from avp_cli import experiment_kinds, runner
        from avp_cli.likelihood import default_path

        cfg = experiment_kinds.load(config)
        if particles is not None:
            cfg = _with_particles(cfg, particles)
        plan = runner.prepare(
            cfg,
            likelihoods if likelihoods is not None else default_path(cfg),
            config_path=config,
            trials=trials,
            strategies=strategy,
            thresholds=threshold,
            estimators=estimator,
            planners=planner,
            workers=workers,
            scheduler=scheduler,
            out=out,
            steps_out=steps,
            resume=resume,
            force=force,
            backend=backend,
        )
        for note in plan.notes:
            print(f"note: {note}", file=sys.stderr)
        try:
            summary = runner.execute(plan, progress=progress)
        except (runner.Interrupted, runner.WorkerDied) as exc:
            s = exc.summary
            done = s.trials_run + s.trials_reused
            what = "interrupted" if isinstance(exc, runner.Interrupted) else f"a worker process died ({exc})"
            print(f"{what} after {done} of {s.trials} trials; finish with: {_resume_command(plan, likelihoods)}",
                  file=sys.stderr)
            raise typer.Exit(EXIT_INTERRUPTED if isinstance(exc, runner.Interrupted) else 1) from None
        except runner.WriteFailed as exc:
            s = exc.summary
            kept = f"{s.trials_run + s.trials_reused} of {s.trials} trials are finished in {plan.out}"
            raise UserError(f"{exc}; {kept}; once it can be written, finish with: "
                            f"{_resume_command(plan, likelihoods)}") from None
        per_trial = len(plan.combos)
        steps_note = f" and {summary.step_rows} step rows to {summary.steps_out}" if summary.steps_out else ""
        reused = f", {summary.trials_reused} trials kept from the earlier run" if summary.trials_reused else ""
        print(
            f"wrote {summary.rows} rows ({summary.trials} trials × {per_trial} strategy/threshold) to "
            f"{summary.out}{steps_note} in {summary.wall_s:.1f} s{reused}",
            file=sys.stderr,
        )


def _with_particles(cfg, particles: int):
    """`cfg` with `estimator.count` set, validated like the config file's value."""
    from avp_cli.config import validated

    d = cfg.model_dump(mode="json")
    d["estimator"]["count"] = particles
    return validated(d, f"--particles {particles}")


def _resume_command(plan, likelihoods: Path | None) -> str:
    """The command line that finishes `plan` (every selection spelled out)."""
    parts = ["avp", "run-trials", plan.config_path]
    if likelihoods is not None:
        parts += ["--likelihoods", str(plan.likelihoods)]
    parts += ["--trials", str(plan.trials)]
    for option, values in (
        ("--strategy", [m.strategy for m in plan.methods]),
        ("--estimator", [m.estimator for m in plan.methods]),
        ("--planner", [m.planner for m in plan.methods if m.strategy != "random"]),
    ):
        for v in dict.fromkeys(values):
            parts += [option, v]
    if any(m.estimator == "particles" for m in plan.methods):
        parts += ["--particles", str(plan.config.estimator.count)]
    for t in plan.thresholds:
        parts += ["--threshold", f"{t:g}" if float(f"{t:g}") == t else repr(t)]
    if plan.scheduler is not None:
        parts += ["--scheduler", plan.scheduler]
    if plan.backend != "numba":
        parts += ["--backend", plan.backend]
    parts += ["--out", str(plan.out)]
    if plan.steps_out is not None:
        parts += ["--steps", str(plan.steps_out)]
    parts += ["--resume"]
    return shlex.join(parts)
