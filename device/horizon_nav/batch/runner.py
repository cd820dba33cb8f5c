"""Run a batch analysis: many `run_one` runs on local processes or a Dask cluster.

Runs are independent and each draws its randomness from (seed, index), so the result is the
same for any number of workers; records are returned in index order. Workers are spawned
single-threaded (BLAS, numba) so that K workers use K cores and timings mean "one core".
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

import numpy as np

from horizon_nav import __version__
from horizon_nav.batch.run_one import run_one
from horizon_nav.batch.scenario import BatchConfig

SINGLE_THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}

Progress = Callable[[int], None]


def run_batch(
    config: BatchConfig,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """The batch result dict of the CLI contract: ``solver``, ``config``, ``runs``, ``summary``.

    ``workers``: local processes (1 runs in this process). ``scheduler``: a Dask distributed
    scheduler address (``tcp://host:port``) or a `distributed.Client`-compatible object; when
    given, the runs go there and ``workers`` is ignored. ``progress`` is called with the number
    of runs finished so far.
    """
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    cfg = config.to_json()
    if scheduler is not None:
        records = list(_dask(cfg, config.runs, scheduler, progress))
    elif workers == 1:
        records = []
        for i in range(config.runs):
            records.append(run_one(cfg, i))
            if progress:
                progress(i + 1)
    else:
        records = list(_local(cfg, config.runs, workers, progress))
    records.sort(key=lambda r: r["index"])
    return {
        "solver": config.solver,
        "method": config.method,
        "software_version": __version__,
        "config": {**cfg, "workers": workers if scheduler is None else None,
                   "scheduler": None if scheduler is None else str(scheduler)},
        "runs": records,
        "summary": summarise(records),
    }  # fmt: skip


def _init_worker() -> None:
    os.environ.update(SINGLE_THREAD_ENV)


def _local(
    cfg: dict[str, Any], n: int, workers: int, progress: Progress | None
) -> Iterator[dict[str, Any]]:
    import multiprocessing as mp

    saved = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
    os.environ.update(SINGLE_THREAD_ENV)  # inherited by the spawned workers at import time
    try:
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker) as pool:
            futures = [pool.submit(run_one, cfg, i) for i in range(n)]
            for done, fut in enumerate(as_completed(futures), start=1):
                yield fut.result()
                if progress:
                    progress(done)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _dask(
    cfg: dict[str, Any], n: int, scheduler: Any, progress: Progress | None
) -> Iterator[dict[str, Any]]:
    from distributed import Client
    from distributed import as_completed as dask_completed

    own = isinstance(scheduler, str)
    client = Client(scheduler, timeout="30s") if own else scheduler
    try:
        futures = client.map(run_one, [cfg] * n, range(n), pure=False)
        for done, fut in enumerate(dask_completed(futures), start=1):
            yield fut.result()
            if progress:
                progress(done)
    finally:
        if own:
            client.close()


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``summary`` block of the contract (errors over the successful runs)."""
    ok = [r for r in records if not r["failed"]]
    h = [r["error_horizontal_m"] for r in ok]
    e3 = [r["error_3d_m"] for r in ok]
    per_it = [r["elapsed_per_iteration_s"] for r in ok if r.get("elapsed_per_iteration_s")]
    n = len(records)
    return {
        "runs": n,
        "failed_fraction": (n - len(ok)) / n if n else math.nan,
        "median_horizontal_m": _median(h),
        "p95_horizontal_m": float(np.percentile(h, 95)) if h else None,
        "median_3d_m": _median(e3),
        "median_elapsed_s": _median([r["elapsed_s"] for r in records]),
        "median_iterations": _median([float(r["iterations"]) for r in records]),
        "median_elapsed_per_iteration_s": _median(per_it),
    }
