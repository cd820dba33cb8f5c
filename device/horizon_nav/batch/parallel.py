"""Map independent Monte Carlo runs over local processes or a Dask cluster.

Runs are independent and each draws its randomness from (seed, index), so the result is the
same for any number of workers; records come back in index order. Workers are spawned
single-threaded (BLAS, numba) so that K workers use K cores and timings mean "one core".
Used by the batch analysis and the filter Monte Carlo.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

SINGLE_THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}

Progress = Callable[[int], None]
RunFn = Callable[[dict[str, Any], int], dict[str, Any]]


def map_runs(
    fn: RunFn,
    cfg: dict[str, Any],
    runs: int,
    *,
    workers: int = 1,
    scheduler: Any = None,
    progress: Progress | None = None,
    done: Mapping[int, dict[str, Any]] | None = None,
    on_record: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """``[fn(cfg, i) for i in range(runs)]`` (each record holding ``"index"``), in index order.

    ``fn`` must be importable (a module-level function) for the process pool and Dask.
    ``workers``: local processes (1 runs in this process). ``scheduler``: a Dask distributed
    scheduler address (``tcp://host:port``) or a `distributed.Client`-compatible object; when
    given, the runs go there and ``workers`` is ignored. ``progress`` is called with the number
    of runs finished so far. ``done``: records of an earlier, stopped run set by index, taken
    as they are (`batch.checkpoint`); ``on_record`` sees each new record as it finishes.
    """
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    kept = [r for i, r in (done or {}).items() if 0 <= i < runs]
    todo = [i for i in range(runs) if done is None or i not in done]

    def tick(k: int) -> None:
        if progress:
            progress(len(kept) + k)

    if todo and kept:
        tick(0)
    if scheduler is not None:
        new = _dask(fn, cfg, todo, scheduler)
    elif workers == 1 or len(todo) <= 1:
        new = (fn(cfg, i) for i in todo)
    else:
        new = _local(fn, cfg, todo, workers)
    records = list(kept)
    for k, rec in enumerate(new, start=1):
        if on_record is not None:
            on_record(rec)
        records.append(rec)
        tick(k)
    records.sort(key=lambda r: r["index"])
    return records


def _init_worker() -> None:
    os.environ.update(SINGLE_THREAD_ENV)
    _die_with_parent()


PR_SET_PDEATHSIG = 1  # prctl(2)


def _die_with_parent() -> None:
    """On Linux, ask for SIGTERM when the parent dies: a killed benchmark (Ctrl-C, a
    timeout, `kill`) must not leave its workers computing for minutes on the cores the next
    run needs. Elsewhere a no-op (the pool's own shutdown still ends them on a clean exit)."""
    import ctypes
    import signal
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):
        return


def _local(fn: RunFn, cfg: dict[str, Any], todo: list[int], workers: int
           ) -> Iterator[dict[str, Any]]:  # fmt: skip
    import multiprocessing as mp

    saved = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
    os.environ.update(SINGLE_THREAD_ENV)  # inherited by the spawned workers at import time
    try:
        ctx = mp.get_context("spawn")
        pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker)
        try:
            futures = [pool.submit(fn, cfg, i) for i in todo]
            for fut in as_completed(futures):
                yield fut.result()
        finally:  # stopped early (an error, a full disk): the queued runs must not go on
            pool.shutdown(wait=True, cancel_futures=True)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _dask(fn: RunFn, cfg: dict[str, Any], todo: list[int], scheduler: Any
          ) -> Iterator[dict[str, Any]]:  # fmt: skip
    from distributed import Client
    from distributed import as_completed as dask_completed

    own = isinstance(scheduler, str)
    client = Client(scheduler, timeout="30s") if own else scheduler  # type: ignore[no-untyped-call]
    try:
        futures = client.map(fn, [cfg] * len(todo), todo, pure=False)
        for fut in dask_completed(futures):  # type: ignore[no-untyped-call]
            yield fut.result()
    finally:
        if own:
            client.close()
