"""The local engine (`LOCAL`, ``--workers N``): trials in this process, or on a pool of worker processes.

The project's one process pool is `process_pool` (the trial engine's, and through `map_tasks` that of
`avp bench --compare` and of the image experiment's build, which the commands hand it): its workers ignore
Ctrl-C (the parent stops the pool), run single-threaded BLAS (no oversubscription, the same floating-point
paths whatever the worker count) and exit when their parent dies (Linux: ``prctl(PR_SET_PDEATHSIG)``;
elsewhere a thread watching the parent PID), so a ``kill -9`` of a run leaves no orphans. Workers are forked
on Linux, or spawned (``spawn=True``: a fresh interpreter) for work with a library that does not survive a
fork, as OpenCV (its thread pool and allocator state, once the parent has used them). The trial engine keeps
at most `window` tasks in flight (submitted as earlier ones finish), so memory does not grow with the
number of trials; a task is a chunk of consecutive trials (`chunk_size`, as the Dask engine's), so that two
workers keep two cores busy on short trials. An interrupted run redoes on --resume the trials of its
unfinished chunks.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from avp_cli.errors import UserError
from avp_cli.run.engines.base import Engine, EngineKind, TrialJob, TrialRows, TrialRunner, WorkerLost, chunk_size

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
PARENT_POLL_S = 0.5  # the watchdog's period where prctl is not available
WORKERS_PER_CORE = 4  # the most worker processes per core (each holds a trial setup)
IN_FLIGHT_PER_WORKER = 4  # tasks (chunks of trials) submitted per worker process at any time


def max_workers() -> int:
    """The most worker processes a run may ask for on this machine."""
    return WORKERS_PER_CORE * (os.cpu_count() or 1)


def one_blas_thread():
    """A context in which BLAS runs one thread (threadpoolctl; a no-op context without it)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - a scikit-learn dependency
        return contextlib.nullcontext()
    return threadpool_limits(1)


class InProcessEngine(Engine):
    """Trials one after the other in the calling process."""

    def __init__(self, job: TrialJob, runner: TrialRunner | None = None):
        self.runner = runner if runner is not None else TrialRunner(job)

    def run(self, trials: Sequence[int]) -> Iterator[TrialRows]:
        for t in trials:
            yield self.runner(t)


# ------------------------------------------------------------------------------------------------ workers

_RUNNER: TrialRunner | None = None
_LIMITS = None  # the worker's BLAS thread limit, held for its lifetime


def exit_with_parent(parent: int) -> None:
    """Make this process die when process `parent` does (SIGKILL from the kernel on Linux, else a daemon
    thread polling `os.getppid`)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0:
                if os.getppid() != parent:  # the parent died before prctl took effect
                    os._exit(1)
                return
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="avp-parent-watch").start()


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


def _init_worker(parent: int, initializer: Callable, initargs: tuple) -> None:
    exit_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the pool
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler (inherited by fork)
    global _LIMITS
    _LIMITS = one_blas_thread()
    _LIMITS.__enter__()
    initializer(*initargs)


def process_pool(workers: int, initializer: Callable, initargs: tuple = (), spawn: bool = False) -> ProcessPoolExecutor:
    """`workers` worker processes (forked on Linux; spawned with `spawn`) as described above, each running
    `initializer(*initargs)` once before its first task (spawned: both picklable)."""
    import multiprocessing

    method = "spawn" if spawn else ("fork" if sys.platform.startswith("linux") else None)
    return ProcessPoolExecutor(
        workers,
        mp_context=multiprocessing.get_context(method),
        initializer=_init_worker,
        initargs=(os.getpid(), initializer, initargs),
    )


def stop_pool(executor: ProcessPoolExecutor) -> None:
    """Drop the pool's queued tasks and end its workers now (Ctrl-C, a failed task, a caller that stops)."""
    processes = list((getattr(executor, "_processes", None) or {}).values())
    executor.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        with contextlib.suppress(Exception):
            p.terminate()
    for p in processes:
        with contextlib.suppress(Exception):
            p.join(timeout=5)


def map_tasks(
    fn: Callable,
    items: Iterable,
    *,
    workers: int,
    initializer: Callable,
    initargs: tuple = (),
    chunksize: int = 1,
    spawn: bool = False,
) -> Iterator:
    """fn(item) of every item, in item order, on `process_pool(workers, initializer, initargs, spawn)` (`fn`
    and the items picklable). An error, Ctrl-C or a caller that stops iterating drops the queued items and ends
    the workers; the pool is shut down when the last result is taken."""
    pool = process_pool(workers, initializer, initargs, spawn)
    try:
        yield from pool.map(fn, items, chunksize=chunksize)
    except BaseException:
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def _set_runner(job: TrialJob) -> None:
    global _RUNNER
    _RUNNER = TrialRunner(job)


def _work(trials: list[int]) -> list[TrialRows]:
    assert _RUNNER is not None, "worker not initialized"
    return [_RUNNER(t) for t in trials]


class ProcessPoolEngine(Engine):
    """`workers` processes of `process_pool`, at most `window` chunks of trials in flight (`chunk` trials
    each; default `chunk_size` of the trials and workers)."""

    def __init__(self, job: TrialJob, workers: int, window: int, chunk: int | None = None):
        self.executor = process_pool(workers, _set_runner, (job,))
        self.workers, self.window, self.chunk = workers, window, chunk
        self.pending: set[Future] = set()  # submitted, not yet finished
        self.ready: list[TrialRows] = []  # finished, not yet yielded

    def run(self, trials: Sequence[int]) -> Iterator[TrialRows]:
        size = chunk_size(len(trials), self.workers) if self.chunk is None else self.chunk
        chunks = (list(trials[i : i + size]) for i in range(0, len(trials), size))
        try:
            for c in chunks:
                self.pending.add(self.executor.submit(_work, c))
                if len(self.pending) >= self.window:
                    break
            while self.pending:
                done, self.pending = wait(self.pending, return_when=FIRST_COMPLETED)
                self.ready = sorted((r for f in done for r in f.result()), key=lambda r: r.trial)
                for _ in done:
                    nxt = next(chunks, None)
                    if nxt is not None:
                        self.pending.add(self.executor.submit(_work, nxt))
                while self.ready:
                    yield self.ready.pop(0)
        except BrokenProcessPool as exc:
            raise WorkerLost(str(exc)) from exc

    def finished(self) -> list[TrialRows]:
        done = [f for f in self.pending if f.done() and not f.cancelled() and f.exception() is None]
        return [*self.ready, *(r for f in done for r in f.result())]

    def close(self, cancel: bool = False) -> None:
        if cancel:
            stop_pool(self.executor)
        else:
            self.executor.shutdown(wait=True)


def local_engine(job: TrialJob, workers: int) -> Engine:
    """In this process for one worker, else a pool of `workers` processes."""
    if workers == 1:
        return InProcessEngine(job)
    return ProcessPoolEngine(job, workers, IN_FLIGHT_PER_WORKER * workers)


class LocalEngines(EngineKind):
    """``--workers N``: N processes of this machine (1: this process); no connection to hold."""

    name = "local"

    def check(self, address: str | None, workers: int | None) -> int:
        workers = (os.cpu_count() or 1) if workers is None else workers
        if workers < 1:
            raise UserError(f"--workers must be at least 1 (got {workers})")
        if workers > max_workers():
            raise UserError(
                f"--workers must be at most {max_workers()} ({WORKERS_PER_CORE} per core; this "
                f"machine has {os.cpu_count() or 1}; got {workers})"
            )
        return workers

    def engine(self, job: TrialJob, *, address: str | None, workers: int, todo: int, likelihood_sha256: str) -> Engine:
        """The numba kernels the job calls compiled (or loaded from numba's disk cache) here first, before the
        workers fork."""
        from avp_cli.planning.methods import warm_kernels

        warm_kernels(job.kernel_groups())
        return local_engine(job, min(workers, max(todo, 1)))


LOCAL = LocalEngines()
