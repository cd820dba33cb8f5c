"""``horizon-nav field-report``: fixes from capture bundles against their GNSS truth (Earth
field tests), as JSON + figures. The parser lives here too, to keep cli.py a table of
contents."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

EPILOG = """\
examples:
  # the day's captures copied off the device, solved on the device (result.json in each)
  horizon-nav field-report captures/ --dem ../shared/data/earth/srtm_bigtujunga30m_utm11.tif \\
      --json field.json --report field_report
  # simulated: a bundle with GNSS truth, solved, then reported
  horizon-nav simulate --dem DEM.tif --lat 34.29 --lon -118.20 --azimuth-deg 200 \\
      --gnss-sigma-m 2 --out sim1 && horizon-nav locate sim1 --dem DEM.tif
  horizon-nav field-report sim1 --dem DEM.tif --json sim.json --report sim_report

BUNDLE_DIR: capture bundles (directories with bundle.json) or folders holding them at any
depth. Each needs result.json (the fix: solved on the device, or `horizon-nav locate`) and
gnss.json (recorded with [gnss] backend = "nmea" in the device config). Truth = the median of
the bundle's GNSS fixes of quality >= --min-quality (or the one nearest the horizon image:
--truth nearest). Error = fix - truth in east-north-up at the truth, up along the WGS84
ellipsoid normal. A bundle that cannot be read, was never solved, failed, or has no GNSS
truth is listed with why; only fixes with truth are in the statistics.

Vertical datum: the fix sits on the DEM, GNSS heights are above the ellipsoid. The DEM loader
puts the DEM on the ellipsoid (SRTM's EGM96 heights through PROJ's geoid grid, Debian
proj-data), so nothing is added by default; "config" records the DEM's datum and the geoid
undulation applied. --dem-geoid-offset-m N overrides it for fixes solved on heights left in a
geoid (N: that geoid's height at the site, about -33.5 for EGM96 at Big Tujunga; the
receiver's GGA "geoid separation"). The horizontal errors do not depend on it.

OUT holds {"fixes": [{"bundle", "path", "t_ns", "ok", "reason", "truth": {"method",
"lat_deg", "lon_deg", "height_m", "n_fixes", "dt_s", "quality", "hdop", "spread_m", ...},
"fix": {"lat_deg", "lon_deg", "height_m"}, "error_horizontal_m", "error_vertical_m",
"error_enu_m": [e, n, u], "sigma_horizontal_m", "nees_horizontal", "range_to_horizon_m",
"relief_m", "relief_std_m", ...}], "cep50_m", "cep95_m", "median_vertical_m",
"median_abs_vertical_m", "rms_horizontal_m", "max_horizontal_m", "n_scored",
"failed": [{"bundle", "path", "reason"}], "no_truth": [...], "unreadable": [{"path",
"reason"}], "counts", "config", "notes"}. Without --dem, range_to_horizon_m and relief_m are
null. DIR gets fixes_map.png, error_cdf.png, error_vs_range.png and error_vs_relief.png (with
--dem) and report.md.
"""


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser], formatter: Any) -> None:
    p = sub.add_parser(
        "field-report",
        help="Earth field test: every fix against its GNSS truth, CEP50/95, map and figures",
        formatter_class=formatter,
        description="Score the fixes of capture bundles against the GNSS truth recorded in "
        "them: horizontal and vertical error, CEP50/CEP95, error against the range to the "
        "horizon and the terrain relief, on a hillshade map.",
        epilog=EPILOG,
    )
    p.add_argument("bundles", nargs="+", type=Path, metavar="BUNDLE_DIR",
                   help="capture bundles or folders of them")  # fmt: skip
    p.add_argument("--dem", type=Path, metavar="PATH",
                   help="the DEM of the site: hillshade, range to the horizon, relief")  # fmt: skip
    p.add_argument("--json", required=True, type=Path, metavar="OUT", help="result file")
    p.add_argument("--report", required=True, type=Path, metavar="DIR",
                   help="write the figures and report.md here")  # fmt: skip
    p.add_argument("--truth", choices=["median", "nearest"], default="median",
                   help="the bundle's GNSS fixes combined, or the one nearest the horizon "
                   "image")  # fmt: skip
    p.add_argument("--min-quality", type=int, default=1, metavar="Q",
                   help="NMEA quality a GNSS fix needs (1 GPS, 2 DGPS, 4 RTK fixed)")  # fmt: skip
    p.add_argument("--dem-geoid-offset-m", type=float, default=None, metavar="N",
                   help="override: add N m to the fix heights (the height above the ellipsoid "
                   "of the zero of the DEM heights they were solved on). Default: nothing, "
                   "the DEM loader converts geoid heights to ellipsoidal ones")  # fmt: skip
    p.add_argument("--antenna-above-camera-m", type=float, default=0.0, metavar="M",
                   help="how far the GNSS antenna was above the camera")  # fmt: skip
    p.add_argument("--relief-radius-m", type=float, default=5000.0, metavar="M",
                   help="terrain relief: DEM heights within this distance of the site")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from horizon_nav.commands.batch import _check_writable, write_json_atomic
    from horizon_nav.field.analyse import FieldOptions, field_report
    from horizon_nav.field.report import write_report

    if args.dem is not None and not args.dem.is_file():
        raise FileNotFoundError(f"DEM not found: {args.dem}")
    _check_writable(args.json)
    options = FieldOptions(
        truth_method=args.truth, min_quality=args.min_quality,
        dem_geoid_offset_m=args.dem_geoid_offset_m,
        antenna_above_camera_m=args.antenna_above_camera_m,
        relief_radius_m=args.relief_radius_m,
    )  # fmt: skip

    def progress(done: int, total: int) -> None:
        if sys.stderr.isatty():
            print(f"\rbundles {done}/{total}", end="" if done < total else "\n", file=sys.stderr)

    report = field_report(args.bundles, dem=args.dem, options=options, progress=progress)
    write_json_atomic(args.json, report)
    written = write_report(report, args.report)
    print(summary_text(report))
    print(f"json       {args.json}")
    print(f"report     {args.report / 'report.md'} ({len(written)} files)")
    return 0


def summary_text(report: dict[str, Any]) -> str:
    def m(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f} m"

    c = report["counts"]
    lines = [
        f"bundles    {c['bundles']} ({c['scored']} scored, {c['failed']} failed, "
        f"{c['no_truth']} without GNSS truth, {c['unreadable']} unreadable)",
        f"CEP50      {m(report['cep50_m'])}",
        f"CEP95      {m(report['cep95_m'])}",
        f"vertical   median {m(report['median_vertical_m'])}, "
        f"median |.| {m(report['median_abs_vertical_m'])}",
    ]
    for x in report["unreadable"]:
        lines.append(f"unreadable {x['path']}: {x['reason']}")
    lines += [f"note       {n}" for n in report["notes"]]
    return "\n".join(lines)
