"""The Dask engine: the trials of a run as tasks on a Dask distributed cluster (`--scheduler`).

    with session("local:2"):                 # or "tcp://10.0.0.5:8786"; one client for many runs
        engine = DaskEngine(job, "local:2", Path("data/likelihoods/octagon.npz"), sha256)
        for rows in engine.run(range(1000)): ...

* ``local:N`` starts a `distributed.LocalCluster` of N single-threaded worker processes bound to
  127.0.0.1 (no dashboard outside loopback); any other address is an existing scheduler.
* An address that answers but not as Dask (an HTTP server, a silent port) is refused in bounded time (`handshake`).
* Connecting checks every worker's avp version and source hash (and Python and the numeric libraries)
  against this process's (`provenance`), and refuses a cluster that differs: the rows must not depend on
  where they ran. Each task checks its worker again (workers may join later).
* A task is a pure function of (resolved config, likelihood file bytes, trial indices, methods) returning
  the chunk's `TrialRows`. The likelihood file's bytes travel once per cluster, as the result of a tiny
  task that holds them (so the scheduler can recompute them if the worker keeping them dies, which a
  scattered value could not survive); each worker process builds its trial setup once per job.
* The backend (`TrialJob.backend`, numba or numpy) travels with the job, and is part of the name under which a
  worker keeps its setup. For numba, every worker compiles its kernels or loads them from numba's disk cache
  (`warm_kernels`) before the first task, and the client says which and how long: a compile takes minutes
  once per machine (the cache lives beside avp_cli/kernels/, or in ``NUMBA_CACHE_DIR``), a load seconds.
* A killed worker's tasks are rerun by the scheduler on the others (or on the worker its nanny
  restarts); only a task that kills `distributed.scheduler.allowed-failures` workers ends the run
  (`WorkerLost`).

Nothing here imports dask until a session is opened, so the local path starts as fast as before.

Long on purpose (≈ 455 lines): one engine — its session, worker state, handshake checks and task
streaming share the client and its lock; the handshake and identity checks already live in their own modules.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import hashlib
import itertools
import logging
import os
import signal
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

from avp_cli.errors import UserError
from avp_cli.run.engines.base import (
    Engine,
    EngineKind,
    TrialJob,
    TrialRows,
    TrialRunner,
    WorkerLost,
    chunk_size,
)
from avp_cli.run.engines.handshake import check_address, handshake_problem, local_workers
from avp_cli.run.engines.identity import INSTALL_HINT, WorkerMismatch, identity, identity_problem

if TYPE_CHECKING:  # the types only: dask is imported when a session opens
    from distributed import Client, Future, LocalCluster

CONNECT_TIMEOUT_S = 10.0  # to reach a scheduler
ANSWER_TIMEOUT_S = 5.0  # for what listens at its address to answer as a Dask scheduler (its handshake)
WORKER_WAIT_S = 60.0  # for a scheduler's (or a LocalCluster's) first worker
WARM_UP_S = 900.0  # for the workers' numba kernels (a compile takes minutes on a loaded machine)
IN_FLIGHT_PER_THREAD = 4  # tasks submitted per worker thread at any time (memory stays bounded)
REFRESH_S = 5.0  # how often the number of worker threads is asked again (workers join and leave)
RUNNERS_KEPT = 4  # trial setups a worker thread keeps (a sweep runs several jobs in turn)


# ------------------------------------------------------------------------------------------------ sessions


@dataclass
class Session:
    """A client connected to a cluster (and the `LocalCluster` it started for ``local:N``)."""

    address: str  # as given
    client: Client
    cluster: LocalCluster | None = None  # for local:N
    likelihoods: dict[str, Future] = field(default_factory=dict)  # file sha256 -> future of its bytes
    warmed: set[str] = field(default_factory=set)  # worker addresses whose numba kernels are ready

    def likelihood_future(self, path: Path, sha256: str) -> Future:
        """The future holding the bytes of the likelihood file `path` (read and shipped once per session)."""
        if sha256 not in self.likelihoods:
            data = Path(path).read_bytes()
            got = hashlib.sha256(data).hexdigest()
            if got != sha256:
                raise UserError(
                    f"likelihood file {path} changed since the run was prepared (sha256 {got[:12]}, "
                    f"expected {sha256[:12]}); start the run again"
                )
            key = f"avp-likelihoods-{sha256[:16]}-{uuid.uuid4().hex[:8]}"
            self.likelihoods[sha256] = self.client.submit(_checked_bytes, data, sha256, pure=False, key=key)
        return self.likelihoods[sha256]

    def warm_up(self) -> str | None:
        """Have each worker not yet warmed compile or load the numba kernels (`warm_kernels`), all at once
        before the first task; returns what it took ("2 workers: loaded from numba's cache …"), None when
        every worker was warm. A worker that does not answer within `WARM_UP_S` warms with its first task."""
        workers = [w for w in self.client.scheduler_info()["workers"] if w not in self.warmed]
        if not workers:
            return None
        futures = {
            self.client.submit(
                warm_kernels,
                workers=[w],
                allow_other_workers=False,
                pure=False,
                key=f"avp-warm-{uuid.uuid4().hex[:12]}",
            ): w
            for w in workers
        }
        t0 = time.perf_counter()
        took = []
        for f, worker in futures.items():
            try:
                took.append(f.result(timeout=max(0.1, t0 + WARM_UP_S - time.perf_counter())))
            except Exception:  # a worker that left or is too slow: its first task warms it (best effort here)
                self.client.cancel([f])
                continue
            self.warmed.add(worker)
        wall = time.perf_counter() - t0
        if not took:
            return None
        compiled = sum(1 for _, n in took if n)
        slowest = max(seconds for seconds, _ in took)
        how = (
            f"compiled on {compiled} (the slowest in {slowest:.0f} s; numba's disk cache keeps them for the next run)"
            if compiled
            else f"loaded from numba's cache (the slowest in {slowest:.1f} s)"
        )
        return f"numba kernels on {len(took)} worker{'s' * (len(took) > 1)}: {how}; {wall:.1f} s wall"

    def threads(self) -> int:
        """Worker threads the scheduler has now (at least 1)."""
        return max(1, sum(self.client.nthreads().values()))

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.client.close()
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close()


_OPEN: dict[str, Session] = {}


@contextlib.contextmanager
def session(address: str) -> Iterator[Session]:
    """The session of `address` for the block: the one already open (a sweep's runs share one), or a new
    one closed at the end (a LocalCluster shut down). `UserError` when dask is missing, the scheduler
    cannot be reached or has no workers, or a worker would make other rows."""
    if address in _OPEN:
        yield _OPEN[address]
        return
    s = connect(address)
    _OPEN[address] = s
    try:
        yield s
    finally:
        _OPEN.pop(address, None)
        s.close()


def open_session(address: str) -> Session:
    """The open session of `address` (inside `session`)."""
    try:
        return _OPEN[address]
    except KeyError:
        raise RuntimeError(f"no Dask session is open for {address}; use `with session(address):`") from None


def connect(address: str) -> Session:
    """A new session (see `session`)."""
    check_address(address)
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise UserError(f"--scheduler {address} needs Dask distributed: pip install 'avp-cli[cluster]'") from None
    n = local_workers(address)
    if n is not None:
        try:
            cluster = LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                scheduler_port=0,
                dashboard_address="127.0.0.1:0",
                silence_logs=logging.ERROR,
            )
        except Exception as exc:  # a worker process that cannot start (memory, limits)
            raise UserError(f"--scheduler {address}: cannot start the local cluster ({exc})") from None
        s = Session(address, Client(cluster, set_as_default=False), cluster)
        s.client.register_plugin(_ignore_interrupts())  # Ctrl-C reaches them too: the client stops the run
    else:
        try:
            problem = handshake_problem(address, CONNECT_TIMEOUT_S, ANSWER_TIMEOUT_S)
            client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False) if problem is None else None
        except (OSError, TimeoutError, ValueError) as exc:  # ValueError: a protocol Dask does not know
            raise UserError(
                f"--scheduler {address}: cannot reach the Dask scheduler ({exc}); start it with "
                f"`dask scheduler` and give its address (tcp://HOST:8786)"
            ) from None
        if client is None:
            raise UserError(
                f"--scheduler {address}: what listens there is not a Dask scheduler ({problem}); give "
                f"the address of one started with `dask scheduler` (tcp://HOST:8786)"
            )
        s = Session(address, client)
    try:
        _wait_for_workers(s)
        check_workers(s)
    except BaseException:
        s.close()
        raise
    return s


def _ignore_interrupts():
    """A worker plugin: SIGINT ignored in the worker processes of a local:N cluster (as in the local pool)."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class IgnoreInterrupts(WorkerPlugin):
        name = "avp-ignore-interrupts"

        def setup(self, worker):
            signal.signal(signal.SIGINT, signal.SIG_IGN)

    return IgnoreInterrupts()


def _wait_for_workers(s: Session) -> None:
    try:
        s.client.wait_for_workers(local_workers(s.address) or 1, timeout=WORKER_WAIT_S)
    except (OSError, TimeoutError):
        raise UserError(
            f"--scheduler {s.address}: the scheduler has no workers after {WORKER_WAIT_S:g} s; start "
            f"them with `dask worker {s.address} --nthreads 1 --nworkers N`"
        ) from None


def check_workers(s: Session) -> None:
    """Refuse (`UserError`) when a worker cannot import avp or would make other rows than this process."""
    mine = identity()
    answers = s.client.run(identity, on_error="return")
    problems = []
    for worker, got in sorted(answers.items()):
        if isinstance(got, BaseException):
            problems.append(f"worker {worker} cannot run avp ({type(got).__name__}: {got}); {INSTALL_HINT}")
        elif (problem := identity_problem(got, mine)) is not None:
            problems.append(f"worker {worker} {problem}; {INSTALL_HINT}")
    if problems:
        more = f" (and {len(problems) - 3} more workers)" if len(problems) > 3 else ""
        raise UserError(f"--scheduler {s.address}: refused: " + "; ".join(problems[:3]) + more)


# ------------------------------------------------------------------------------------------------ the tasks


def _checked_bytes(data: bytes, sha256: str) -> bytes:
    if hashlib.sha256(data).hexdigest() != sha256:
        raise ValueError("the likelihood file's bytes were damaged in transit")
    return data


_LOCAL = threading.local()
_WARM = threading.Lock()


@cache
def _warm_kernels() -> tuple[float, int]:
    """Compile the numba kernels in this process, or load them from numba's disk cache, once: (seconds, kernels
    compiled). Minutes for a compile, a second or two for a load (docs/cluster.md)."""
    from avp_cli import kernels

    t0 = time.perf_counter()
    hits = kernels.warm_up()
    return time.perf_counter() - t0, sum(1 for n in hits.values() if not n)


def warm_kernels() -> tuple[float, int]:
    """`_warm_kernels` for any thread of a worker (one compiles, the others wait for it)."""
    with _WARM:
        return _warm_kernels()


def worker_runner(key: str, job: TrialJob, likelihoods: bytes) -> TrialRunner:
    """This worker thread's runner of the job `key` (built once; the last `RUNNERS_KEPT` kept), its numba
    kernels warm for the numba backend."""
    runners = getattr(_LOCAL, "runners", None)
    if runners is None:
        from avp_cli.run.engines.local import one_blas_thread

        runners = _LOCAL.runners = collections.OrderedDict()
        _LOCAL.limits = one_blas_thread()  # held for the thread's lifetime
        _LOCAL.limits.__enter__()
    if key in runners:
        runners.move_to_end(key)
        return runners[key]
    if job.backend == "numba":
        warm_kernels()  # a worker that joined after `Session.warm_up`
    fd, tmp = tempfile.mkstemp(prefix="avp-likelihoods-", suffix=".npz")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(likelihoods)
        runners[key] = TrialRunner(dataclasses.replace(job, likelihoods=tmp))  # built as the local pool's are
    finally:
        os.unlink(tmp)
    while len(runners) > RUNNERS_KEPT:
        runners.popitem(last=False)
    return runners[key]


def release_thread_limits() -> None:
    """Give back the BLAS limit this worker thread holds for its lifetime (taken by its first `worker_runner`),
    as a thread that ends does."""
    limits = getattr(_LOCAL, "limits", None)
    if limits is not None:
        limits.__exit__(None, None, None)


def run_chunk(key: str, job: TrialJob, likelihoods: bytes, client: dict, trials: Sequence[int]) -> list[TrialRows]:
    """The task: the rows of `trials` of `job`, on a worker that makes the same rows as `client`
    (`identity`), else `WorkerMismatch`."""
    problem = identity_problem(identity(), client)
    if problem is not None:
        raise WorkerMismatch(f"a worker that joined the cluster {problem}; {INSTALL_HINT}")
    runner = worker_runner(key, job, likelihoods)
    return [runner(int(t)) for t in trials]


def job_key(job: TrialJob, likelihood_sha256: str) -> str:
    """A name of the job (config, likelihoods, combos, steps, backend) under which workers keep its setup."""
    import json

    text = json.dumps([job.config, job.config_hash, job.combos, job.record_steps, job.backend], sort_keys=True)
    return hashlib.sha256((text + likelihood_sha256).encode()).hexdigest()[:32]


# ------------------------------------------------------------------------------------------------ the engine


class DaskEngine(Engine):
    """The trials of `job` as chunks of trial indices on the cluster of the open session of `address`.

    Rows come back per chunk as the chunks finish (any order); at most `IN_FLIGHT_PER_THREAD` chunks per
    worker thread are submitted at a time."""

    def __init__(self, job: TrialJob, address: str, likelihoods: Path, likelihood_sha256: str):
        self.session = open_session(address)
        self.job = job
        self.key = job_key(job, likelihood_sha256)
        self.data = self.session.likelihood_future(likelihoods, likelihood_sha256)
        if job.backend == "numba":
            warmed = self.session.warm_up()
            if warmed is not None:
                print(f"note: {warmed}", file=sys.stderr)
        self.pending: set[Future] = set()
        self.ready: collections.deque[TrialRows] = collections.deque()  # finished, not yielded yet

    def _submit(self, chunk: Sequence[int]) -> Future:
        key = f"avp-trials-{chunk[0]}-{chunk[-1]}-{uuid.uuid4().hex[:8]}"
        f = self.session.client.submit(
            run_chunk, self.key, self.job, self.data, identity(), list(chunk), pure=False, key=key
        )
        self.pending.add(f)
        return f

    def run(self, trials: Sequence[int]) -> Iterator[TrialRows]:
        from distributed import KilledWorker, as_completed

        trials = list(trials)
        if not trials:
            return
        threads = self.session.threads()
        size = chunk_size(len(trials), threads)
        chunks = (trials[i : i + size] for i in range(0, len(trials), size))
        first = [self._submit(c) for c in itertools.islice(chunks, IN_FLIGHT_PER_THREAD * threads)]
        done = as_completed(first, loop=self.session.client.loop)
        asked = time.monotonic()
        try:
            for f in done:
                rows = f.result()
                self.pending.discard(f)
                self.ready.extend(rows)
                if time.monotonic() - asked > REFRESH_S:
                    threads, asked = self.session.threads(), time.monotonic()
                for c in itertools.islice(chunks, max(0, IN_FLIGHT_PER_THREAD * threads - len(self.pending))):
                    done.add(self._submit(c))
                while self.ready:
                    yield self.ready.popleft()
        except KilledWorker as exc:
            raise WorkerLost(f"a task killed the workers that ran it ({exc})") from exc
        except WorkerMismatch as exc:
            raise UserError(f"--scheduler {self.session.address}: refused: {exc}") from None

    def finished(self) -> list[TrialRows]:
        out = list(self.ready)
        self.ready.clear()
        for f in list(self.pending):
            if f.status == "finished":
                with contextlib.suppress(Exception):
                    out.extend(f.result(timeout=CONNECT_TIMEOUT_S))
                    self.pending.discard(f)
        return out

    def close(self, cancel: bool = False) -> None:
        if self.pending:
            with contextlib.suppress(Exception):
                self.session.client.cancel(list(self.pending))
        self.pending.clear()


class DaskEngines(EngineKind):
    """``--scheduler ADDRESS``: a Dask cluster (`session`), its workers those of local:N or the scheduler's."""

    name = "dask"

    def check(self, address: str | None, workers: int | None) -> int:
        """N of local:N (bounded like --workers), else 0 (those the scheduler has); the address's form only."""
        from avp_cli.run.engines.local import WORKERS_PER_CORE, max_workers

        if workers is not None:
            raise UserError(
                "--workers sizes the local process pool and --scheduler runs on a Dask cluster; give "
                "one of them (local:N starts N worker processes here)"
            )
        if address is None:
            raise UserError("--scheduler: give a Dask scheduler address such as tcp://10.0.0.5:8786, or local:N")
        check_address(address)
        n = local_workers(address)
        if n is not None and n > max_workers():
            raise UserError(
                f"--scheduler {address}: at most local:{max_workers()} ({WORKERS_PER_CORE} worker "
                f"processes per core; this machine has {os.cpu_count() or 1})"
            )
        return 0 if n is None else n

    def open(self, address: str | None) -> contextlib.AbstractContextManager[Session]:
        assert address is not None, "checked by `check`"
        return session(address)

    def engine(self, job: TrialJob, *, address: str | None, workers: int, todo: int, likelihood_sha256: str) -> Engine:
        assert address is not None, "checked by `check`"
        return DaskEngine(job, address, Path(job.likelihoods), likelihood_sha256)


DASK = DaskEngines()
