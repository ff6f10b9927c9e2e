"""Many trials in parallel, CSV out: the library behind `avp run-trials`.

    plan = prepare(load_config("configs/octagon.yaml"), Path("data/likelihoods/octagon.npz"), workers=2)
    summary = execute(plan, progress=True)          # or run_trials(...) for both steps

* `prepare` (`avp_cli.run.plan`) validates everything and writes nothing.
* `execute` holds an exclusive lock on the results and steps files for its lifetime (a second run on them
  is refused at once, naming the holder's PID), re-checks the outputs under it, then runs the trials on an
  engine (`avp_cli.run.engines`: one trial index is one work unit, every method × threshold of it): the one
  `plan.engine` names, its connection (the cluster of ``scheduler``) opened and checked before anything is
  written.
* Rows are appended as trials finish (header first, flushed after each trial; the steps rows of a trial
  before its result rows). At the end both files are rewritten sorted by `records.RESULT_SORT` /
  `records.STEP_SORT` in bounded memory (`csvfiles.sort_csv`) and replaced atomically.
* Every value is a pure function of (resolved config, likelihood file, trial index), so the sorted files are
  byte-identical for any worker count apart from `records.TIMING_COLUMNS`.
* ``resume`` keeps the trials whose rows are complete and redoes the rest; the final files equal those of
  an uninterrupted run (timing aside). A failed write (disk full) ends in `WriteFailed` with the finished
  trials kept in the files.
* Beside the results file ``FILE``: ``FILE.config.yaml`` (the resolved config as run) and
  ``FILE.provenance.json`` (`outputs.sidecar_paths`).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from avp_cli.config.schema import Config
from avp_cli.io import provenance
from avp_cli.io.csvfiles import csv_line, keep_rows, sort_csv
from avp_cli.io.outputs import OutputLock, check_outputs, sidecar_paths, write_atomic
from avp_cli.io.provenance import file_sha256
from avp_cli.run.engines import TrialJob, TrialRows, WorkerLost, engine_kind, max_workers
from avp_cli.run.engines.local import one_blas_thread
from avp_cli.run.plan import (
    HASH_CHARS,
    RunPlan,
    effective_config,
    prepare,
    run_hash,
    run_inputs,
    run_outputs,
    with_resume_state,
)
from avp_cli.run.records import RESULT_SORT, STEP_SORT, result_columns, step_columns
from avp_cli.sensors import kinds as experiment_kinds

if TYPE_CHECKING:
    from tqdm import tqdm


@dataclass(frozen=True)
class RunSummary:
    out: Path
    steps_out: Path | None
    rows: int  # result rows now in the file
    step_rows: int
    trials: int
    trials_run: int  # run by this call
    trials_reused: int  # kept from an earlier, interrupted run
    wall_s: float
    complete: bool


class Interrupted(Exception):
    """Ctrl-C or SIGTERM stopped the run; the files hold the finished trials (resume to finish)."""

    def __init__(self, summary: RunSummary):
        super().__init__(f"interrupted after {summary.trials_run + summary.trials_reused} of {summary.trials}")
        self.summary = summary


class WorkerDied(Exception):
    """A worker process died (killed, out of memory); the files hold the finished trials."""

    def __init__(self, summary: RunSummary, cause: BaseException):
        super().__init__(str(cause))
        self.summary = summary


class WriteFailed(Exception):
    """Writing `path` failed (disk full, quota, I/O error); the files hold the finished trials."""

    def __init__(self, summary: RunSummary, path: Path, cause: OSError):
        super().__init__(f"cannot write {path}: {cause.strerror or cause}")
        self.summary, self.path, self.cause = summary, path, cause


# ------------------------------------------------------------------------------------------ execute


class _WriteError(Exception):
    def __init__(self, path: Path, cause: OSError):
        self.path, self.cause = path, cause


@contextlib.contextmanager
def _writing(path: Path) -> Iterator[None]:
    """OSError inside → `_WriteError` naming `path` (so only the run's own writes become `WriteFailed`)."""
    try:
        yield
    except OSError as exc:
        raise _WriteError(path, exc) from exc


def _open_append(path: Path):
    """`path` opened to append text; never through a symbolic link (OSError ELOOP)."""
    return open(path, "a", newline="", encoding="utf-8", opener=_no_follow)


def _no_follow(path: str, flags: int) -> int:
    return os.open(path, flags | os.O_NOFOLLOW, 0o666)


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """In the main thread, SIGTERM raises KeyboardInterrupt (so a kill stops the run like Ctrl-C)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


class Execution:
    """One execution of a plan under its lock: the files, the trials on an engine, the final sort, and the
    provenance record (rewritten at the start, on a stop and at the end)."""

    def __init__(self, plan: RunPlan, progress: bool):
        self.plan, self.progress = plan, progress
        self.t0, self.started = time.perf_counter(), provenance.now()
        self.config_yaml, self.provenance_path = sidecar_paths(plan.out)
        self.todo = [int(t) for t in np.flatnonzero(~plan.reuse)]
        self.reused = int(plan.reuse.sum())
        self.rows = self.step_rows = self.trials_run = 0
        self.bar: tqdm | None = None  # the progress bar while `trials` runs

    def summary(self, complete: bool) -> RunSummary:
        p = self.plan
        return RunSummary(
            p.out,
            p.steps_out,
            self.rows,
            self.step_rows,
            p.trials,
            self.trials_run,
            self.reused,
            time.perf_counter() - self.t0,
            complete,
        )

    def record(self, complete: bool, interrupted: bool) -> None:
        prov = _provenance(
            self.plan, self.started, time.perf_counter() - self.t0, self.trials_run, self.rows, complete, interrupted
        )
        with _writing(self.provenance_path):
            write_atomic(self.provenance_path, json.dumps(prov, indent=2) + "\n")

    def run(self) -> RunSummary:
        try:
            self.start()
            stopped = self.trials()
            if stopped is not None:
                self.record(False, True)
                if isinstance(stopped, WorkerLost):
                    raise WorkerDied(self.summary(False), stopped)
                raise Interrupted(self.summary(False))
            if not self.sort():
                self.record(False, True)
                raise Interrupted(self.summary(False))
            self.record(True, False)
        except _WriteError as exc:
            with contextlib.suppress(_WriteError):
                self.record(False, True)
            raise WriteFailed(self.summary(False), exc.path, exc.cause) from exc.cause
        return self.summary(True)

    def start(self) -> None:
        """Kept rows (resume) or headers; the resolved config; the provenance (not complete yet)."""
        plan, cfg = self.plan, self.plan.config
        for path, columns in ((plan.out, result_columns(cfg)), (plan.steps_out, step_columns(cfg))):
            if path is None:
                continue
            with _writing(path):
                if self.reused:
                    kept = keep_rows(path, "trial", lambda v: 0 <= int(v) < plan.trials and plan.reuse[int(v)])
                    if path == plan.out:
                        self.rows = kept
                    else:
                        self.step_rows = kept
                else:
                    write_atomic(path, csv_line(columns))
        with _writing(self.config_yaml):
            write_atomic(self.config_yaml, cfg.resolved_yaml())
        self.record(False, False)

    def trials(self) -> BaseException | None:
        """Run the remaining trials, appending their rows; the interrupt or worker loss that stopped them."""
        from tqdm import tqdm

        plan = self.plan
        job = TrialJob(
            experiment_kinds.job_config(plan.config),
            str(plan.likelihoods),
            plan.config_hash,
            tuple(plan.combos),
            plan.steps_out is not None,
            plan.backend,
        )
        with _writing(plan.out):
            res_f = _open_append(plan.out)
        stp_f = None
        engine = None
        clean = False
        self.bar = tqdm(
            total=plan.trials,
            initial=self.reused,
            desc=f"run-trials {plan.config.name}",
            unit="trial",
            file=sys.stderr,
            disable=not self.progress,
            dynamic_ncols=True,
            mininterval=0.5,
        )
        try:
            if plan.steps_out is not None:
                with _writing(plan.steps_out):
                    stp_f = _open_append(plan.steps_out)
            with _sigterm_as_interrupt(), one_blas_thread():
                try:
                    engine = engine_kind(plan.engine).engine(
                        job,
                        address=plan.address,
                        workers=plan.workers,
                        todo=len(self.todo),
                        likelihood_sha256=plan.likelihood_sha256,
                    )
                    for rows in engine.run(self.todo):
                        self.write(rows, res_f, stp_f)
                    clean = True
                except KeyboardInterrupt as exc:
                    if engine is not None:
                        for rows in engine.finished():
                            self.write(rows, res_f, stp_f)
                    return exc
                except WorkerLost as exc:
                    return exc
                finally:
                    if engine is not None:
                        engine.close(cancel=not clean)
        finally:
            self.bar.close()
            for f in (res_f, stp_f):
                if f is not None:
                    with contextlib.suppress(OSError):
                        f.close()
        return None

    def write(self, rows: TrialRows, res_f, stp_f) -> None:
        """Append one trial: steps first, so a trial with results has all its steps."""
        if stp_f is not None and rows.steps:
            assert self.plan.steps_out is not None  # stp_f is its file
            with _writing(self.plan.steps_out):
                stp_f.write(rows.steps)
                stp_f.flush()
            self.step_rows += rows.steps.count("\n")
        with _writing(self.plan.out):
            res_f.write(rows.results)
            res_f.flush()
        self.rows += rows.results.count("\n")
        self.trials_run += 1
        assert self.bar is not None  # `write` runs inside `trials`
        self.bar.update(1)

    def sort(self) -> bool:
        """Sort both files atomically; False if interrupted (the unsorted files stay valid; resume sorts)."""
        try:
            with _sigterm_as_interrupt():
                with _writing(self.plan.out):
                    self.rows = sort_csv(self.plan.out, RESULT_SORT)
                if self.plan.steps_out is not None:
                    with _writing(self.plan.steps_out):
                        self.step_rows = sort_csv(self.plan.steps_out, STEP_SORT)
        except KeyboardInterrupt:
            return False
        return True


def _provenance(
    plan: RunPlan, started: str, wall: float, trials_run: int, rows: int, complete: bool, interrupted: bool
) -> dict:
    cfg = plan.config
    return {
        **provenance.environment(),
        "config": cfg.name,
        "config_file": plan.config_path,
        "seed": cfg.seed,
        "config_hash": plan.run_hash,
        "config_hash_column": plan.config_hash,
        "likelihood_file": str(plan.likelihoods),
        "likelihood_sha256": plan.likelihood_sha256,
        "likelihood_config_hash": cfg.likelihood_hash(),
        "trials": plan.trials,
        "methods": [{"estimator": m.estimator, "strategy": m.strategy, "planner": m.criterion} for m in plan.methods],
        "thresholds_deg": list(plan.thresholds),
        "workers": plan.workers,
        "scheduler": plan.address,
        "backend": plan.backend,
        "results": str(plan.out),
        "steps": None if plan.steps_out is None else str(plan.steps_out),
        "resumed": plan.resume and bool(plan.reuse.any()),
        "trials_reused": int(plan.reuse.sum()),
        "trials_run": trials_run,
        "trials_finished": int(plan.reuse.sum()) + trials_run,
        "rows": rows,
        "started": started,
        "ended": provenance.now() if complete or interrupted else None,
        "wall_s": round(wall, 3),
        "complete": complete,
        "interrupted": interrupted,
        "previous_runs": plan.previous_provenance,
    }


def execute(plan: RunPlan, progress: bool = False) -> RunSummary:
    """Run a prepared plan under the lock of its files. Raises `UserError` if another run holds them or they
    changed since `prepare` in a way it would refuse; `Interrupted` on Ctrl-C/SIGTERM, `WorkerDied` if a
    worker is killed and `WriteFailed` if a write fails — each after the finished rows are safely in the
    files (resume to finish)."""
    with engine_kind(plan.engine).open(plan.address), OutputLock(plan.locked):
        check_outputs(run_outputs(plan), run_inputs(plan))  # again, under the lock: another run may have finished
        if plan.resume:
            plan = with_resume_state(plan)
        return Execution(plan, progress).run()


def run_trials(cfg: Config, likelihoods: Path, *, progress: bool = False, **options) -> RunSummary:
    """`prepare` + `execute`: validate, then run (see `prepare` for the options)."""
    return execute(prepare(cfg, likelihoods, **options), progress=progress)


__all__ = [
    "HASH_CHARS",
    "Interrupted",
    "RunPlan",
    "RunSummary",
    "WorkerDied",
    "WriteFailed",
    "effective_config",
    "execute",
    "file_sha256",
    "max_workers",
    "prepare",
    "run_hash",
    "run_trials",
    "sidecar_paths",
    "sort_csv",
]
