"""``horizon-nav filter-mc``: Monte Carlo of the navigation filter over the paper's two
scenarios, as JSON + report. The parser lives here too, to keep cli.py a table of contents."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from horizon_nav.commands.run_args import add_run_options

EPILOG = """\
examples:
  # 100 traverses with realistic fixes from the pipeline (about 50 min on 2 cores)
  horizon-nav filter-mc --dem ../shared/data/moon/gld100_taurus_serenitatis_18N30N_24E36E.tif \\
      --scenario traverse --runs 100 --region 25 26 30 31 --json traverse.json --report rep_t
  # a quick check of the filter alone: Gaussian fixes (truth + noise), 200 runs in seconds
  horizon-nav filter-mc --dem DEM.tif --scenario rotation --runs 200 --fixes gaussian \\
      --json rot_gauss.json

  # the paper's set-up: the map is the truth, 0.1 px, 5" attitude noise
  horizon-nav filter-mc --dem DEM.tif --scenario rotation --runs 200 --ideal --json ideal.json

Scenarios (the paper's): `traverse` walks at --speed-m-s toward the highest point on the
horizon, the camera on it; `rotation` stands still and turns 360 deg. One image every
--interval-s for --duration-s (2 s, 60 s: 31 fixes). `pipeline` fixes run the horizon fit
on the horizon ray-traced at every true pose, with the filter's prediction as prior and the
solver's covariance as R; `gaussian` fixes are truth + N(0, R), a quick test of the filter.

Pipeline fixes are realistic by default, as the integrity benchmark draws them: the truth is
the DEM plus the relief it does not hold (the map is the DEM as given), the focal length is
off by a draw from its stated uncertainty, the pixel noise is drawn in 0.1-0.3 px, and every
image's attitude comes from a star image and a 3-5 s slew through the --imu model (default
the BOM's MEMS part, sky-calibrated). --ideal is the paper's set-up: truth = map,
--pixel-noise-px, --attitude-noise-arcsec (both used only then).

OUT holds {"scenario", "runs", "fixes", "final_error_horizontal_m": {"median", "p95"},
"final_error_3d_m": {"median", "p95"}, "nees_mean", "nees_bounds": [lo, hi],
"rejected_fixes_fraction"} then "summary" (NEES per epoch, NIS, failures, resets),
"config" and every run's per-epoch record. NEES is of the 6-dof state after each update;
nees_mean averages the per-epoch means; nees_bounds are the 95 % chi-square bounds of a
per-epoch mean over the runs.
"""


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser], formatter: Any) -> None:
    p = sub.add_parser(
        "filter-mc",
        help="Monte Carlo of the navigation filter: traverse / rotation, NEES, figures",
        formatter_class=formatter,
        description="Run the EKF over many simulated 60 s scenarios and measure its accuracy "
        "and consistency (NEES / NIS against chi-square bounds).",
        epilog=EPILOG,
    )
    p.add_argument("--dem", required=True, type=Path, metavar="PATH", help="DEM of the region")
    p.add_argument("--scenario", required=True, choices=["traverse", "rotation"])
    p.add_argument("--runs", required=True, type=int, metavar="N", help="Monte Carlo runs")
    p.add_argument("--fixes", choices=["pipeline", "gaussian"], default="pipeline",
                   help="where the fixes come from (see below)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--region", nargs=4, type=float,
                   metavar=("LATMIN", "LATMAX", "LONMIN", "LONMAX"),
                   help="sites uniform in this box (default: the central part of the DEM, "
                   "at most 1 deg across)")  # fmt: skip
    p.add_argument("--solver", choices=["tdlt", "epnp", "sqpnp"], default="tdlt",
                   help="pipeline fixes: the pose solver")  # fmt: skip
    p.add_argument("--duration-s", type=float, default=60.0, help="length of a run")
    p.add_argument("--interval-s", type=float, default=2.0, help="time between images")
    p.add_argument("--speed-m-s", type=float, default=1.0, help="traverse speed")
    p.add_argument("--prior-sigma-m", type=float, default=100.0,
                   help="initial horizontal sigma per axis (the start is off by this)")  # fmt: skip
    p.add_argument("--accel-noise", type=float, default=0.05, metavar="Q",
                   help="filter process noise, m/s^1.5 (horizontal and vertical)")  # fmt: skip
    p.add_argument("--gate-probability", type=float, default=0.999,
                   help="innovation gate: a consistent fix passes this often")  # fmt: skip
    p.add_argument("--surface-constraint", action="store_true",
                   help="also apply 'height above DEM = eye height' in the filter (pipeline "
                   "fixes already hold it: for gaussian fixes)")  # fmt: skip
    p.add_argument("--ideal", action="store_true",
                   help="pipeline fixes in the paper's set-up (the map is the truth, the "
                   "noise below) instead of the realistic default")  # fmt: skip
    p.add_argument("--imu", choices=["mems", "tactical"], default="mems",
                   help="realistic fixes: the IMU model of the slew (mems: the BOM's "
                   "ICM-42688-P; tactical: an LN-200S-class unit)")  # fmt: skip
    p.add_argument("--independent-fixes", action="store_true",
                   help="fuse the fixes as independent, as a filter that is not told the part "
                   "of each fix's error (the map's) that later fixes of one view share; by "
                   "default it is told and fuses them by split covariance intersection, as "
                   "the device does")  # fmt: skip
    p.add_argument("--pixel-noise-px", type=float, default=0.1,
                   help="--ideal: observed pixel noise")  # fmt: skip
    p.add_argument("--attitude-noise-arcsec", type=float, default=5.0,
                   help="--ideal: attitude error per image, 1 sigma per axis (fit refines "
                   "it)")  # fmt: skip
    p.add_argument("--gaussian-sigma-m", nargs=3, type=float, default=[2.0, 1.0, 5.0],
                   metavar=("LATERAL", "VERTICAL", "BORESIGHT"),
                   help="gaussian fixes: sigma in the camera frame")  # fmt: skip
    p.add_argument("--observed-points", type=int, default=512,
                   help="pipeline fixes: observed horizon points across the image")  # fmt: skip
    add_run_options(p)


def default_region(dem: Path) -> tuple[float, float, float, float]:
    """The central part of the DEM: half its extent, at most 1 deg, around its centre."""
    from horizon_nav.core.dem.io import open_dem

    with open_dem(dem) as src:
        c = src.coverage
    lat_c = 0.5 * (c.lat_south_deg + c.lat_north_deg)
    lon_c = 0.5 * (c.lon_west_deg + c.lon_east_deg)
    half_lat = min(0.5, 0.25 * (c.lat_north_deg - c.lat_south_deg))
    half_lon = min(0.5, 0.25 * (c.lon_east_deg - c.lon_west_deg))
    return lat_c - half_lat, lat_c + half_lat, lon_c - half_lon, lon_c + half_lon


def run(args: argparse.Namespace) -> int:
    from horizon_nav import __version__
    from horizon_nav.batch.parallel import map_runs
    from horizon_nav.commands.batch import _check_writable, write_json_atomic
    from horizon_nav.filter_mc.config import FilterMcConfig
    from horizon_nav.filter_mc.run_one import run_one
    from horizon_nav.filter_mc.summary import result_json, summary_text

    if not args.dem.is_file():
        raise FileNotFoundError(f"DEM not found: {args.dem}")
    region = tuple(args.region) if args.region else default_region(args.dem)
    config = FilterMcConfig(
        dem=str(args.dem), scenario=args.scenario, runs=args.runs, region=region,  # type: ignore[arg-type]
        fixes=args.fixes, seed=args.seed, duration_s=args.duration_s,
        interval_s=args.interval_s, speed_m_s=args.speed_m_s, prior_sigma_m=args.prior_sigma_m,
        accel_noise_horizontal=args.accel_noise, accel_noise_vertical=args.accel_noise,
        gate_probability=args.gate_probability, surface_constraint=args.surface_constraint,
        solver=args.solver, pixel_noise_px=args.pixel_noise_px,
        attitude_noise_arcsec=args.attitude_noise_arcsec,
        gaussian_sigma_cam_m=tuple(args.gaussian_sigma_m),  # type: ignore[arg-type]
        observed_points=args.observed_points, max_range_m=args.max_range_m,
        ideal=args.ideal, imu=args.imu, shared_fix_errors=not args.independent_fixes,
    )  # fmt: skip
    _check_writable(args.json)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=config.runs, unit="run", desc=f"filter {config.scenario}",
                   file=sys.stderr)  # fmt: skip

    def tick(done: int) -> None:
        if bar is not None:
            bar.n = done
            bar.refresh()

    cfg = config.to_json()
    try:
        runs = map_runs(run_one, cfg, config.runs, workers=args.workers,
                        scheduler=args.scheduler, progress=tick)  # fmt: skip
    finally:
        if bar is not None:
            bar.close()
    from horizon_nav.batch.bench import _commit

    result = result_json({**cfg, "workers": args.workers, "scheduler": args.scheduler,
                          "commit": _commit()}, runs, __version__)  # fmt: skip
    write_json_atomic(args.json, result)
    print(summary_text(result))
    print(f"json              {args.json}")
    if args.report is not None:
        from horizon_nav.filter_mc.report import write_report

        write_report(result, args.report)
        print(f"report            {args.report / 'summary.md'}")
    return 0
