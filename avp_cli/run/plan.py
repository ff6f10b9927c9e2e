"""A run of trials, validated: `prepare` builds the `RunPlan` that `avp_cli.run.runner.execute` runs.

`prepare` checks everything and writes nothing: the options (with upper bounds), the outputs (the policy of
`avp_cli.io.outputs`: no input, directory, device or unrelated existing file is ever replaced; writable, with
room), the likelihood file, and with ``resume`` the existing files (`avp_cli.run.resume`). `run_hash` names what
makes a row: two runs with the same hash produce the same row for the same (trial, method, threshold).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from avp_cli.config.schema import MAX_TRIALS, Config
from avp_cli.errors import UserError
from avp_cli.filtering.backend import BACKENDS
from avp_cli.io.outputs import Input, Output, check_outputs, check_unlocked, sidecar_paths
from avp_cli.io.provenance import file_sha256, source_sha256
from avp_cli.planning.methods import ESTIMATORS, STRATEGIES, Method
from avp_cli.planning.methods import expand as trial_methods
from avp_cli.run.engines import engine_kind, engine_name
from avp_cli.run.resume import reusable_trials
from avp_cli.sensors import kinds as experiment_kinds

#: Config keys that only select which rows a run produces; they are left out of `config_hash`, so a
#: resumed run may add trials, strategies, thresholds or estimators to a file.
ROW_SELECTING_KEYS = (
    ("trials", "count"),
    ("trials", "strategies"),
    ("trials", "stop", "angular_std_deg"),
    ("estimator", "kind"),
    ("planner", "criterion"),
)
HASH_CHARS = 16  # hex digits of the run hash stored in every row (the provenance has all 64)
RESULT_ROW_BYTES, STEP_ROW_BYTES = 200, 300  # lower bounds of a row's size, for the free-space check
_STAMP_BYTES = 1 << 16


# ------------------------------------------------------------------------------------------ hashes, config


def row_defining(cfg: Config) -> dict:
    """The resolved config as data without `ROW_SELECTING_KEYS`: what decides the value of every row."""
    d = cfg.model_dump(mode="json")
    for *parents, key in ROW_SELECTING_KEYS:
        node = d
        for p in parents:
            node = node[p]
        node.pop(key, None)
    return d


def run_hash(cfg: Config, likelihood_sha256: str) -> str:
    """sha256 hex of the resolved config without `ROW_SELECTING_KEYS`, plus the likelihood file's sha256.

    Two runs with the same hash produce the same row for the same (trial, method, threshold)."""
    text = json.dumps(row_defining(cfg), sort_keys=True, separators=(",", ":")) + "\n" + likelihood_sha256
    return hashlib.sha256(text.encode()).hexdigest()


def effective_config(
    cfg: Config,
    trials: int,
    strategies: Sequence[str],
    thresholds: Sequence[float],
    estimators: Sequence[str],
    planners: Sequence[str],
) -> Config:
    """The config as run: the command-line selections written into `trials.*`, `estimator.kind` and
    `planner.criterion` (the first of several; the rows carry each)."""
    d = cfg.model_dump(mode="json")
    d["trials"]["count"] = int(trials)
    d["trials"]["strategies"] = list(strategies)
    d["trials"]["stop"]["angular_std_deg"] = [float(t) for t in thresholds]
    d["estimator"]["kind"] = estimators[0]
    d["planner"]["criterion"] = planners[0]
    return experiment_kinds.revalidated(cfg, d, "the config with the command-line options")


# ------------------------------------------------------------------------------------------ the plan


@dataclass(frozen=True)
class RunPlan:
    """A validated run: everything `execute` needs; building it writes nothing."""

    config: Config  # the effective config (`effective_config`)
    config_path: str  # for messages and provenance
    likelihoods: Path
    likelihood_sha256: str
    run_hash: str  # full sha256; rows carry its first HASH_CHARS digits
    methods: tuple[Method, ...]  # (estimator, strategy, planner); random has planner "random"
    thresholds: tuple[float, ...]
    trials: int
    workers: int  # worker processes (`EngineKind.check`; 0: those of a remote scheduler)
    out: Path
    steps_out: Path | None
    resume: bool
    force: bool
    reuse: np.ndarray = field(repr=False)  # (trials,) bool: trials whose rows are kept from the files
    previous_provenance: list = field(default_factory=list, repr=False)
    notes: tuple[str, ...] = ()  # warnings for the user (e.g. kept rows from other code)
    scanned: tuple = field(default=(), repr=False)  # `_stamp` of the files when `reuse` was found
    engine: str = "local"  # the name of its engine (`avp_cli.run.engines.ENGINES`)
    address: str | None = None  # of the engine's connection (--scheduler: a Dask scheduler or local:N)
    backend: str = "numba"  # of the GMM estimator and its criterion (`avp_cli.filtering.backend`); not hashed

    @property
    def config_hash(self) -> str:
        return self.run_hash[:HASH_CHARS]

    @property
    def combos(self) -> list[tuple[str, str, str, float]]:
        """(estimator, strategy, planner, threshold) of every row of one trial, in run order."""
        return [(m.estimator, m.strategy, m.criterion, t) for m in self.methods for t in self.thresholds]

    @property
    def locked(self) -> list[tuple[Path | None, str]]:
        """The files the run's lock covers (with their options): the results file (and so the files beside
        it) and the steps file."""
        return [(self.out, "--out"), (self.steps_out, "--steps")]


def _dedupe(values):
    return list(dict.fromkeys(values))


def prepare(
    cfg: Config,
    likelihoods: Path,
    *,
    config_path: str | Path = "CONFIG",
    trials: int | None = None,
    strategies: Sequence[str] | None = None,
    thresholds: Sequence[float] | None = None,
    estimators: Sequence[str] | None = None,
    planners: Sequence[str] | None = None,
    workers: int | None = None,
    out: Path | None = None,
    steps_out: Path | None = None,
    resume: bool = False,
    force: bool = False,
    scheduler: str | None = None,
    backend: str = "numba",
    engine: str | None = None,
) -> RunPlan:
    """Validate a run (options, outputs, likelihood file, existing files) without writing anything.

    `scheduler` is the address of the engine's connection (``--scheduler``), `engine` a name of
    `avp_cli.run.engines.ENGINES` (default: `engine_name(scheduler)`). Raises `UserError` with one message
    saying what to do."""
    config_path = str(config_path)
    if resume and force:
        raise UserError("--resume keeps the finished trials and --force overwrites them; give one of them")
    if backend not in BACKENDS:
        raise UserError(f"--backend must be one of {', '.join(BACKENDS)} (got {backend!r})")
    source = "--trials" if trials is not None else f"{config_path}: trials.count"
    trials = cfg.trials.count if trials is None else trials
    if trials < 1:
        raise UserError(f"{source} must be at least 1 (got {trials})")
    if trials > MAX_TRIALS:
        raise UserError(f"{source} must be at most {MAX_TRIALS} (got {trials}); split a larger study into runs")
    engine = engine_name(scheduler) if engine is None else engine
    workers = engine_kind(engine).check(scheduler, workers)
    strategies = _dedupe(cfg.trials.strategies if not strategies else strategies)
    unknown = [s for s in strategies if s not in STRATEGIES]
    if unknown:
        raise UserError(f"unknown strategy {unknown[0]!r} (known: {', '.join(STRATEGIES)})")
    source = "--threshold" if thresholds else f"{config_path}: trials.stop.angular_std_deg"
    thresholds = _dedupe(float(t) for t in (cfg.trials.stop.angular_std_deg if not thresholds else thresholds))
    bad = [t for t in thresholds if not (np.isfinite(t) and t > 0)]
    if bad:
        raise UserError(f"{source} must be a positive angle in degrees (got {bad[0]:g})")
    estimators = _dedupe([cfg.estimator.kind] if not estimators else estimators)
    unknown = [e for e in estimators if e not in ESTIMATORS]
    if unknown:
        raise UserError(f"unknown estimator {unknown[0]!r} (known: {', '.join(ESTIMATORS)})")
    planners = _dedupe([cfg.planner.criterion] if not planners else planners)
    try:
        methods = trial_methods(estimators, strategies, planners)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    experiment_kinds.check_run(cfg, methods, steps_out, config_path)

    plan = RunPlan(
        config=effective_config(cfg, trials, strategies, thresholds, estimators, planners),
        config_path=config_path,
        likelihoods=Path(likelihoods),
        likelihood_sha256="",
        run_hash="",
        methods=tuple(methods),
        thresholds=tuple(thresholds),
        trials=trials,
        workers=workers,
        out=Path("results") / f"{cfg.name}.csv" if out is None else Path(out),
        steps_out=None if steps_out is None else Path(steps_out),
        resume=resume,
        force=force,
        reuse=np.zeros(trials, dtype=bool),
        engine=engine,
        address=scheduler,
        backend=backend,
    )
    check_unlocked(plan.locked)
    check_outputs(run_outputs(plan), run_inputs(plan))
    experiment_kinds.check_trained(cfg, config_path, plan.likelihoods)  # refuses a missing or stale file
    sha = file_sha256(plan.likelihoods)
    plan = dataclasses.replace(plan, likelihood_sha256=sha, run_hash=run_hash(plan.config, sha))
    return with_resume_state(plan) if resume else plan


def run_inputs(plan: RunPlan) -> list[Input]:
    ins = [Input(plan.likelihoods, "the likelihood file")]
    if os.path.lexists(plan.config_path):
        ins.append(Input(Path(plan.config_path), "the config"))
    return ins


def run_outputs(plan: RunPlan) -> list[Output]:
    """Every file the run writes (the lock files aside), with what it may replace and the room it needs."""
    replace = plan.resume or plan.force
    rows = int((~plan.reuse).sum()) * len(plan.combos)
    hint = "add --resume to finish that run or --force to overwrite it"
    config_yaml, prov = sidecar_paths(plan.out)
    beside = "add --force to overwrite it, or give another --out"
    outs = [Output(plan.out, "the results file", "--out", replace, hint, "CSV file", 2 * rows * RESULT_ROW_BYTES)]
    if plan.steps_out is not None:
        outs.append(
            Output(plan.steps_out, "the steps file", "--steps", replace, hint, "CSV file", 2 * rows * STEP_ROW_BYTES)
        )
    outs += [
        Output(config_yaml, "the run's resolved config", None, replace, beside),
        Output(prov, "the run's provenance record", None, replace, beside),
    ]
    return outs


def with_resume_state(plan: RunPlan) -> RunPlan:
    """`plan` with the trials its existing files hold complete, their earlier provenance and notes (as it
    is when the files have not changed since that was found)."""
    stamp = _stamp(plan)
    if plan.scanned == stamp:
        return plan
    reuse = reusable_trials(plan)
    prev = previous_provenance(plan.out) if reuse.any() else []
    notes: tuple[str, ...] = ()
    if prev and prev[-1].get("source_sha256") not in (None, source_sha256()):
        notes = (
            f"the avp source code changed since {plan.out} was started; the {int(reuse.sum())} kept trials "
            "come from the older code (use --force to redo them)",
        )
    return dataclasses.replace(plan, reuse=reuse, previous_provenance=prev, notes=notes, scanned=stamp)


def _stamp(plan: RunPlan) -> tuple[tuple[int, int, int, int, str] | None, ...]:
    """What identifies the contents of the files a resume reads: (device, inode, size, mtime, digest of the
    first and last 64 KiB) of each — a rewrite, an append or an edit changes it."""
    out: list[tuple[int, int, int, int, str] | None] = []
    for path in (plan.out, plan.steps_out, sidecar_paths(plan.out)[1]):
        if path is None:
            out.append(None)
            continue
        try:
            with open(path, "rb") as f:
                st = os.fstat(f.fileno())
                h = hashlib.sha256(f.read(_STAMP_BYTES))
                f.seek(max(st.st_size - _STAMP_BYTES, 0))
                h.update(f.read(_STAMP_BYTES))
        except OSError:
            out.append(None)
            continue
        out.append((st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, h.hexdigest()))
    return tuple(out)


def previous_provenance(out: Path) -> list:
    """The provenance records of earlier runs into `out` (that of files named `<stem>.provenance.json`
    by older versions too, when it names `out`)."""
    legacy = out.with_name(f"{out.stem}.provenance.json")
    for path in (sidecar_paths(out)[1], legacy):
        try:
            prov = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if not isinstance(prov, dict) or (path == legacy and prov.get("results") != str(out)):
            continue
        earlier = prov.pop("previous_runs", [])
        return [*earlier, prov] if isinstance(earlier, list) else [prov]
    return []
