"""CLI options shared by several commands (one definition, one help text), as typer `Annotated` types.

    def run_trials(config: options.Config, trials: options.Trials = None, ...) -> None: ...

`avp sweep` takes the options of `avp run-trials` and applies each to every point; `--out` is each command's
own (its default and files differ). `avp bench` shares `--backend`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from avp_cli.filtering.backend import BACKENDS
from avp_cli.io.outputs import file_option
from avp_cli.planning import methods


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


Config = Annotated[
    Path,
    typer.Argument(help="Experiment config (YAML), e.g. configs/octagon.yaml.", metavar="CONFIG", show_default=False),
]
Likelihoods = Annotated[
    Path | None,
    typer.Option(
        "--likelihoods",
        help="Trained likelihood file (default: data/likelihoods/NAME.npz, where `avp train-likelihoods` "
        "writes it; trained first when missing). Refused if missing or trained for another config.",
        metavar="FILE",
        show_default=False,
    ),
]
Trials = Annotated[
    int | None,
    typer.Option(
        "--trials",
        help="Number of trials, numbered 0..N-1 (default: trials.count of the config). Trial i has the "
        "same truth and starting viewpoint under every strategy and threshold.",
        metavar="N",
        parser=whole_number,
        show_default=False,
    ),
]
Strategy = Annotated[
    list[str] | None,
    typer.Option(
        "--strategy",
        help=f"Viewpoint strategy: {' or '.join(methods.STRATEGIES)}; repeat for several (default: trials.strategies).",
        metavar="S",
        show_default=False,
    ),
]
Threshold = Annotated[
    list[float] | None,
    typer.Option(
        "--threshold",
        help="Stop threshold on the merged angular std in degrees (> 0); repeat for several (default: "
        "trials.stop.angular_std_deg).",
        metavar="DEG",
        show_default=False,
    ),
]
Estimator = Annotated[
    list[str] | None,
    typer.Option(
        "--estimator",
        help=f"State estimator: {' or '.join(methods.estimator_names())} (gmm is the paper's); repeat for "
        "several (default: estimator.kind).",
        metavar="|".join(methods.estimator_names()),
        show_default=False,
    ),
]
Planner = Annotated[
    list[str] | None,
    typer.Option(
        "--planner",
        help="Criterion of the planned strategy, repeat for several (default: planner.criterion; "
        f"{methods.PAPER_CRITERION} is the paper's eq. 12): {methods.criteria_help()}. Each estimator runs "
        "the ones it supports.",
        metavar="P",
        show_default=False,
    ),
]
Particles = Annotated[
    int | None,
    typer.Option(
        "--particles",
        help="Particles per class of the particle estimator (default: estimator.count).",
        metavar="N",
        parser=whole_number,
        show_default=False,
    ),
]
Workers = Annotated[
    int | None,
    typer.Option(
        "--workers",
        help="Worker processes (default: all cores); 1 runs in this process. The results do not depend on it.",
        metavar="N",
        parser=whole_number,
        show_default=False,
    ),
]
Scheduler = Annotated[
    str | None,
    typer.Option(
        "--scheduler",
        help="Run the trials on a Dask cluster: a scheduler address (tcp://HOST:8786, started with `dask "
        "scheduler`), or local:N to start N worker processes on this machine (127.0.0.1 only). Needs "
        "avp-cli\\[cluster]; workers must run the same avp source. The results do not depend on it.",
        metavar="ADDRESS",
        show_default=False,
    ),
]
Resume = Annotated[
    bool,
    typer.Option(
        "--resume",
        help="Finish an interrupted run: keep the trials already complete in --out and --steps (a sweep's: "
        "in its runs' files), redo the rest. Refused if a file is of another config, likelihood file or column "
        "set.",
    ),
]
Force = Annotated[
    bool, typer.Option("--force", help="Overwrite an existing --out (and --steps) and the files beside it.")
]
Steps = Annotated[
    Path | None,
    typer.Option(
        "--steps",
        help="Also write a per-step CSV (viewpoint, detections, class probabilities, merged mean and std, "
        "entropy, posterior), for the figures of `avp report --steps`.",
        metavar="FILE",
        parser=file_option,
        show_default=False,
    ),
]


def _backend(value: str) -> str:
    if value not in BACKENDS:
        raise typer.BadParameter(f"must be one of {', '.join(BACKENDS)} (got {value!r})")
    return value


Backend = Annotated[
    str,
    typer.Option(
        "--backend",
        help="How the GMM estimator and its entropy criterion compute: numba (compiled kernels, "
        "avp_cli.kernels) or numpy (the reference implementation). The rows are the same (floats within "
        "1e-9); only the time differs. Recorded in the provenance, not part of the config hash.",
        metavar="|".join(BACKENDS),
        callback=_backend,
    ),
]
Progress = Annotated[bool, typer.Option("--progress/--no-progress", help="Show a progress bar on stderr.")]


def with_particles(cfg, particles: int | None):
    """`cfg` with `estimator.count` set (validated like the config file's value); `cfg` itself for None."""
    if particles is None:
        return cfg
    from avp_cli.sensors.kinds import kind_of

    return kind_of(cfg).with_particles(cfg, particles)
