"""``horizon-nav warm-up``: compile every kernel now, so that no press ever waits for it.

``make setup`` and the image's install.sh run it; the device service runs the same warm-up at
every start (loading from the cache then takes seconds). Compiled kernels live in numba's
cache (``NUMBA_CACHE_DIR``; the device unit sets /var/cache/horizon-nav/numba) and are
discarded when the software changes.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

EPILOG = """\
examples:
  horizon-nav warm-up                  # the device's kernels (predictor, extraction)
  horizon-nav warm-up --sim            # and the sim camera's renderer (make setup does this)
  NUMBA_CACHE_DIR=/var/cache/horizon-nav/numba horizon-nav warm-up --json

A cold cache takes about two minutes on 2 cores here (minutes more on a Cortex-A72); a warm
one a few seconds. Exit status 0 when every kernel is ready.
"""


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser], formatter: Any) -> None:
    p = sub.add_parser(
        "warm-up",
        help="compile every kernel before the first press (install, upgrade, CI)",
        formatter_class=formatter,
        description="Compile (or load from numba's disk cache) every compiled kernel the "
        "device uses: the horizon predictor (sweep and bisection, Moon and Earth), the horizon "
        "extraction, ray casting, and with --sim the horizon renderer. A cold cache is "
        "compiled in parallel processes; a cache left by other software is discarded first.",
        epilog=EPILOG,
    )
    p.add_argument("--sim", action="store_true", help="also the sim camera's renderer")
    p.add_argument("--workers", type=int, default=None, metavar="K",
                   help="processes for a cold cache (default: the cores, at most 4)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the timings as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from horizon_nav.appliance.warmup import WarmUpOptions, warm_up

    options = WarmUpOptions(sim=args.sim) if args.workers is None else WarmUpOptions(
        sim=args.sim, workers=max(1, args.workers))  # fmt: skip
    if args.no_progress:
        report = warm_up(options)
    else:
        from tqdm import tqdm

        with tqdm(total=1, desc="warm-up", unit="step", disable=None) as bar:

            def progress(k: int, n: int, what: str) -> None:
                bar.total = n
                bar.n = k
                bar.set_postfix_str(what)

            report = warm_up(options, progress=progress)
    if args.json:
        print(json.dumps(report.to_json(), indent=1))
        return 0
    for s in report.steps:
        made = "cached" if s.compile_s is None else f"compiled in {s.compile_s:6.1f} s"
        print(f"{s.name:24s} {made:22s} loaded in {s.load_s:5.2f} s")
    print(f"{'total':24s} {report.total_s:.1f} s; cache {report.cache_dir or 'off'}"
          + ("; a stale cache was discarded" if report.cache_flushed else ""))  # fmt: skip
    return 0
