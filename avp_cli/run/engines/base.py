"""The engine interface: run these trial indices of one job, yield each trial's finished rows (`Engine`), and
the kind of engine a run is given by name (`EngineKind`: its check, its connection, its engines).

A job (`TrialJob`) is everything a trial needs, small and picklable: it is sent once to each worker, which
builds its `TrialRunner` (the `TrialSetup` of the config and likelihood file) once. An engine decides only
where and in which order trials run; every row is a pure function of (job, trial index), so the rows do not
depend on the engine or its number of workers.
"""

from __future__ import annotations

import contextlib
import csv
import io
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass

from avp_cli.planning.methods import Method, kernel_groups
from avp_cli.run.records import csv_values, result_columns, result_row, step_columns, step_rows
from avp_cli.run.trials import TrialSetup, run_trial_thresholds
from avp_cli.sensors import kinds as experiment_kinds

MAX_CHUNK = 32  # trials per task at most (an octagon Table I trial, 4 methods, is ~5 ms with numba: tasks ≤ 0.2 s)
CHUNKS_PER_THREAD = 8  # aim for this many tasks per worker, for balance and steady streaming


def chunk_size(trials: int, threads: int) -> int:
    """Trials per task: about `CHUNKS_PER_THREAD` tasks per worker (process or thread), 1 to `MAX_CHUNK` trials
    each, so that a task's hand-over costs little beside its trials."""
    return max(1, min(MAX_CHUNK, trials // (CHUNKS_PER_THREAD * max(threads, 1))))


@dataclass(frozen=True)
class TrialJob:
    """The trials of one run: the same for every trial index."""

    config: dict  # the resolved config as data (`avp_cli.sensors.kinds.job_config`)
    likelihoods: str  # path of the likelihood file
    config_hash: str  # the value of every row's config_hash column
    combos: tuple[tuple[str, str, str, float], ...]  # (estimator, strategy, planner, threshold) of each row
    record_steps: bool  # also produce the steps rows
    backend: str = "numba"  # of the GMM estimator and its criterion (`avp_cli.filtering.backend`); same rows

    def kernel_groups(self) -> tuple[str, ...]:
        """The numba kernel groups its trials call (`planning.methods.kernel_groups`; none on numpy)."""
        if self.backend != "numba":
            return ()
        methods = [Method(e, s, p) for e, s, p, _ in self.combos]
        negative = bool((self.config.get("filter") or {}).get("negative_information", False))
        return kernel_groups(methods, negative)


@dataclass(frozen=True)
class TrialRows:
    """The finished rows of one trial: CSV lines (with newlines) in the column order of `avp_cli.run.records`."""

    trial: int
    results: str  # one line per combo
    steps: str  # one line per view of each combo ("" without record_steps)


class TrialRunner:
    """Runs every method × threshold of one trial of a job (all thresholds of a method in one pass)."""

    def __init__(self, job: TrialJob, setup: TrialSetup | None = None):
        cfg = experiment_kinds.from_job(job.config)
        self.setup = setup if setup is not None else experiment_kinds.trial_setup(cfg, job.likelihoods, job.backend)
        self.job = job
        self.columns = result_columns(cfg)
        self.step_columns = step_columns(cfg)
        self.runs: dict[Method, list[float]] = {}
        for e, s, p, t in job.combos:
            self.runs.setdefault(Method(e, s, p), []).append(t)

    def __call__(self, trial: int) -> TrialRows:
        cfg, chash = self.setup.config, self.job.config_hash
        res, stp = io.StringIO(), io.StringIO()
        rw, sw = csv.writer(res, lineterminator="\n"), csv.writer(stp, lineterminator="\n")
        for method, thresholds in self.runs.items():
            for outcome in run_trial_thresholds(self.setup, trial, method, thresholds, self.job.record_steps):
                rw.writerow(csv_values(result_row(cfg, outcome, chash), self.columns))
                for s in step_rows(cfg, outcome, chash):
                    sw.writerow(csv_values(s, self.step_columns))
        return TrialRows(trial, res.getvalue(), stp.getvalue())


class WorkerLost(Exception):
    """A worker died (killed, out of memory) before finishing its trials."""


class Engine(ABC):
    """Runs the trials of one `TrialJob`.

    Use: ``for rows in engine.run(trials): …`` then ``engine.close()``; after an interrupt (KeyboardInterrupt
    raised while iterating) `finished` returns the rows done but not yet yielded, and ``close(cancel=True)``
    stops the rest."""

    @abstractmethod
    def run(self, trials: Sequence[int]) -> Iterator[TrialRows]:
        """Run `trials` (indices), yielding each one's rows as it finishes, in any order. Raises `WorkerLost`
        if a worker dies; the rows yielded until then are final."""

    def finished(self) -> list[TrialRows]:
        """Rows of trials that finished but were not yielded (read after an interrupt)."""
        return []

    def close(self, cancel: bool = False) -> None:  # noqa: B027 - engines without workers need nothing
        """Release the workers; `cancel` stops the trials still running instead of waiting for them."""


class EngineKind(ABC):
    """A kind of engine (an entry of `avp_cli.run.engines.ENGINES`): where a run's trials go.

    ``check`` validates a run's options before anything is written or connected; ``open`` holds the
    connection (a client, a pool) for a run or a sweep's runs; ``engine`` runs one job's trials inside it.
    The rows do not depend on the kind."""

    name: str

    @abstractmethod
    def check(self, address: str | None, workers: int | None) -> int:
        """The worker processes of a run given `address` (``--scheduler``) and `workers` (``--workers``, None:
        not given): `UserError` naming the option when they are not allowed. Connects nowhere, writes nothing."""

    def open(self, address: str | None) -> AbstractContextManager[object]:
        """A context holding the connection of `address` for its block (every wait bounded), connected and
        checked before it is entered; `UserError` when it cannot be. Inside an open block of the same address it
        reuses that connection (a sweep holds one for all its runs). None by default (nothing to hold)."""
        return contextlib.nullcontext()

    @abstractmethod
    def engine(self, job: TrialJob, *, address: str | None, workers: int, todo: int, likelihood_sha256: str) -> Engine:
        """The engine of `job` (inside `open(address)`): `workers` as `check` returned them, `todo` trials to
        run, `likelihood_sha256` of the file `job.likelihoods`."""
