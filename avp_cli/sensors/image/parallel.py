"""Map a function over items in this process or on a pool the caller hands in, tqdm on stderr.

The image build does not make processes itself (`sensors` lies below `run`): a command passes `map_tasks`, the
local engine's (`avp_cli.run.engines.map_tasks`), and without one the items run here. Its workers are spawned,
not forked (OpenCV's thread pool and allocator do not survive a fork once the parent has used them, as the
build's parent has, decoding the inputs), and run one OpenCV thread (the pool's workers already run one BLAS
thread). Results come back in item order and every item carries its own seed, so they do not depend on the
number of workers.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable, Sequence
from typing import Any, Protocol


class MapTasks(Protocol):
    """`avp_cli.run.engines.map_tasks`: fn(item) of every item in item order on `workers` processes, each
    running `initializer(*initargs)` first."""

    def __call__(
        self,
        fn: Callable[[Any], Any],
        items: Iterable[Any],
        *,
        workers: int,
        initializer: Callable,
        initargs: tuple = (),
        chunksize: int = 1,
        spawn: bool = False,
    ) -> Iterable[Any]: ...


def _start(initializer: Callable, initargs: tuple) -> None:
    import cv2

    cv2.setNumThreads(1)
    initializer(*initargs)


def parallel_map(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    *,
    workers: int,
    initializer: Callable,
    initargs: tuple = (),
    desc: str = "",
    progress: bool = False,
    chunksize: int = 1,
    map_tasks: MapTasks | None = None,
) -> list[Any]:
    """[fn(item) for item in items] after `initializer(*initargs)` in each process: on `map_tasks` with
    min(workers, len(items)) spawned workers, in this process without it, for one worker or one item."""
    from tqdm import tqdm

    if map_tasks is None or workers <= 1 or len(items) <= 1:
        initializer(*initargs)
        results: Iterable[Any] = map(fn, items)
    else:
        results = map_tasks(
            fn,
            items,
            workers=min(workers, len(items)),
            initializer=_start,
            initargs=(initializer, initargs),
            chunksize=chunksize,
            spawn=True,
        )
    with tqdm(total=len(items), desc=desc, file=sys.stderr, disable=not progress, unit="item") as bar:
        out = []
        for res in results:
            out.append(res)
            bar.update()
        return out
