"""Run a batch analysis: many `run_one` runs on local processes or a Dask cluster
(`parallel.map_runs`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from horizon_nav import __version__
from horizon_nav.batch.parallel import Progress, map_runs
from horizon_nav.batch.run_one import run_one
from horizon_nav.batch.scenario import BatchConfig


def run_batch(
    config: BatchConfig,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """The batch result dict of the CLI contract: ``solver``, ``config``, ``runs``, ``summary``
    (``workers``, ``scheduler``, ``progress``: as `parallel.map_runs`)."""
    cfg = config.to_json()
    records = map_runs(run_one, cfg, config.runs, workers=workers, scheduler=scheduler,
                       progress=progress)  # fmt: skip
    return {
        "solver": config.solver,
        "method": config.method,
        "software_version": __version__,
        "config": {**cfg, "workers": workers if scheduler is None else None,
                   "scheduler": None if scheduler is None else str(scheduler)},
        "runs": records,
        "summary": summarise(records),
    }  # fmt: skip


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
