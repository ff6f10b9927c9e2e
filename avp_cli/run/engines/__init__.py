"""Execution engines: "run these trial indices, yield finished rows" (`Engine`), here or on a pool."""

from avp_cli.run.engines.base import Engine, TrialJob, TrialRows, TrialRunner, WorkerLost
from avp_cli.run.engines.local import InProcessEngine, ProcessPoolEngine

IN_FLIGHT_PER_WORKER = 4  # trials submitted per worker process at any time


def local_engine(job: TrialJob, workers: int) -> Engine:
    """In this process for one worker, else a pool of `workers` processes."""
    if workers == 1:
        return InProcessEngine(job)
    return ProcessPoolEngine(job, workers, IN_FLIGHT_PER_WORKER * workers)


__all__ = ["Engine", "InProcessEngine", "ProcessPoolEngine", "TrialJob", "TrialRows", "TrialRunner",
           "WorkerLost", "local_engine"]
