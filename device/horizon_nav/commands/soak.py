"""``horizon-nav soak``: many presses in one device process, checked for leaks and losses."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

EPILOG = """\
examples:
  horizon-nav soak                           # 1000 presses on the built-in terrain (make soak)
  horizon-nav soak --presses 50 --json soak.json

One press is rendered on simulated hardware, then replayed through the looping replay camera
and IMU on a manual clock, press after press, by one capture runner publishing on Zenoh.
Exit status 1 when a bound breaks: a press not stored, one neither fixed nor failed with its
reason, RSS growth over --max-rss-growth-mb, or open files or threads growing.
"""


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser], formatter: Any) -> None:
    p = sub.add_parser(
        "soak", help="many presses in one process: leaks, lost captures",
        formatter_class=formatter, epilog=EPILOG,
        description="A soak test of the device service on replayed hardware.",
    )  # fmt: skip
    p.add_argument("--presses", type=int, default=1000, help="presses to replay")
    p.add_argument("--out", type=Path, default=Path("soak_out"), help="captures go here")
    p.add_argument("--dem", action="append", metavar="PATH", help="DEM (default: built-in)")
    p.add_argument("--lat", type=float, help="site latitude (deg; with --dem)")
    p.add_argument("--lon", type=float, help="site longitude (deg; with --dem)")
    p.add_argument("--max-rss-growth-mb", type=float, default=20.0, help="the memory bound")
    p.add_argument("--json", type=Path, metavar="OUT", help="write the report as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from horizon_nav.batch.soak import SoakOptions, record_press, soak
    from horizon_nav.commands.terrain_source import cache_dir, choose_terrain
    from horizon_nav.core.dem.site import load_site_terrain

    if args.presses < 1:
        raise ValueError("--presses must be at least 1")
    choice = choose_terrain(args.dem)
    lat = choice.default_lat_deg if choice.builtin else args.lat
    lon = choice.default_lon_deg if choice.builtin else args.lon
    if lat is None or lon is None:
        raise ValueError("--lat and --lon are required with --dem")
    terrain = load_site_terrain(choice.paths, lat_deg=lat, lon_deg=lon, radius_m=155_000.0)
    options = SoakOptions(presses=args.presses, baseline_presses=min(10, args.presses))
    print("recording one press on simulated hardware (rendering)...", flush=True)
    bundle, setup = record_press(terrain, lat_deg=lat, lon_deg=lon, cache_dir=cache_dir(),
                                 out_dir=args.out, camera_px=options.camera_px, seed=0)  # fmt: skip
    from tqdm import tqdm

    with tqdm(
        total=args.presses, unit="press", desc="soak", disable=args.no_progress or None
    ) as bar:
        report = soak(bundle, setup, args.out, options, progress=lambda k: bar.update(1))
    problems = report.problems(max_rss_growth_mb=args.max_rss_growth_mb)
    if args.json:
        args.json.write_text(json.dumps(report.to_json(), indent=1))
    c = report.press_compute_s
    print(f"presses       {report.presses}: {report.fixes} fixes, failures {report.failures or 0}, "
          f"{report.stored} stored, {report.hung} hung")  # fmt: skip
    print(f"memory        RSS {report.rss_baseline_mb:.1f} -> {report.rss_end_mb:.1f} MB "
          f"({report.rss_growth_mb:+.1f} MB after press {options.baseline_presses})")  # fmt: skip
    print(f"files/threads {report.fds_baseline} -> {report.fds_end} fds, "
          f"{report.threads_baseline} -> {report.threads_end} threads")  # fmt: skip
    print(f"per press     median {c['median'] * 1e3:.0f} ms, p95 {c['p95'] * 1e3:.0f} ms, "
          f"max {c['max'] * 1e3:.0f} ms; {report.wall_s:.0f} s in all")  # fmt: skip
    for p in problems:
        print(f"PROBLEM       {p}")
    return 1 if problems else 0
