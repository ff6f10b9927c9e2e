"""Map a function over items in worker processes (spawned, one OpenCV and one BLAS thread each), tqdm on stderr.

Results come back in item order, and every item carries its own seed, so they do not depend on the number of
workers; ``workers=1`` runs in this process.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import Any

import cv2


def _start(initializer: Callable, initargs: tuple) -> None:
    from threadpoolctl import threadpool_limits

    cv2.setNumThreads(1)
    # one BLAS/OpenMP thread too: the workers already fill the cores, extra threads only spin on a busy machine
    _start.limits = threadpool_limits(limits=1)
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
) -> list[Any]:
    """[fn(item) for item in items] after `initializer(*initargs)` in each process."""
    from tqdm import tqdm

    bar = tqdm(total=len(items), desc=desc, file=sys.stderr, disable=not progress, unit="item")
    try:
        if workers <= 1 or len(items) <= 1:
            initializer(*initargs)
            out = []
            for item in items:
                out.append(fn(item))
                bar.update()
            return out
        with ProcessPoolExecutor(
            min(workers, len(items)),
            mp_context=get_context("spawn"),
            initializer=_start,
            initargs=(initializer, initargs),
        ) as pool:
            out = []
            for res in pool.map(fn, items, chunksize=chunksize):
                out.append(res)
                bar.update()
            return out
    finally:
        bar.close()
