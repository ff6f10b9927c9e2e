"""CLI options shared by several commands (one definition, one help text), as typer `Annotated` types.

    def run_trials(config: options.Config, trials: options.Trials = None, ...) -> None: ...

`avp sweep` takes the options of `avp run-trials` and applies each to every point; `--out` is each command's
own (its default and files differ). `avp bench` shares `--backend`. A group of options two commands share in
the same order is one dataclass (`RunOptions`), spelled out into the command's parameters by `gathered`.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar, get_type_hints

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


def config_argument(help: str) -> Any:
    """The CONFIG argument of a command (a YAML path)."""
    return typer.Argument(help=help, metavar="CONFIG", show_default=False)


def out_option(help: str) -> Any:
    """A command's ``--out FILE`` (its own help and default; `file_option` refuses a directory)."""
    return typer.Option("--out", help=help, metavar="FILE", parser=file_option, show_default=False)


def _count(flag: str, help: str) -> Any:
    """An optional whole-number option ``FLAG N`` (1000, 1_000 or 1e3)."""
    return typer.Option(flag, help=help, metavar="N", parser=whole_number, show_default=False)


def _named(flag: str, help: str, metavar: str) -> Any:
    """An option ``FLAG METAVAR`` whose default the help text names (the config's value)."""
    return typer.Option(flag, help=help, metavar=metavar, show_default=False)


Config = Annotated[Path, config_argument("Experiment config (YAML), e.g. configs/octagon.yaml.")]
Likelihoods = Annotated[
    Path | None,
    _named(
        "--likelihoods",
        "Trained likelihood file (default: data/likelihoods/NAME.npz, where `avp train-likelihoods` "
        "writes it; trained first when missing). Refused if missing or trained for another config.",
        "FILE",
    ),
]
Trials = Annotated[
    int | None,
    _count(
        "--trials",
        "Number of trials, numbered 0..N-1 (default: trials.count of the config). Trial i has the "
        "same truth and starting viewpoint under every strategy and threshold.",
    ),
]
Strategy = Annotated[
    list[str] | None,
    _named(
        "--strategy",
        f"Viewpoint strategy: {' or '.join(methods.STRATEGIES)}; repeat for several (default: trials.strategies).",
        "S",
    ),
]
Threshold = Annotated[
    list[float] | None,
    _named(
        "--threshold",
        "Stop threshold on the merged angular std in degrees (> 0); repeat for several (default: "
        "trials.stop.angular_std_deg).",
        "DEG",
    ),
]
Estimator = Annotated[
    list[str] | None,
    _named(
        "--estimator",
        f"State estimator: {' or '.join(methods.estimator_names())} (gmm is the paper's); repeat for "
        "several (default: estimator.kind).",
        "|".join(methods.estimator_names()),
    ),
]
Planner = Annotated[
    list[str] | None,
    _named(
        "--planner",
        "Criterion of the planned strategy, repeat for several (default: planner.criterion; "
        f"{methods.PAPER_CRITERION} is the paper's eq. 12): {methods.criteria_help()}. Each estimator runs "
        "the ones it supports.",
        "P",
    ),
]
Particles = Annotated[
    int | None, _count("--particles", "Particles per class of the particle estimator (default: estimator.count).")
]
Workers = Annotated[
    int | None,
    _count(
        "--workers", "Worker processes (default: all cores); 1 runs in this process. The results do not depend on it."
    ),
]
Scheduler = Annotated[
    str | None,
    _named(
        "--scheduler",
        "Run the trials on a Dask cluster: a scheduler address (tcp://HOST:8786, started with `dask "
        "scheduler`), or local:N to start N worker processes on this machine (127.0.0.1 only). Needs "
        "avp-cli\\[cluster]; workers must run the same avp source. The results do not depend on it.",
        "ADDRESS",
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


@dataclasses.dataclass(frozen=True)
class RunOptions:
    """The options of `avp run-trials` that `avp sweep` applies to every point, in their --help order."""

    likelihoods: Likelihoods = None
    trials: Trials = None
    strategy: Strategy = None
    threshold: Threshold = None
    estimator: Estimator = None
    planner: Planner = None
    particles: Particles = None
    workers: Workers = None
    scheduler: Scheduler = None

    def selection(self) -> dict[str, Any]:
        """The keyword arguments of `runner.prepare` and `plan_sweep` that these options choose."""
        return {
            "trials": self.trials,
            "strategies": self.strategy,
            "thresholds": self.threshold,
            "estimators": self.estimator,
            "planners": self.planner,
            "workers": self.workers,
            "scheduler": self.scheduler,
        }

    def load(self, config: Path):
        """The config at `config` with `--particles` applied."""
        from avp_cli.sensors import kinds

        return with_particles(kinds.load(config), self.particles)


@dataclasses.dataclass(frozen=True)
class RunControls:
    """The options after --out that `avp run-trials` and `avp sweep` share, in their --help order: what becomes
    of an existing output (--resume, --force), the per-step CSV, the backend and the progress bar."""

    resume: Resume = False
    force: Force = False
    steps: Steps = None
    backend: Backend = "numba"
    progress: Progress = True

    def writing(self) -> dict[str, Any]:
        """--resume, --force and --backend as the keyword arguments of `runner.prepare` and `plan_sweep`."""
        return {"resume": self.resume, "force": self.force, "backend": self.backend}


F = TypeVar("F", bound=Callable[..., Any])


def gathered(command: F) -> F:
    """`command` as typer sees it: each parameter annotated by a dataclass (`RunOptions`, `zoo.Variants`) is
    replaced, in its place, by that dataclass's fields (their `Annotated` types and defaults); the command is
    called with them gathered into one instance again."""
    hints = get_type_hints(command, include_extras=True)
    groups: dict[str, Any] = {n: t for n, t in hints.items() if isinstance(t, type) and dataclasses.is_dataclass(t)}
    params: list[inspect.Parameter] = []
    for p in inspect.signature(command).parameters.values():
        if p.name not in groups:
            params.append(p.replace(annotation=hints[p.name]))
            continue
        types = get_type_hints(groups[p.name], include_extras=True)
        params += [
            inspect.Parameter(
                f.name,
                p.kind,
                default=inspect.Parameter.empty if f.default is dataclasses.MISSING else f.default,
                annotation=types[f.name],
            )
            for f in dataclasses.fields(groups[p.name])
        ]

    @functools.wraps(command)
    def spelled_out(**given: Any) -> Any:
        for name, group in groups.items():
            given[name] = group(**{f.name: given.pop(f.name) for f in dataclasses.fields(group)})
        return command(**given)

    spelled_out.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    spelled_out.__annotations__ = {p.name: p.annotation for p in params}
    return spelled_out  # type: ignore[return-value]
