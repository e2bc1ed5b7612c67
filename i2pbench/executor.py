"""One `map_tasks(task, items)` over two back ends: `local` (sequential, in this process) and `process`
(a pool of spawned worker processes; `task` and items must be picklable, i.e. module-level).

Results are yielded as tasks finish (completion order for `process`), so callers can show progress.
An exception raised by a task propagates to the caller.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")

EXECUTORS = ("local", "process")


def map_tasks(task: Callable[[T], R], items: Iterable[T], executor: str = "local", workers: int = 1) -> Iterator[R]:
    """`task(item)` for every item, on the chosen back end, yielded as each finishes."""
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    items = list(items)
    if executor == "local" or not items:
        for item in items:
            yield task(item)
        return
    # spawn, not fork: forking a process that already runs torch/OpenMP threads can deadlock
    with ProcessPoolExecutor(max_workers=min(workers, len(items)), mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(task, item) for item in items]
        try:
            for future in as_completed(futures):
                yield future.result()
        finally:
            for future in futures:
                future.cancel()
