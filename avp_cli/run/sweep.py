"""A sweep: one run of trials for every point of the Cartesian product of `--set KEY=V1,V2,…` values.

    sweep = plan_sweep(load_config("configs/octagon.yaml"), ["planner.revisit_penalty=0,1,2"],
                       config_path="configs/octagon.yaml", out=Path("results/sweep.csv"))
    run_sweep(sweep)            # results/sweep.csv: one column per swept key, then the run-trials columns

* ``--set`` keys and values: `avp_cli.config.overrides` (config key paths, numbers, booleans, YAML lists; a scalar
  for a list key is a one-element list). Each point is validated like a config file; a bad key or value is
  a `UserError` naming its ``--set``, before anything is written.
* Points that differ only in what selects rows (`run_plan.ROW_SELECTING_KEYS`: thresholds, strategies,
  estimator kind, planner criterion, trial count) share one run: its rows are those of each point's own run
  (the run hash ignores those keys, and all thresholds of a trial run in one pass), so a threshold sweep
  costs one pass (one per threshold for a stop-aware planner, `avp_cli.run.trials.run_trial_thresholds`). A
  run's files are ``OUT.runs/run-NNN.csv`` with their resolved config and provenance.
* Likelihoods: a run whose training keys (`Config.likelihood_hash`) are the config's uses the given
  likelihood file; any other is trained once into ``DIR/NAME-HASH.npz`` beside it (HASH: the first 12 hex
  digits of its config hash) and found there by later sweeps. An image config's runs must keep its trained
  model and detection grid (minutes of rendering each): a point that changes them is refused.
* ``OUT`` is rebuilt from the runs' files at the end (point order, then `records.RESULT_SORT`); with
  ``OUT.config.yaml`` (the base config) and ``OUT.provenance.json`` (the points, runs and likelihood files).
  ``resume`` continues every run (`runner`), so a killed sweep finishes with the same command + ``--resume``;
  an existing OUT (steps file, records) that is not this sweep's is refused first (`resume.check_sweep_files`).

Long on purpose (≈ 480 lines): planning a sweep (its points, runs, outputs and likelihood files) and running
it share the `Sweep` plan and its checks; the option parsing lives in `config.overrides`.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from avp_cli.config.overrides import Setting, assign, parse_sets
from avp_cli.config.schema import Config
from avp_cli.errors import UserError
from avp_cli.io import provenance
from avp_cli.io.csvfiles import RowReader, complete_lines, csv_line, read_header
from avp_cli.io.outputs import Input, Output, OutputLock, atomic_output, check_outputs, sidecar_paths, write_atomic
from avp_cli.planning.methods import Method, expand
from avp_cli.run.engines import engine_kind, engine_name
from avp_cli.run.plan import row_defining
from avp_cli.run.records import result_columns, step_columns
from avp_cli.run.resume import check_sweep_files
from avp_cli.sensors import kinds as experiment_kinds
from avp_cli.sensors.synthetic.kind import HASH_DIGITS  # noqa: F401  (of a cache file's name, importable here)

#: --set keys that a run-trials option also sets: key -> (option, its `plan_sweep` argument).
OPTION_KEYS = {
    "trials.count": ("--trials", "trials"),
    "trials.strategies": ("--strategy", "strategies"),
    "trials.stop.angular_std_deg": ("--threshold", "thresholds"),
    "estimator.kind": ("--estimator", "estimators"),
    "planner.criterion": ("--planner", "planners"),
}


# ------------------------------------------------------------------------------------------------ points


@dataclass(frozen=True)
class Selection:
    """What rows a point's own run has: the run-trials options or its config's keys."""

    trials: int
    strategies: tuple[str, ...]
    thresholds: tuple[float, ...]
    estimators: tuple[str, ...]
    planners: tuple[str, ...]

    @property
    def methods(self) -> list[Method]:
        return expand(self.estimators, self.strategies, self.planners)


@dataclass(frozen=True)
class Point:
    values: tuple  # one per setting, as given
    config: Config
    selection: Selection
    run: int = -1  # index of the run that makes its rows


def _culprits(path: str, settings: Sequence[Setting]) -> list[Setting]:
    return [
        s
        for s in settings
        if path == s.key or path.startswith((s.key + ".", s.key + "[")) or s.key.startswith((path + ".", path + "["))
    ]


def validate_point(base: dict, settings: Sequence[Setting], values: Sequence, config_path: str, like=None) -> Config:
    """The config of one point, of the kind of `like` (default synthetic; an image config's relative paths
    resolve against its file); `UserError` naming the ``--set`` a problem's key path is under (or every
    value of the point for a problem across keys)."""
    data = assign(base, settings, values)
    kind = experiment_kinds.KINDS[experiment_kinds.DEFAULT] if like is None else experiment_kinds.kind_of(like)
    file = None if like is None else kind.source_of(like)
    mark = "\x00point" if file is None else str(file)
    try:
        return kind.validated(data, mark if file is None else file)
    except UserError as exc:
        lines = []
        for line in str(exc).splitlines():
            rest = line.removeprefix(mark + ": ")
            culprits = _culprits(rest.split(": ", 1)[0], settings)
            if len(culprits) == 1:
                source = f"--set {culprits[0].text}"
            else:
                point = " ".join(f"{s.key}={s.column(v)}" for s, v in zip(settings, values, strict=True))
                source = f"{config_path} with --set {point}"
            lines.append(f"{source}: {rest}")
        raise UserError("\n".join(lines)) from None


def selection(cfg: Config, options: dict) -> Selection:
    """The rows of a run of `cfg` with the run-trials `options` (trials, strategies, thresholds, estimators,
    planners; None or empty: the config's)."""
    return Selection(
        trials=options.get("trials") or cfg.trials.count,
        strategies=tuple(options.get("strategies") or cfg.trials.strategies),
        thresholds=tuple(float(t) for t in (options.get("thresholds") or cfg.trials.stop.angular_std_deg)),
        estimators=tuple(options.get("estimators") or [cfg.estimator.kind]),
        planners=tuple(options.get("planners") or [cfg.planner.criterion]),
    )


def _row_key(cfg: Config) -> str:
    """The config without `ROW_SELECTING_KEYS`: points with the same key share a run."""
    return json.dumps(row_defining(cfg), sort_keys=True)


# ------------------------------------------------------------------------------------------------ the sweep


@dataclass(frozen=True)
class SweepRun:
    """One run of trials serving one or more points."""

    index: int  # 1, 2, …
    config: Config  # of its first point
    points: tuple[int, ...]
    options: dict  # the run-trials selections (unions over its points)
    likelihoods: Path
    train: bool  # its likelihood file is to be trained (and cached)
    out: Path
    steps_out: Path | None = None  # its per-step CSV, when the sweep writes one


@dataclass(frozen=True)
class Sweep:
    config: Config
    config_path: str
    settings: tuple[Setting, ...]
    points: tuple[Point, ...]
    runs: tuple[SweepRun, ...]
    out: Path
    columns: tuple[str, ...]  # of OUT: the swept keys, then the results columns
    workers: int | None
    scheduler: str | None  # the address of the engine's connection (--scheduler)
    resume: bool
    force: bool
    backend: str = "numba"  # of every run (`avp_cli.filtering.backend`)
    plans: tuple = ()  # per run its `RunPlan`, None until its likelihoods are trained
    steps: Path | None = None  # the combined per-step CSV (the swept keys, then the steps columns), if any
    engine: str = "local"  # the name of every run's engine (`avp_cli.run.engines.ENGINES`)


def _union(lists) -> list:
    return list(dict.fromkeys(v for values in lists for v in values))


def _points(base: dict, settings: Sequence[Setting], options: dict, config_path: str, like) -> list[Point]:
    """Every point, validated as a config of `like`'s kind, with the index of its run (points differing only
    in rows share one)."""
    points: list[Point] = []
    runs: dict[str, int] = {}  # `_row_key` -> index of its run
    for values in itertools.product(*(s.values for s in settings)):
        pc = validate_point(base, settings, values, config_path, like)
        sel = selection(pc, options)
        try:
            expand(sel.estimators, sel.strategies, sel.planners)
        except ValueError as exc:
            point = " ".join(f"{s.key}={s.column(v)}" for s, v in zip(settings, values, strict=True))
            raise UserError(f"{config_path} with --set {point}: {exc}") from None
        points.append(Point(tuple(values), pc, sel, runs.setdefault(_row_key(pc), len(runs))))
    columns = result_columns(points[0].config)
    if any(result_columns(p.config) != columns for p in points):
        raise UserError(
            "--set: the points have different results columns (state dims, objects); sweep them in separate sweeps"
        )
    return points


def _run_options(options: dict, selections: Sequence[Selection]) -> dict:
    """The run-trials selections of a run: the options given, else the union of its points'."""
    out = dict(options)
    out["trials"] = options["trials"] or max(s.trials for s in selections)
    for name in ("strategies", "thresholds", "estimators", "planners"):
        out[name] = options[name] or _union(getattr(s, name) for s in selections)
    return out


def _likelihood_file(cfg: Config, rc: Config, base: Path, config_path: str, index: int, given: bool) -> Path:
    """The likelihood file of a run of config `rc` in a sweep of `cfg` (`ExperimentKind.sweep_likelihoods`:
    for the synthetic kind the base file or a cache file named by `rc`'s training hash; an image config's
    runs keep its trained model and detection grid)."""
    return experiment_kinds.kind_of(cfg).sweep_likelihoods(cfg, rc, base, config_path, index, given)


def _outputs(out: Path, steps: Path | None, runs: Sequence[SweepRun], replace: bool) -> list[Output]:
    hint = "add --resume to finish that sweep or --force to overwrite it"
    outputs = [
        Output(out, "the sweep's results file", "--out", replace, hint, "CSV file"),
        *(Output(p, "a file beside --out", None, replace, hint) for p in sidecar_paths(out)),
    ]
    if steps is not None:
        outputs.append(Output(steps, "the sweep's steps file", "--steps", replace, hint, "CSV file"))
    for r in runs:
        if r.train:
            outputs.append(Output(r.likelihoods, f"the likelihood file of sweep run {r.index}"))
        noun = f"a file of sweep run {r.index}"
        mine = (r.out, *sidecar_paths(r.out), *([r.steps_out] if r.steps_out is not None else []))
        outputs += [Output(p, noun, None, replace, hint) for p in mine]
    return outputs


def plan_sweep(
    cfg: Config,
    sets: Sequence[str],
    *,
    config_path: str | Path = "CONFIG",
    likelihoods: Path | None = None,
    out: Path | None = None,
    trials: int | None = None,
    strategies: Sequence[str] | None = None,
    thresholds: Sequence[float] | None = None,
    estimators: Sequence[str] | None = None,
    planners: Sequence[str] | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    force: bool = False,
    backend: str = "numba",
    steps: Path | None = None,
    engine: str | None = None,
) -> Sweep:
    """Validate a sweep (every point, its runs, outputs and likelihood files) without writing anything.

    The run-trials options (`trials` … `planners`) apply to every point; a `--set` of the key an option
    also sets is refused. With `steps`, every run also writes its per-step CSV and the sweep combines them
    into `steps` as it combines the results. `scheduler` and `engine` choose the engine as in `plan.prepare`."""
    config_path = str(config_path)
    if resume and force:
        raise UserError("--resume keeps the finished trials and --force overwrites them; give one of them")
    engine = engine_name(scheduler) if engine is None else engine
    engine_kind(engine).check(scheduler, workers)
    base = cfg.model_dump(mode="json")
    settings = parse_sets(sets, base)
    options = {
        "trials": trials,
        "strategies": strategies,
        "thresholds": thresholds,
        "estimators": estimators,
        "planners": planners,
    }
    for s in settings:
        option, name = OPTION_KEYS.get(s.key, ("", ""))
        if option and options[name]:
            raise UserError(f"--set {s.text} and {option} both choose {s.key}; give one of them")
    points = _points(base, settings, options, config_path, cfg)
    out = Path("results") / f"{cfg.name}_sweep.csv" if out is None else Path(out)
    base_lik = experiment_kinds.kind_of(cfg).default_likelihoods(cfg) if likelihoods is None else Path(likelihoods)
    runs: list[SweepRun] = []
    for k in range(max(p.run for p in points) + 1):
        members = tuple(i for i, p in enumerate(points) if p.run == k)
        rc = points[members[0]].config
        lik = _likelihood_file(cfg, rc, base_lik, config_path, k + 1, likelihoods is not None)
        train = not lik.exists() and all(r.likelihoods != lik for r in runs)  # the first run needing it trains
        run_out = out.with_name(f"{out.name}.runs") / f"run-{k + 1:03d}.csv"
        runs.append(
            SweepRun(
                k + 1,
                rc,
                members,
                _run_options(options, [points[i].selection for i in members]),
                lik,
                train,
                run_out,
                None if steps is None else run_out.with_name(f"run-{k + 1:03d}.steps.csv"),
            )
        )
    trained_base = any(r.train and r.likelihoods == base_lik for r in runs)
    inputs = [] if trained_base else [Input(base_lik, "the likelihood file")]
    if Path(config_path).exists():
        inputs.append(Input(Path(config_path), "the config"))
    steps = None if steps is None else Path(steps)
    check_outputs(_outputs(out, steps, runs, resume or force), inputs)
    sweep = Sweep(
        cfg,
        config_path,
        tuple(settings),
        tuple(points),
        tuple(runs),
        out,
        tuple([s.key for s in settings] + result_columns(points[0].config)),
        workers,
        scheduler,
        resume,
        force,
        backend,
        steps=steps,
        engine=engine,
    )
    # every run whose likelihoods exist is validated in full now, the others once they are trained
    plans = tuple(prepare_run(sweep, r) if r.likelihoods.exists() else None for r in runs)
    if resume:
        check_sweep_files(sweep, plans)  # OUT is continued only if this sweep wrote it
    return dataclasses.replace(sweep, plans=plans)


def prepare_run(sweep: Sweep, run: SweepRun):
    """The `runner.RunPlan` of one run of `sweep` (its likelihood file must exist)."""
    from avp_cli.run.plan import prepare

    return prepare(
        run.config,
        run.likelihoods,
        config_path=sweep.config_path,
        out=run.out,
        workers=sweep.workers,
        scheduler=sweep.scheduler,
        engine=sweep.engine,
        resume=sweep.resume,
        force=sweep.force,
        backend=sweep.backend,
        steps_out=run.steps_out,
        **run.options,
    )


# ------------------------------------------------------------------------------------------------ running


@dataclass(frozen=True)
class SweepSummary:
    out: Path
    rows: int
    points: int
    runs: int
    trained: int  # likelihood files trained by this call
    wall_s: float


def _log(message: str) -> None:
    print(message, file=sys.stderr)


def _train(run: SweepRun, progress: bool) -> bool:
    """Train and save the likelihoods of `run` unless another sweep did meanwhile; True if trained."""
    kind = experiment_kinds.kind_of(run.config)
    with OutputLock([(run.likelihoods, "--likelihoods")]):
        if run.likelihoods.exists() and kind.stale(run.config, run.likelihoods) is None:
            return False
        if progress:
            _log(f"sweep run {run.index}: training its likelihoods into {run.likelihoods}")
        kind.fit(run.config, progress=progress).save(run.likelihoods)
    return True


def _describe(sweep: Sweep, run: SweepRun) -> str:
    """The swept values of a run's points: "planner.revisit_penalty=0.5 trials.stop.angular_std_deg=10,20"."""
    return " ".join(
        f"{s.key}=" + ",".join(dict.fromkeys(s.column(sweep.points[i].values[j]) for i in run.points))
        for j, s in enumerate(sweep.settings)
    )


def _provenance(sweep: Sweep, plans: list, started: str, wall: float, complete: bool) -> dict:
    return {
        **provenance.environment(),
        "config": sweep.config.name,
        "config_file": sweep.config_path,
        "sweep": [{"key": s.key, "values": [s.column(v) for v in s.values]} for s in sweep.settings],
        "points": [
            {"values": {s.key: s.column(v) for s, v in zip(sweep.settings, p.values, strict=True)}, "run": p.run + 1}
            for p in sweep.points
        ],
        "runs": [
            {
                "run": r.index,
                "results": str(r.out),
                "likelihood_file": str(r.likelihoods),
                "likelihood_config_hash": r.config.likelihood_hash(),
                "config_hash_column": plans[r.index - 1].config_hash if len(plans) >= r.index else None,
            }
            for r in sweep.runs
        ],
        "scheduler": sweep.scheduler,
        "workers": sweep.workers,
        "backend": sweep.backend,
        "results": str(sweep.out),
        "started": started,
        "wall_s": round(wall, 3),
        "complete": complete,
    }


def run_sweep(sweep: Sweep, progress: bool = False) -> SweepSummary:
    """Train what is missing, run (or resume) every run of `sweep` under the lock of OUT, then write OUT.
    Raises what `runner.execute` raises (`Interrupted`, `WorkerDied`, `WriteFailed`): the finished trials
    are in the runs' files and the same sweep with ``resume`` finishes it."""
    from avp_cli.run import runner

    t0, started = time.perf_counter(), provenance.now()
    config_yaml, prov = sidecar_paths(sweep.out)
    plans: list = []
    with engine_kind(sweep.engine).open(sweep.scheduler), OutputLock([(sweep.out, "--out")]):
        trained = sum(_train(r, progress) for r in sweep.runs if r.train)
        plans += [
            plan if plan is not None else prepare_run(sweep, r) for r, plan in zip(sweep.runs, sweep.plans, strict=True)
        ]
        if sweep.resume:  # again, under the lock and with every run's config_hash known, before any write
            check_sweep_files(sweep, tuple(plans))
        header = "".join(f"# --set {s.text}\n" for s in sweep.settings)
        write_atomic(config_yaml, header + sweep.config.resolved_yaml())
        write_atomic(prov, json.dumps(_provenance(sweep, plans, started, 0.0, False), indent=2) + "\n")
        for r, plan in zip(sweep.runs, plans, strict=True):
            for note in plan.notes:
                _log(f"note: sweep run {r.index}: {note}")
            if progress:
                _log(f"sweep run {r.index}/{len(sweep.runs)}: {_describe(sweep, r)}")
            runner.execute(plan, progress=progress)
        rows = combine(sweep)
        write_atomic(
            prov, json.dumps(_provenance(sweep, plans, started, time.perf_counter() - t0, True), indent=2) + "\n"
        )
    return SweepSummary(sweep.out, rows, len(sweep.points), len(sweep.runs), trained, time.perf_counter() - t0)


def combine(sweep: Sweep) -> int:
    """Write OUT (and the steps file) from the runs' files: each point's rows (in point order) after its swept
    values; returns the result rows written. Raises RuntimeError if a point's rows are not all there (a run
    not complete)."""
    total = _combined(sweep, sweep.out, sweep.columns, lambda run: run.out, per_trial=True)
    if sweep.steps is not None:
        swept = [s.key for s in sweep.settings]
        _combined(
            sweep, sweep.steps, swept + step_columns(sweep.points[0].config), lambda run: run.steps_out, per_trial=False
        )
    return total


def _combined(sweep: Sweep, dest: Path, columns: Sequence[str], source, per_trial: bool) -> int:
    """Write `dest` from each point's lines of its run's file `source(run)` (CSV with the method columns),
    after the point's swept values; with `per_trial` check there is one line per trial × method × threshold."""
    keys = ("estimator", "strategy", "planner", "stop_angular_std_deg", "trial")
    total = 0
    with atomic_output(dest) as dst:
        dst.write(csv_line(columns).encode())
        for p in sweep.points:
            path = source(sweep.runs[p.run])
            read = RowReader(read_header(path) or [], keys)
            sel = p.selection
            wanted = {(m.estimator, m.strategy, m.criterion, t) for m in sel.methods for t in sel.thresholds}
            prefix = csv_line([s.column(v) for s, v in zip(sweep.settings, p.values, strict=True)]).rstrip("\n")
            n = 0
            for _, line, number in complete_lines(path):
                vals = read(line)
                if vals is None:
                    raise RuntimeError(f"{path}: line {number} has a wrong number of fields")
                e, s, pl, t, trial = vals
                if int(trial) < sel.trials and (e, s, pl, float(t)) in wanted:
                    dst.write(prefix.encode() + b"," + line)
                    n += 1
            if per_trial and n != sel.trials * len(wanted):
                raise RuntimeError(f"{path} has {n} rows of a point that needs {sel.trials * len(wanted)}")
            total += n
    return total
