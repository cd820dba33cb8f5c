"""Options the Monte Carlo style commands share (`filter-mc`, `plan`): the horizon search
range, where the work runs (local processes or a Dask scheduler), and the outputs."""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--max-range-m", type=float, default=150_000.0,
                   help="horizon search range (smaller loads less terrain)")  # fmt: skip
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                   help="local worker processes (1 = in this process)")  # fmt: skip
    p.add_argument("--scheduler", metavar="ADDR",
                   help="Dask scheduler (tcp://host:port) instead of local workers")  # fmt: skip
    p.add_argument("--json", required=True, type=Path, metavar="OUT", help="result file")
    p.add_argument("--report", type=Path, metavar="DIR", help="write figures + summary.md here")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
