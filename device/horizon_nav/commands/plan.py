"""``horizon-nav plan``: maps of the predicted fix quality over a region, per heading, with the
best heading at every site (issue 12). The parser lives here too, to keep cli.py a table of
contents."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from horizon_nav.commands.run_args import add_run_options

EPILOG = """\
examples:
  # 20 x 20 km around 25.5 N 30.5 E at 500 m (1,681 sites, 36 headings; about 2 min on 2 cores)
  horizon-nav plan --dem ../shared/data/moon/gld100_taurus_serenitatis_18N30N_24E36E.tif \\
      --region 25.17 25.83 30.135 30.865 --step-m 500 --json plan.json --report plan_report
  # a quick look: 6-DOF (EPnP) information, 12 headings, a 2 km grid
  horizon-nav plan --dem DEM.tif --region 25.4 25.6 30.4 30.6 --step-m 2000 --headings 12 \\
      --solver epnp --json plan_epnp.json

At every site (observer 1.7 m above the DEM, a level camera: the paper's 1024 px / 30 deg) one
360 deg horizon sweep gives, for each heading, the covariance of the fix the horizon in view
would give: the information of the normal pixel residuals (--pixel-noise-px per observed point,
512 points across the FOV), the attitude error (--attitude-noise-arcsec per axis; TDLT refines
it within that prior as the device does, --hold-attitude propagates it instead), and the DEM
resolution (a horizon point's height off by posting x slope / sqrt(12), imaged through its
range; --no-dem-error leaves it out). tdlt is the translation-only fit on the ground; epnp and
sqpnp the 6-DOF solve (the same information for both) with the surface height fused.

OUT holds {"sites": [{"lat_deg", "lon_deg", "best_azimuth_deg", "best_sigma_horizontal_m",
"sigma_by_azimuth_m": [...], "reason", "elapsed_s"}, ...], "azimuths_deg": [...], "grid":
{"lat_deg", "lon_deg"}, "config", "summary", "elapsed_s"}. Sites are row-major from the
south-west corner; sigma_by_azimuth_m[k] is for azimuths_deg[k] (clockwise from north); sigma
is sqrt(trace) of the east/north covariance (m), null where no fix is possible (fewer than 16
horizon points in the image, no DEM height). DIR gets best_sigma.png, sigma_by_heading.png,
gain.png and summary.md, drawn over a hillshade.
"""


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser], formatter: Any) -> None:
    p = sub.add_parser(
        "plan",
        help="where to point: predicted fix sigma per heading over a region, best heading maps",
        formatter_class=formatter,
        description="Predict the position fix's horizontal sigma for every heading at every "
        "site of a grid over a region, from the horizon geometry the DEM gives, and the best "
        "heading at each site. Sites run in parallel (local processes or a Dask cluster).",
        epilog=EPILOG,
    )
    p.add_argument("--dem", required=True, type=Path, metavar="PATH", help="DEM of the region")
    p.add_argument("--region", required=True, nargs=4, type=float,
                   metavar=("LATMIN", "LATMAX", "LONMIN", "LONMAX"),
                   help="the map's box (deg); must lie inside the DEM")  # fmt: skip
    p.add_argument("--step-m", type=float, default=500.0, help="grid spacing (m)")
    p.add_argument("--headings", type=int, default=36, metavar="N",
                   help="headings per site, evenly from north")  # fmt: skip
    p.add_argument("--solver", choices=["tdlt", "epnp", "sqpnp"], default="tdlt",
                   help="tdlt: translation-only fit; epnp/sqpnp: 6-DOF information")  # fmt: skip
    p.add_argument("--pixel-noise-px", type=float, default=0.1, help="observed pixel noise")
    p.add_argument("--attitude-noise-arcsec", type=float, default=30.0,
                   help="attitude error per axis, 1 sigma")  # fmt: skip
    p.add_argument("--hold-attitude", action="store_true",
                   help="tdlt: the fit holds the star attitude (default: refines it within "
                   "its sigma, as the device)")  # fmt: skip
    p.add_argument("--no-dem-error", action="store_true",
                   help="leave out the DEM-resolution term (a perfect map)")  # fmt: skip
    add_run_options(p)


def run(args: argparse.Namespace) -> int:
    from horizon_nav.commands.batch import _check_writable, write_json_atomic
    from horizon_nav.planner.maps import PlanConfig, check_region, run_plan, summary_text

    if not args.dem.is_file():
        raise FileNotFoundError(f"DEM not found: {args.dem}; check the path")
    config = PlanConfig(
        dem=str(args.dem), region=tuple(args.region), step_m=args.step_m,  # type: ignore[arg-type]
        headings=args.headings, solver=args.solver, pixel_noise_px=args.pixel_noise_px,
        attitude_noise_arcsec=args.attitude_noise_arcsec,
        refine_attitude=not args.hold_attitude, dem_error=not args.no_dem_error,
        max_range_m=args.max_range_m,
    )  # fmt: skip
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    grid = check_region(config)
    _check_writable(args.json)
    n = grid[0].size * grid[1].size
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="site", desc="plan", file=sys.stderr)

    def tick(done: int) -> None:
        if bar is not None:
            bar.n = done
            bar.refresh()

    try:
        result = run_plan(config, workers=args.workers, scheduler=args.scheduler,
                          progress=tick, grid=grid)  # fmt: skip
    finally:
        if bar is not None:
            bar.close()
    write_json_atomic(args.json, result)
    print(summary_text(result))
    print(f"json              {args.json}")
    if args.report is not None:
        from horizon_nav.planner.report import write_report

        path = write_report(result, args.report)
        print(f"report            {path}")
    return 0
