"""Execution engines: "run these trial indices, yield finished rows" (`Engine`), here or on a cluster.

`ENGINES` names every kind of engine (`EngineKind`: its check, its connection, its engines); a run's plan
carries the name, chosen once from the command line by `engine_name`. A new engine is one module with its
`EngineKind` and one line here. Nothing here imports dask. Imports `io`, `kernels`, `planning`, `sensors` and
the rest of `run` (its records and trials) only.
"""

from avp_cli.errors import UserError
from avp_cli.run.engines.base import Engine, EngineKind, TrialJob, TrialRows, TrialRunner, WorkerLost
from avp_cli.run.engines.dask import DASK
from avp_cli.run.engines.local import (
    IN_FLIGHT_PER_WORKER,
    LOCAL,
    InProcessEngine,
    ProcessPoolEngine,
    local_engine,
    map_tasks,
    max_workers,
    process_pool,
    stop_pool,
)

#: every engine by name
ENGINES: dict[str, EngineKind] = {
    "local": LOCAL,
    "dask": DASK,
}


def engine_name(scheduler: str | None) -> str:
    """The engine of the command-line options: ``--scheduler`` absent → local, else dask."""
    return "local" if scheduler is None else "dask"


def engine_kind(name: str) -> EngineKind:
    """The engine named `name`; `UserError` naming the known ones."""
    try:
        return ENGINES[name]
    except KeyError:
        raise UserError(f"unknown engine {name!r} (known: {', '.join(ENGINES)})") from None


__all__ = [
    "ENGINES",
    "IN_FLIGHT_PER_WORKER",
    "Engine",
    "EngineKind",
    "InProcessEngine",
    "ProcessPoolEngine",
    "TrialJob",
    "TrialRows",
    "TrialRunner",
    "WorkerLost",
    "engine_kind",
    "engine_name",
    "local_engine",
    "max_workers",
    "map_tasks",
    "process_pool",
    "stop_pool",
]
