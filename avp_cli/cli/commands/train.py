"""`avp train-likelihoods`: fit the feature likelihoods of a config offline."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from avp_cli.cli.commands import options
from avp_cli.errors import UserError, reported_as_exit
from avp_cli.sensors.base import Training


def train_likelihoods(
    config: options.Config,
    out: Annotated[
        Path | None,
        options.out_option("Likelihood file to write (default: data/likelihoods/NAME.npz, NAME from the config)."),
    ] = None,
    plot: Annotated[
        Path | None,
        typer.Option(
            "--plot",
            help="Also write into DIR, per object × feature, the fitted detection probability against the "
            "sensor's true one (over θ at the trial region's centre per viewpoint, over x–y at a fixed θ; the "
            "trial-region MAE in the title: NAME_FEATURE_fit.png) and the 2σ extents per viewpoint "
            "(NAME_FEATURE.png).",
            metavar="DIR",
            show_default=False,
        ),
    ] = None,
    if_needed: Annotated[
        bool,
        typer.Option(
            "--if-needed",
            help="Do nothing when FILE exists, was trained for this config (same config hash) and fits it; "
            "retrain a stale, damaged or unreadable FILE.",
        ),
    ] = False,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite an existing FILE (without it, an existing FILE is refused).")
    ] = False,
) -> None:
    """Sample the state space, fit every object × feature likelihood by EM (BIC picks the number of
    components) in the camera frame, move it to every viewpoint and write them with their calibration to
    one .npz file. For an image config (experiment B): the SIFT feature database of the training views and
    the per-type likelihoods with their calibration, its counts printed (--plot: Figures 6 and 7); the
    running sensor's detection grid is built by `avp build CONFIG`.

    Progress goes to stderr; the summary table (components, spread, worst calibration over the sampling
    distribution and over trials.true_pose_region) to stdout; a warning to stderr for every likelihood whose
    error where the trials happen exceeds 0.15.
    """
    with reported_as_exit():
        from avp_cli.run.engines import map_tasks
        from avp_cli.sensors.kinds import kind_of, load

        cfg = load(config)
        kind = kind_of(cfg)
        target = out if out is not None else kind.default_likelihoods(cfg)
        lock = _check_outputs(config, target, plot, replace=force or if_needed)
        kind.train(cfg, Training(config, target, plot, if_needed, lock, _save, echo=typer.echo, map_tasks=map_tasks))


def train_default(cfg, config: Path, progress: bool = True) -> Path:
    """Train the default likelihood file of `cfg` (`ExperimentKind.default_likelihoods`, which does not
    exist) as `avp train-likelihoods CONFIG --if-needed` does, saying so on stderr; its summary goes to stderr
    too (stdout is the calling command's). Returns its path."""
    from avp_cli.run.engines import map_tasks
    from avp_cli.sensors.kinds import kind_of

    kind = kind_of(cfg)
    target = kind.default_likelihoods(cfg)
    print(
        f"note: {target} does not exist: training it first, as `avp train-likelihoods {config}` does", file=sys.stderr
    )
    lock = _check_outputs(config, target, None, replace=True)
    echo = lambda text: print(text, file=sys.stderr)  # noqa: E731
    request = Training(config, target, None, True, lock, _save, echo=echo, progress=progress, map_tasks=map_tasks)
    kind.train(cfg, request)
    return target


def _save(trained, target: Path, elapsed: float) -> None:
    """`trained.save(target)`; a failed write says what was lost and what was kept."""
    try:
        trained.save(target)
    except OSError as exc:
        kept = "the existing file is unchanged" if target.exists() else "nothing was written"
        raise UserError(
            f"cannot write {target}: {exc.strerror or exc}; the {elapsed:.1f} s of training were not saved and {kept}"
        ) from None


def _check_outputs(config: Path, target: Path, plot: Path | None, replace: bool):
    """The output policy for the likelihood file and the figures, before any training; returns the lock to
    hold while training and saving."""
    from avp_cli.io.outputs import Input, Output, OutputLock, check_directory, check_outputs, check_unlocked

    inputs = [Input(config, "the config")]
    hint = "add --force to overwrite it, or --if-needed to keep it when it is up to date"
    check_unlocked([(target, "--out")])
    check_outputs([Output(target, "the likelihood file", "--out", replace, hint, ".npz file")], inputs)
    if plot is not None:
        check_directory(plot, "--plot", [], [*inputs, Input(target, "the likelihood file")])
    return OutputLock([(target, "--out")])
