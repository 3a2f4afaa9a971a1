"""Run many independent simulations on every core: the one parallel map of ``compare`` and
``tune``, on the executors of :mod:`pamarm.study.sweep` (forked worker processes that exit with
this one, or threads around the GIL-free kernel).

Every run is computed by the same deterministic code from its own inputs, so the results, in the
order of the inputs, do not depend on the number of workers or on the executor.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Iterable, Sequence, TypeVar

T = TypeVar("T")
R = TypeVar("R")

#: Tasks per worker: small enough for steady progress and load balance, large enough that the
#: cost of sending a task (a few hundred microseconds) stays below 1 % of its runs.
TASKS_PER_WORKER = 8


def _run_chunk(fn: Callable[[Any], Any], items: Sequence) -> list:
    return [fn(item) for item in items]


def map_runs(fn: Callable[[T], R], items: Iterable[T], *, workers: int | None = None, executor: str = "processes",
             progress: Callable[[int, int], Any] | None = None) -> list[R]:
    """``[fn(item) for item in items]`` on ``workers`` local workers (default: all usable cores).

    ``fn`` must be a module-level function (it is sent to worker processes). The first item runs
    in this process before the workers start, so that forked workers inherit the compiled kernel
    and the muscle table instead of building them each. ``progress(done, total)`` is called as
    results come in.
    """
    from pamarm.study.sweep import as_finished, executor_pool, local_workers, submit_all

    items = list(items)
    total = len(items)
    workers = local_workers(workers)
    results: list = [None] * total
    if total == 0:
        return results
    results[0] = fn(items[0])
    done = 1
    if progress is not None:
        progress(done, total)
    if workers <= 1 or total <= 2:
        for i in range(1, total):
            results[i] = fn(items[i])
            done += 1
            if progress is not None:
                progress(done, total)
        return results
    size = max(1, math.ceil((total - 1) / (workers * TASKS_PER_WORKER)))
    starts = range(1, total, size)
    # a worker's death: SweepError; a Ctrl-C: raised between two calls into the pool
    with executor_pool(workers, executor) as pool:
        futures = dict(zip(submit_all(pool, _run_chunk, ((fn, items[s:s + size]) for s in starts)), starts))
        for f in as_finished(futures):
            s = futures[f]
            chunk = f.result()
            results[s:s + len(chunk)] = chunk
            done += len(chunk)
            if progress is not None:
                progress(done, total)
    return results
