"""`avp zoo plan|run|table|diagnose`: the zoo of objects (`avp_cli.studies.zoo`, `make zoo`).

`run` executes the zoo's steps in this process — each config's training (as ``avp train-likelihoods CONFIG
--if-needed``), then every variant's run (as ``avp run-trials VARIANT --likelihoods … --resume``) — so its
files are those of the shell commands `plan` prints, and running it again finishes (or keeps) every run.
"""

from __future__ import annotations

import dataclasses
import shlex
import sys
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import pandas as pd
import typer

from avp_cli.cli.commands import options
from avp_cli.cli.commands.run_trials import EXIT_INTERRUPTED
from avp_cli.errors import UserError, reported_as_exit
from avp_cli.studies import zoo

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="The zoo of objects (make zoo): every planner × filter variant on each zoo config, then one table.",
)

Configs = Annotated[list[Path], typer.Argument(help="Zoo configs (configs/zoo/*.yaml).", show_default=False)]
Out = Annotated[Path, typer.Option(help="Directory for the variant configs and the results.")]
Trials = Annotated[int, typer.Option(help="Trials per config.")]
MovementCost = Annotated[float, typer.Option(help="λ of the move variants, nats per metre.")]
Workers = Annotated[int, typer.Option(help="Worker processes of each run.")]
Lookahead = Annotated[list[str] | None, typer.Option(help="Config names that also run the lookahead.")]
LookaheadTrials = Annotated[int, typer.Option(help="Trials of the lookahead runs.")]
LookaheadCandidates = Annotated[int, typer.Option(help="First viewpoints the lookahead searches.")]


@dataclasses.dataclass(frozen=True)
class Variants:
    """The options `plan` and `run` share before `--avp`: the configs and their variants' runs."""

    configs: Configs
    out: Out = Path("results/zoo")
    trials: Trials = 300
    movement_cost: MovementCost = 0.05
    workers: Workers = 2

    def args(self) -> tuple[list[Path], Path, int, float, int]:
        """The leading arguments of `zoo.plan_commands` and `zoo.zoo_steps`."""
        return self.configs, self.out, self.trials, self.movement_cost, self.workers


@dataclasses.dataclass(frozen=True)
class Lookaheads:
    """The options `plan` and `run` share after `--avp`: which configs also run the lookahead, and how."""

    lookahead: Lookahead = None
    lookahead_trials: LookaheadTrials = 60
    lookahead_candidates: LookaheadCandidates = 4

    def args(self) -> tuple[list[str] | tuple[()], int, int]:
        """The lookahead arguments of `zoo.plan_commands` and `zoo.zoo_steps`."""
        return self.lookahead or (), self.lookahead_trials, self.lookahead_candidates


@app.command()
@options.gathered
def plan(
    variants: Variants,
    avp: Annotated[str, typer.Option(help="The avp executable.")] = "avp",
    lookaheads: Lookaheads = Lookaheads(),
) -> None:
    """Write the variant configs and print the shell commands of the zoo (one per line; `run` executes the
    same steps without a shell)."""
    with reported_as_exit():
        for line in zoo.plan_commands(*variants.args(), avp, *lookaheads.args()):
            print(line)


@app.command()
@options.gathered
def run(variants: Variants, lookaheads: Lookaheads = Lookaheads(), progress: options.Progress = True) -> None:
    """Write the variant configs, train each config's likelihoods if needed and run every variant's planners
    into OUT/NAME.VARIANT.csv (the files of `plan`'s commands), finished trials kept: the same command
    finishes an interrupted zoo. Training summaries go to stdout; progress, notes and each run's line to
    stderr."""
    from avp_cli.cli.commands import train
    from avp_cli.run import runner
    from avp_cli.sensors import kinds as experiment_kinds

    again = _again(*variants.args(), *lookaheads.args())
    out, workers = variants.out, variants.workers
    start = time.perf_counter()
    with reported_as_exit():
        steps = zoo.zoo_steps(*variants.args(), *lookaheads.args())
        runs = [s for s in steps if isinstance(s, zoo.ZooRun)]
        kept = 0
        for step in steps:
            if isinstance(step, zoo.Training):
                train.train_likelihoods(step.config, if_needed=True)
                continue
            cfg = experiment_kinds.load(step.config)
            plan = runner.prepare(
                cfg,
                step.likelihoods,
                config_path=step.config,
                trials=step.trials,
                strategies=list(step.strategies),
                planners=list(step.planners),
                workers=workers,
                out=step.out,
                resume=True,
            )
            for note in plan.notes:
                print(f"note: {note}", file=sys.stderr)
            try:
                summary = runner.execute(plan, progress=progress)
            except (runner.Interrupted, runner.WorkerDied) as exc:
                what = "interrupted" if isinstance(exc, runner.Interrupted) else f"a worker process died ({exc})"
                done = exc.summary.trials_run + exc.summary.trials_reused
                print(
                    f"{what} after {done} of {step.trials} trials of {step.out}; finish the zoo with: {again}",
                    file=sys.stderr,
                )
                raise typer.Exit(EXIT_INTERRUPTED if isinstance(exc, runner.Interrupted) else 1) from None
            except runner.WriteFailed as exc:
                raise UserError(
                    f"{exc}; the finished trials are kept; once it can be written, finish the zoo with: {again}"
                ) from None
            kept += summary.trials_reused == summary.trials
            print(
                f"zoo run {runs.index(step) + 1}/{len(runs)}: {summary.rows} rows to {summary.out} in "
                f"{summary.wall_s:.1f} s" + (f", {summary.trials_reused} trials kept" if summary.trials_reused else ""),
                file=sys.stderr,
            )
        print(
            f"zoo: {len(runs)} runs ({kept} already finished) into {out} in {time.perf_counter() - start:.0f} s wall",
            file=sys.stderr,
        )


def _again(configs, out, trials, movement_cost, workers, lookahead, lookahead_trials, lookahead_candidates) -> str:
    """The `avp zoo run` command line of these arguments (which finishes the zoo)."""
    parts = [
        "avp",
        "zoo",
        "run",
        *map(str, configs),
        "--out",
        str(out),
        "--trials",
        str(trials),
        "--movement-cost",
        f"{movement_cost:g}",
        "--workers",
        str(workers),
    ]
    for name in lookahead:
        parts += ["--lookahead", name]
    parts += ["--lookahead-trials", str(lookahead_trials), "--lookahead-candidates", str(lookahead_candidates)]
    return shlex.join(parts)


@app.command()
def table(
    results: Annotated[list[Path], typer.Argument(help="Results CSVs of the zoo.", show_default=False)],
    csv: Annotated[Path | None, typer.Option(help="Also write the table as CSV.")] = None,
) -> None:
    """Print the zoo table (markdown) of the results CSVs."""
    with reported_as_exit():
        rows = zoo.load_zoo(results)
        for note in rows.attrs["guess_notes"]:
            typer.echo(f"note: {note}", err=True)
        t = zoo.zoo_table(rows)
        print(zoo.render_markdown(t), end="")
        print(
            f"\nTargets (best non-lookahead planner ≤ {zoo.TARGET_RATIO:g}× random's views, flipped ≤ random's + "
            f"{100 * zoo.FLIP_SLACK:g} point, within 2σ ≥ random's − {100 * zoo.COVERAGE_SLACK:g} points):\n"
        )
        print(zoo.render_targets(zoo.targets(t)), end="")
        effect = zoo.negative_information_effect(t)
        if not effect.empty:
            print("\nNegative information (paper's filter → negative information, no movement cost):\n")
            print(zoo.render_negative(effect), end="")
        if csv is not None:
            t.to_csv(csv, index=False)


@app.command()
def diagnose(
    configs: Annotated[
        list[Path] | None,
        typer.Argument(help="Zoo configs (configs/zoo/*.yaml); none with --load.", show_default=False),
    ] = None,
    zoo_csv: Annotated[
        Path | None,
        typer.Option("--table", help="The zoo table CSV (`table --csv`): adds the paper planner's views ratio."),
    ] = None,
    figure: Annotated[Path | None, typer.Option(help="Write the diagnosis figure (PNG) here.")] = None,
    steps: Annotated[int, typer.Option(help="Replayed steps of paper-planned trials per config.")] = 200,
    threshold: Annotated[float, typer.Option(help="Stop threshold (°) of the ratio shown.")] = 17.5,
    save: Annotated[Path | None, typer.Option(help="Also write the replayed diagnoses here (.npz).")] = None,
    load: Annotated[
        Path | None, typer.Option(help="Read the diagnoses from a --save file instead of replaying configs.")
    ] = None,
) -> None:
    """Why the paper's planner gains or not (`avp_cli.studies.diagnosis`): a markdown table, optionally a figure."""
    from avp_cli.config.load import load_config
    from avp_cli.models.likelihood import load_trained
    from avp_cli.run.trials import TrialSetup
    from avp_cli.studies import diagnosis

    with reported_as_exit():
        ratios = {}
        if zoo_csv is not None:
            t = pd.read_csv(zoo_csv)
            sel = t[
                (t["planner"] == "merged_upper_bound")
                & ~t["negative_information"].astype(bool)
                & (t["movement_cost"] == 0)
                & np.isclose(t["stop_angular_std_deg"], threshold)
            ]
            ratios = dict(zip(sel["object"], sel["ratio"], strict=True))
        if (load is None) == (not configs):
            raise UserError("give either zoo configs or --load FILE (a --save of an earlier diagnosis)")
        if load is not None and not load.is_file():
            raise UserError(f"--load {load}: no such file (write it with --save)")

        def replayed(path):
            cfg = load_config(path)
            return diagnosis.diagnose(TrialSetup.build(cfg, load_trained(cfg, path)), steps)

        if load is not None:
            found = diagnosis.load(load)
        else:
            assert configs  # given, without --load (checked above)
            found = [replayed(p) for p in configs]
        print(
            "| config | steps | empty Ô(a) | all candidates empty | most common Ô(a) | p in [0.2, 0.5) | "
            "same choice as expected entropy | paper × random |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for d in found:
            mid = float(((d.probabilities >= 0.2) & (d.probabilities < 0.5)).mean())
            ratio = f"{ratios[d.config]:.3f}" if d.config in ratios else "–"
            print(
                f"| {d.config} | {d.steps} | {100 * d.share_empty:.0f} % | {100 * d.share_all_empty:.0f} % | "
                f"{100 * d.share_identical:.0f} % | {100 * mid:.0f} % | {100 * d.share_same_choice:.0f} % | "
                f"{ratio} |"
            )
        if save is not None:
            diagnosis.save(found, save)
        if figure is not None:
            diagnosis.figure(found, ratios, figure)
