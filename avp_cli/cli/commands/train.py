"""`avp train-likelihoods`: fit the feature likelihoods of a config offline."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from avp_cli.errors import UserError, reported_as_exit
from avp_cli.io.outputs import file_option


def train_likelihoods(
    config: Annotated[
        Path,
        typer.Argument(
            help="Experiment config (YAML), e.g. configs/octagon.yaml.", metavar="CONFIG", show_default=False
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Likelihood file to write (default: data/likelihoods/NAME.npz, NAME from the config).",
            metavar="FILE",
            parser=file_option,
            show_default=False,
        ),
    ] = None,
    plot: Annotated[
        Path | None,
        typer.Option(
            "--plot",
            help="Also write one PNG per object × feature "
            "(2σ ellipses over the viewpoint ring, angular extent) into DIR.",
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
    running sensor's detection grid is built by `python -m avp_cli.sensors.image.build CONFIG`.

    Progress goes to stderr; the summary table (components, spread, worst calibration over the sampling
    distribution and over trials.true_pose_region) to stdout; a warning to stderr for every likelihood whose
    error where the trials happen exceeds 0.15.
    """
    with reported_as_exit():
        from avp_cli.models.likelihood import default_path
        from avp_cli.sensors import kinds as experiment_kinds

        cfg = experiment_kinds.load(config)
        if experiment_kinds.is_image(cfg):
            _train_image(cfg, config, out, plot, if_needed, force)
            return
        _train_table(cfg, config, out if out is not None else default_path(cfg), plot, if_needed, force)


def train_default(cfg, config: Path, progress: bool = True) -> Path:
    """Train the default likelihood file of `cfg` (`likelihood.default_path`, which does not exist) as
    `avp train-likelihoods CONFIG --if-needed` does, saying so on stderr; its summary goes to stderr too
    (stdout is the calling command's). Returns its path."""
    from avp_cli.models.likelihood import default_path

    target = default_path(cfg)
    print(f"note: {target} does not exist: training it first, as `avp train-likelihoods {config}` does",
          file=sys.stderr)
    _train_table(cfg, config, target, None, if_needed=True, force=False, progress=progress,
                 echo=lambda text: print(text, file=sys.stderr))
    return target


def _train_table(cfg, config: Path, target: Path, plot: Path | None, if_needed: bool, force: bool,
                 progress: bool = True, echo=typer.echo) -> None:
    """`train_likelihoods` of a table config into `target` (a progress bar on stderr); the summary and the
    saved file's line via `echo`."""
    from avp_cli.models.likelihood import retrain_reason
    from avp_cli.models.plots import plot_likelihoods
    from avp_cli.sensors.synthetic.training import summary
    from avp_cli.sensors.synthetic.training import train_likelihoods as train

    lock = _check_outputs(config, target, plot, replace=force or if_needed)
    if if_needed and target.is_file():
        reason = retrain_reason(cfg, target)
        if reason is None:
            print(f"{target} is up to date (config hash {cfg.likelihood_hash()[:12]})", file=sys.stderr)
            return
        print(f"{target} {reason}: retraining", file=sys.stderr)
    with lock:
        start = time.perf_counter()
        try:
            table = train(cfg, progress=progress)
        except UserError as exc:  # a config that validates but from which nothing can be learnt
            raise UserError(f"{config}: {exc}") from None
        elapsed = time.perf_counter() - start
        _save(table, target, elapsed)
    echo(summary(table))
    echo(f"wrote {target} in {elapsed:.1f} s (config hash {table.metadata['config_hash'][:12]})")
    for line in table.metadata.get("warnings", []):  # fidelity where the trials happen
        print(line, file=sys.stderr)
    if plot is not None:
        try:
            paths = plot_likelihoods(table, cfg, plot)
        except OSError as exc:
            raise UserError(f"cannot write the figures into --plot {plot}: {exc.strerror or exc}; the "
                            f"likelihoods are saved in {target}") from None
        print(f"wrote {len(paths)} figures to {plot}", file=sys.stderr)


def _train_image(cfg, config: Path, out: Path | None, plot: Path | None, if_needed: bool, force: bool) -> None:
    """`train_likelihoods` of an image config: the feature database and type likelihoods into one file."""
    from avp_cli.sensors.image import train as image_train
    from avp_cli.sensors.image.build import up_to_date

    target = out if out is not None else image_train.default_path(cfg)
    lock = _check_outputs(config, target, plot, replace=force or if_needed)
    model = up_to_date(cfg, target) if if_needed else None
    if model is not None:
        print(f"{target} is up to date (config hash {cfg.likelihood_hash()[:12]})", file=sys.stderr)
    else:
        with lock:
            start = time.perf_counter()
            model = image_train.train_image_model(cfg, progress=True)
            elapsed = time.perf_counter() - start
            _save(model, target, elapsed)
        typer.echo(f"wrote {target} in {elapsed:.1f} s with {cfg.workers} workers (config hash "
                   f"{cfg.likelihood_hash()[:12]})")
    typer.echo(image_train.summary(model))
    if plot is not None:
        from avp_cli.sensors.image.figures import figure6, figure7

        try:
            plot.mkdir(parents=True, exist_ok=True)
            paths = [figure6(cfg, model, plot / "figure6.png"), figure7(model, plot / "figure7.png")]
        except OSError as exc:
            raise UserError(f"cannot write the figures into --plot {plot}: {exc.strerror or exc}; the "
                            f"likelihoods are saved in {target}") from None
        print(f"wrote {paths[0]} and {paths[1]}", file=sys.stderr)


def _save(trained, target: Path, elapsed: float) -> None:
    """`trained.save(target)`; a failed write says what was lost and what was kept."""
    try:
        trained.save(target)
    except OSError as exc:
        kept = "the existing file is unchanged" if target.exists() else "nothing was written"
        raise UserError(f"cannot write {target}: {exc.strerror or exc}; the {elapsed:.1f} s of training "
                        f"were not saved and {kept}") from None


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
