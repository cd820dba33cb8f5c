"""``horizon-nav batch``: the paper's batch analysis (many simulated fixes), as JSON + report."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

from horizon_nav.batch.runner import run_batch
from horizon_nav.batch.scenario import BatchConfig


def run(
    config: BatchConfig,
    *,
    json_out: Path,
    report_dir: Path | None,
    workers: int,
    scheduler: str | None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the batch, write ``json_out`` (and the report); returns the result dict."""
    for path in (config.dem, config.map_dem):
        if path is not None and not Path(path).is_file():
            raise FileNotFoundError(f"DEM not found: {path}")
    _check_writable(json_out)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=config.runs, unit="run", desc=f"batch {config.solver}", file=sys.stderr)

    def tick(done: int) -> None:
        if bar is not None:
            bar.n = done
            bar.refresh()

    try:
        result = run_batch(config, workers=workers, scheduler=scheduler, progress=tick)
    finally:
        if bar is not None:
            bar.close()
    from horizon_nav.batch.bench import _commit

    result["config"]["commit"] = _commit()  # which code made these numbers
    write_json_atomic(json_out, result)
    if report_dir is not None:
        from horizon_nav.batch.report import write_report

        write_report(result, report_dir)
    return result


def _check_writable(path: Path) -> None:
    """Fail before hours of runs, not after, when the output cannot be written."""
    parent = path.resolve().parent
    if not parent.is_dir():
        raise FileNotFoundError(f"--json {path}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise PermissionError(f"--json {path}: directory {parent} is not writable")


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """Write JSON through a temporary file and a rename: a full disk never leaves half a file."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=1, allow_nan=False)
            f.write("\n")
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OSError(
            f"cannot write {path}: {exc}. Free space there or choose another --json path"
        ) from exc


def summary_text(result: dict[str, Any]) -> str:
    s = result["summary"]

    def fmt(v: float | None, unit: str, scale: float = 1.0) -> str:
        return "n/a" if v is None else f"{v * scale:.3g} {unit}"

    return "\n".join(
        [
            f"solver            {result['solver']} (method {result['method']})",
            f"runs              {s['runs']} ({100 * s['failed_fraction']:.1f} % failed)",
            f"horizontal error  median {fmt(s['median_horizontal_m'], 'm')}, "
            f"p95 {fmt(s['p95_horizontal_m'], 'm')}",
            f"3-D error         median {fmt(s['median_3d_m'], 'm')}",
            f"time per run      median {fmt(s['median_elapsed_s'], 'ms', 1e3)} "
            f"({s['median_iterations']} iterations, "
            f"{fmt(s['median_elapsed_per_iteration_s'], 'ms', 1e3)} each)",
        ]
    )
