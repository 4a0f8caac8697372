"""One process pool for every batch job: studies, sweeps, benchmarks over many sessions.

Batch jobs run many independent simulated sessions. Starting a fresh
interpreter per session would pay the imports and the city load (trimesh,
the occupancy grid, the route planner: about a second) every time; here each
worker starts once and then runs many items:

- :func:`map_pool` runs ``fn`` over ``items`` on ``workers`` local processes
  (default: every core), results in input order. ``initializer(*initargs)``
  prepares what every item needs (load the room, city and planner into a
  per-process cache, e.g. :func:`controller.study.runner.world_for`). With the
  ``fork`` start method (Linux) it runs once, in this process, before the
  workers fork, so they inherit the loaded world without loading it again;
  elsewhere it runs once per worker as it starts.
- ``scheduler="tcp://host:8786"`` runs the same map on a Dask cluster: the
  initializer runs once on every worker (``Client.run``) before the items
  are submitted, so each worker loads the world once too.
- ``workers=1`` (or a single item) runs in this process: no pool, easiest to
  debug and profile.

Submit the longest items first when their lengths differ (the pool then ends
evenly); ``fn`` and the items must be picklable (module-level functions,
frozen dataclasses).

Used by ``ahg study`` (:mod:`controller.study.runner`), ``ahg report``
(reading recordings) and available to ``ahg sweep`` / ``ahg bench openrdw``.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

__all__ = ["default_workers", "map_local", "map_pool", "progress_bar"]

T = TypeVar("T")
R = TypeVar("R")


def default_workers() -> int:
    """The cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def progress_bar(total: int, desc: str | None) -> Any:
    """A tqdm bar of ``total`` items on stderr labelled ``desc`` (``None``: no bar)."""
    if desc is None:
        return None
    from tqdm import tqdm

    return tqdm(
        total=total, desc=desc, unit="session", file=sys.stderr, leave=True, dynamic_ncols=True
    )


def map_pool(
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    workers: int | None = None,
    initializer: Callable[..., Any] | None = None,
    initargs: tuple[Any, ...] = (),
    progress: str | None = None,
    scheduler: str | None = None,
    on_started: Callable[[], Any] | None = None,
) -> list[R]:
    """``[fn(x) for x in items]`` on a pool started once; results in input order.

    ``workers``: local processes (default :func:`default_workers`; 1 runs here).
    ``initializer(*initargs)``: once per worker (once in total with ``fork``).
    ``progress``: label of a progress bar on stderr (``None``: no bar).
    ``scheduler``: a Dask scheduler address instead of local processes.
    ``on_started()``: called in this process once the items are submitted to
    the pool's workers (local: after every worker has forked, so a thread it
    starts is not copied into them), e.g. to prepare this process's next step
    while it would only wait; not called when the items run in this process.
    An exception raised by ``fn`` propagates (the first one, after the pool
    is shut down).
    """
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    items = list(items)
    bar = progress_bar(len(items), progress)
    try:
        if scheduler is not None:
            return _map_dask(fn, items, scheduler, initializer, initargs, bar, on_started)
        n_workers = workers if workers is not None else default_workers()
        if n_workers <= 1 or len(items) <= 1:
            if initializer is not None:
                initializer(*initargs)
            results = []
            for item in items:
                results.append(fn(item))
                if bar is not None:
                    bar.update(1)
            return results
        forking = "fork" in multiprocessing.get_all_start_methods()
        pool_init: Callable[..., Any] | None = initializer
        if initializer is not None and forking:
            initializer(*initargs)  # load in the parent: forked workers inherit it
            pool_init = None
        context = multiprocessing.get_context("fork") if forking else None
        out: list[Any] = [None] * len(items)
        with ProcessPoolExecutor(
            max_workers=min(n_workers, len(items)),
            mp_context=context,
            initializer=pool_init,
            initargs=initargs if pool_init is not None else (),
        ) as pool:
            futures: dict[Future[R], int] = {
                pool.submit(fn, item): i for i, item in enumerate(items)
            }
            if on_started is not None:  # with fork, the first submit forked every worker
                on_started()
            for future in as_completed(futures):
                out[futures[future]] = future.result()
                if bar is not None:
                    bar.update(1)
        return out
    finally:
        if bar is not None:
            bar.close()


def map_local(
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    workers: int | None = None,
    progress: str | None = None,
    initializer: Callable[[], Any] | None = None,
    on_started: Callable[[], Any] | None = None,
) -> list[R]:
    """:func:`map_pool` on local processes (the older name, kept for callers)."""
    return map_pool(
        fn,
        items,
        workers=workers,
        progress=progress,
        initializer=initializer,
        on_started=on_started,
    )


def _map_dask(
    fn: Callable[[T], R],
    items: list[T],
    scheduler: str,
    initializer: Callable[..., Any] | None,
    initargs: tuple[Any, ...],
    bar: Any,
    on_started: Callable[[], Any] | None = None,
) -> list[R]:
    from dask.distributed import Client
    from dask.distributed import as_completed as dask_completed

    out: list[Any] = [None] * len(items)
    with Client(scheduler, timeout="10s") as client:  # type: ignore[no-untyped-call]
        if initializer is not None:
            client.run(initializer, *initargs)  # once on every worker
        futures = client.map(fn, items, pure=False)
        if on_started is not None:
            on_started()
        index = {f.key: i for i, f in enumerate(futures)}
        for future in dask_completed(futures):  # type: ignore[no-untyped-call]
            out[index[future.key]] = future.result()
            if bar is not None:
                bar.update(1)
    return out
