"""``horizon-nav``: the command line. Thin: parse, call a command module, print.

Every subcommand's --help explains its inputs, outputs and an example.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from horizon_nav import __version__

EPILOG = """\
examples:
  horizon-nav demo                                # built-in terrain, plots into ./demo_out
  horizon-nav horizon --lat 25.5 --lon 30.5 --azimuth-deg 90 --json \\
      --dem ../shared/data/moon/gld100_taurus_serenitatis_18N30N_24E36E.tif
  horizon-nav horizon --azimuth-deg 0 --fov-deg 360 --points 720 --plot horizon.png

Terrain: any single-band GeoTIFF in a CRS PROJ knows (lunar IAU_2015 CRSs, orthographic, UTM,
...), PDS3 IMG+LBL, or a DEM .npz; repeat --dem to stack a fine DEM in front of a coarse one.
Without --dem the built-in procedural lunar terrain is used (made once, cached in
$HORIZON_NAV_CACHE or ~/.cache/horizon-nav).
"""


class _Formatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    pass


def _add_horizon(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "horizon",
        help="predict the horizon seen from a site",
        formatter_class=_Formatter,
        description=(
            "Predict the horizon an observer sees from a DEM. Points are evenly spaced across "
            "the FOV centred on --azimuth-deg. Elevation is above the plane normal to the "
            "body-centre direction at the observer; azimuth is clockwise from north; range_m is "
            "the great-circle distance on the reference sphere."
        ),
        epilog=EPILOG,
    )
    p.add_argument(
        "--dem",
        action="append",
        metavar="PATH",
        help="DEM file; repeat to stack (finest first). Default: built-in terrain",
    )
    p.add_argument("--lat", type=float, metavar="DEG", help="site latitude (deg, +N)")
    p.add_argument("--lon", type=float, metavar="DEG", help="site longitude (deg, +E)")
    p.add_argument("--height-m", type=float, default=1.7, help="observer height above the DEM")
    p.add_argument(
        "--azimuth-deg",
        type=float,
        required=True,
        metavar="A",
        help="centre azimuth of the FOV (deg, clockwise from north)",
    )
    p.add_argument("--fov-deg", type=float, default=30.0, help="horizontal FOV; 360 = all around")
    p.add_argument("--points", type=int, default=512, help="number of horizon points")
    p.add_argument(
        "--method",
        choices=["sweep", "bisect"],
        default="sweep",
        help="sweep: max elevation per azimuth (fast); bisect: the paper's rays",
    )
    p.add_argument("--max-range-m", type=float, default=150_000.0, help="farthest terrain used")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--plot", type=Path, metavar="FILE.png", help="draw the profile")


def _add_demo(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "demo",
        help="press to locate on simulated hardware (the main job)",
        formatter_class=_Formatter,
        description=(
            "Start the device service in sim mode on the built-in procedural lunar terrain "
            "(generated once, cached), press the button, and run one whole capture: the star "
            "image rendered from the Hipparcos catalogue, the simulated user slewing to the "
            "horizon as the guidance says (gyro from the simulated IMU), the horizon image "
            "ray-traced from the DEM, the fix solved from the images and compared with the "
            "truth. Everything is published on Zenoh while it runs. Then plots of the terrain. "
            "Needs no data files."
        ),
        epilog=(
            "examples:\n  horizon-nav demo\n  horizon-nav demo --json\n"
            "  horizon-nav demo --dem ../shared/data/moon/gld100_taurus_serenitatis_18N30N_24E36E"
            ".tif --lat 25.5 --lon 30.5\n"
            "Watch it live: `horizon-nav ground --serve` (Rerun in the browser) or `horizon-gui`"
            " in another terminal, started first or with --stay-s here."
        ),
    )
    p.add_argument("--out", type=Path, default=Path("demo_out"), help="output directory")
    p.add_argument(
        "--dem",
        action="append",
        metavar="PATH",
        help="use these DEMs instead of the built-in terrain",
    )
    p.add_argument("--lat", type=float, metavar="DEG", help="site latitude (with --dem)")
    p.add_argument("--lon", type=float, metavar="DEG", help="site longitude (with --dem)")
    p.add_argument(
        "--zenoh-listen",
        default="tcp/127.0.0.1:7447",
        metavar="ENDPOINT",
        help="where the device's Zenoh session listens",
    )
    p.add_argument(
        "--imu",
        choices=["mems", "tactical"],
        default="mems",
        help="simulated IMU: mems = the BOM's TDK ICM-42688-P (shipped), tactical = an "
        "LN-200S-class option",
    )
    p.add_argument(
        "--uncalibrated",
        action="store_true",
        help="the IMU without its sky calibration (default: calibrated, as a device is before "
        "use, by a simulated 10-image session of its unit; cached)",
    )
    p.add_argument(
        "--no-terrain-plots", action="store_true", help="only the press (skip the terrain plots)"
    )
    p.add_argument(
        "--deterministic",
        action="store_true",
        help="a manual sim clock: the same press, fix and figures at any machine load (CI); "
        "the slew is then not shown in real time to a viewer",
    )
    p.add_argument(
        "--wait-for-press",
        action="store_true",
        help="wait for a press from the GUI (cmd/locate) instead of pressing at once",
    )
    p.add_argument(
        "--wait-for-viewer-s",
        type=float,
        default=1.0,
        metavar="S",
        help="before pressing, wait up to S seconds for a viewer (GUI, ground station) to "
        "subscribe, so it sees the press from the start; 0 presses at once",
    )
    p.add_argument(
        "--stay-s",
        type=float,
        default=0.0,
        metavar="S",
        help="keep the device up this long after the fix (late viewers catch up)",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help='print {"ok", "lat_deg", "lon_deg", "error_horizontal_m" (from the sim truth), '
        '"integrity_status" (ok | ambiguous | fault), "hpl_m" (the protection level), "states", '
        '"bundle", "reason", "elapsed_s", "startup_s"}',
    )


def _add_device(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "device",
        help="run the device service (hardware, or --sim)",
        formatter_class=_Formatter,
        description=(
            "The appliance's service: the capture state machine on the configured hardware "
            "backends (or simulated ones with --sim), capture bundles under storage.root, "
            "telemetry and commands over Zenoh (horizon_nav/<device.id>/...). Runs until "
            "interrupted. Configuration: the package defaults, then --config FILE (TOML), then "
            "--set section.key=value."
        ),
        epilog=(
            "examples:\n  horizon-nav device --config /etc/horizon-nav/device.toml\n"
            "  horizon-nav device --sim --set storage.root=/tmp/captures "
            "--set button.backend=keyboard\n"
            "  horizon-nav device --print-config > device.toml   # a commented starting point\n"
            "  horizon-nav device --self-test --config /etc/horizon-nav/device.toml  # (service "
            "stopped)"
        ),
    )
    p.add_argument("--config", type=Path, metavar="FILE", help="TOML configuration")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one setting (value in TOML syntax); repeat",
    )
    p.add_argument("--sim", action="store_true", help="simulated hardware")
    p.add_argument(
        "--print-config",
        action="store_true",
        help="print the resolved configuration as TOML and exit",
    )
    p.add_argument(
        "--self-test",
        action="store_true",
        help="open the configured devices (or --sim's), run every self-test they have, print "
        "each measured value against its limit and exit (0: all passed, 1: a check failed); "
        "the service is not started: stop it first, the IMU is shared",
    )
    p.add_argument("--json", action="store_true", help="with --self-test: the report as JSON")


def _add_bench(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "bench",
        help="run the benchmarks and write BENCHMARKS.md",
        formatter_class=_Formatter,
        description="Time the hot paths against their goals; results go to BENCHMARKS.md.",
    )
    p.add_argument(
        "--data",
        type=Path,
        default=None,
        help="real data directory (default: $HORIZON_NAV_DATA or ../shared/data)",
    )
    p.add_argument("--out", type=Path, default=Path("BENCHMARKS.md"), help="report file")
    p.add_argument("--repeats", type=int, default=15, help="timed repetitions per figure")
    p.add_argument(
        "--batch",
        nargs="+",
        type=Path,
        metavar="RESULT.json",
        help="instead of timing the kernels, rewrite the batch-analysis section from these "
        "`horizon-nav batch` results",
    )
    p.add_argument(
        "--filter",
        nargs="+",
        type=Path,
        metavar="RESULT.json",
        help="instead of timing the kernels, rewrite the navigation-filter section from these "
        "`horizon-nav filter-mc` results",
    )
    p.add_argument(
        "--device",
        action="store_true",
        help="instead of timing the kernels, run presses on the sim device (per-stage compute, "
        "idle CPU and memory of the service)",
    )
    p.add_argument(
        "--cold-start",
        action="store_true",
        help="instead of timing the kernels, time a cold compile, a start from the cache and a "
        "fresh clone's first `make demo` (about 5 minutes; needs the package index for uv)",
    )
    p.add_argument(
        "--images",
        action="store_true",
        help="instead of timing the kernels, run the image-pipeline benchmark (rendered "
        "captures located end to end, star ID on rendered fields, extraction accuracy)",
    )
    p.add_argument(
        "--imu",
        action="store_true",
        help="instead of timing the kernels, run the IMU benchmark (sky calibration Monte "
        "Carlo, the attitude chain of the shipped part, stars at the horizon)",
    )
    p.add_argument(
        "--headings",
        action="store_true",
        help="instead of timing the kernels, press rendered images at 60 sites each on the "
        "demo terrain and GLD100, facing away from the Sun and facing the heading advisor's "
        "pick: availability, faults, error and HPL of each (about 20 minutes on 2 cores)",
    )
    p.add_argument(
        "--speed",
        action="store_true",
        help="instead of timing the kernels, time fixes at 90 sites on the shared lunar DEMs "
        "and Big Tujunga: iterations and ms per fix as median / p95 / max, the sweep at its "
        "worst heading (about 10 minutes on 2 cores)",
    )
    p.add_argument(
        "--batch-command",
        action="append",
        default=[],
        metavar="CMD",
        help="command line that made the results (repeat; shown in the section)",
    )


BATCH_EPILOG = """\
example (the paper's set-up, GLD100 118 m, 2,500 runs):
  horizon-nav batch --dem ../shared/data/moon/gld100_taurus_serenitatis_18N30N_24E36E.tif \\
      --region 25 26 30 31 --runs 2500 --solver tdlt --workers 2 \\
      --json tdlt.json --report report/

Each run: a random site in the region, the observer 1.7 m above the DEM, the paper's camera
(1024 x 1024 px, 30 deg) level at a random azimuth; the horizon ray-traced at the true pose
plus pixel noise is the observation; the prior is offset in the true camera frame's x and z.
The fix comes from locate_profile (surface-constrained horizon-profile fit, then the chosen
solver), or with --method paper from the paper's bootstrap of GNC association + solver.
Runs draw from (seed, run index): the same seed gives the same runs for any --workers or
--scheduler. Errors are in the true camera frame (x right, y down, z boresight) and the local
horizontal plane. --report DIR writes the paper's figures and a summary.md.
"""


def _add_batch(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "batch",
        help="the paper's batch analysis: many simulated fixes, statistics and figures",
        formatter_class=_Formatter,
        description="Monte Carlo of the fix pipeline over random sites in a region.",
        epilog=BATCH_EPILOG,
    )
    p.add_argument("--dem", required=True, metavar="PATH", help="truth DEM (observations)")
    p.add_argument(
        "--region",
        nargs=4,
        type=float,
        required=True,
        metavar=("LATMIN", "LATMAX", "LONMIN", "LONMAX"),
        help="sites are drawn uniformly in this box (deg)",
    )
    p.add_argument("--runs", type=int, required=True, metavar="N", help="number of runs")
    p.add_argument(
        "--solver",
        choices=["tdlt", "epnp", "sqpnp"],
        default="tdlt",
        help="final pose solver: tdlt holds the attitude, epnp/sqpnp solve 6 DOF",
    )
    p.add_argument(
        "--method",
        choices=["profile", "paper"],
        default="profile",
        help="profile: our surface-constrained profile fit; paper: the paper's 20 bootstrap "
        "iterations of GNC association + solver (slow, for comparison)",
    )
    p.add_argument(
        "--gnc-residual",
        choices=["point", "normal"],
        default="point",
        help="--method paper: GNC solves on the full pixel distance (the paper's) or only "
        "across the observed horizon curve",
    )
    p.add_argument(
        "--perturb-m",
        type=float,
        default=500.0,
        help="prior offset in camera x and z: uniform +-this (or Gaussian sigma)",
    )
    p.add_argument(
        "--prior",
        choices=["uniform", "gaussian"],
        default="uniform",
        help="distribution of the prior offset",
    )
    p.add_argument(
        "--pixel-noise-px", type=float, default=0.1, help="observed pixel noise, 1 sigma"
    )
    p.add_argument(
        "--attitude-noise-arcsec",
        type=float,
        default=0.0,
        help="attitude error given to the solver, 1 sigma per axis (25 = realistic)",
    )
    p.add_argument(
        "--refine-attitude",
        action="store_true",
        help="profile: also refine the attitude, held to the given one by the attitude noise",
    )
    p.add_argument(
        "--map-dem",
        metavar="PATH",
        help="predict from this DEM instead of --dem (the realistic case)",
    )
    p.add_argument(
        "--observed-points", type=int, default=512, help="observed horizon points across the image"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument(
        "--workers",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="local worker processes (1 = in this process)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="Dask distributed scheduler (tcp://host:port) instead of local workers",
    )
    p.add_argument("--json", required=True, type=Path, metavar="OUT", help="result file")
    p.add_argument("--report", type=Path, metavar="DIR", help="write figures + summary.md here")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_dem_resample(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "dem-resample",
        help="write a coarser copy of a projected DEM (the map of the realistic batch case)",
        formatter_class=_Formatter,
        description=(
            "Block-average a projected DEM to a coarser pixel size in its own CRS, as float32 "
            "metres. Use it as --map-dem of `horizon-nav batch` to predict from a coarser map "
            "than the terrain the observations are traced on."
        ),
        epilog="example:\n  horizon-nav dem-resample --dem "
        "../shared/data/moon/kepler_lola_47m_ortho.tif \\\n"
        "      --pixel-m 118 --out kepler_118m.tif",
    )
    p.add_argument("--dem", required=True, type=Path, metavar="PATH", help="source DEM")
    p.add_argument("--pixel-m", required=True, type=float, help="output pixel size (m)")
    p.add_argument("--out", required=True, type=Path, metavar="OUT.tif", help="output GeoTIFF")


def _add_simulate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "simulate",
        help="render a whole capture (star image, slew + IMU, horizon image) into a bundle",
        formatter_class=_Formatter,
        description=(
            "Simulate one button press at a known truth: the star image (Hipparcos stars at "
            "the true attitude), the slew to the horizon with simulated IMU samples, and the "
            "horizon image ray-traced from the DEM lit by the Sun at that UTC. Writes a capture "
            "bundle (bundle.json, star.png, horizon.png, imu.csv, truth.json). On Earth: "
            "WGS84, refraction (k = 0.13 for the terrain, Saemundsson for stars and Sun), a "
            "bright hazy sky by day with the Sun's disc as the first image, stars and an unlit "
            "landscape against the skyglow by night."
        ),
        epilog="examples:\n  horizon-nav simulate --dem "
        "../shared/data/moon/gld100_taurus_serenitatis_18N30N_24E36E.tif \\\n"
        "      --lat 25.5 --lon 30.5 --azimuth-deg 200 --out capture1\n"
        "  horizon-nav simulate --dem ../shared/data/earth/srtm_bigtujunga30m_utm11.tif \\\n"
        "      --lat 34.32 --lon -118.15 --azimuth-deg 0 --utc 2027-01-01T20:00Z "
        "--imu tactical --gnss-sigma-m 1.5 --out day1\n"
        "Without --utc the first 2027 time with the Sun 20-45 deg up at the site is used.",
    )
    p.add_argument("--dem", required=True, type=Path, metavar="PATH", help="DEM of the site")
    p.add_argument("--lat", required=True, type=float, metavar="DEG", help="true latitude")
    p.add_argument("--lon", required=True, type=float, metavar="DEG", help="true longitude")
    p.add_argument(
        "--azimuth-deg",
        required=True,
        type=float,
        metavar="A",
        help="heading of the horizon image (deg from north; best with the Sun behind)",
    )
    p.add_argument("--utc", metavar="ISO", help="time of the star image, e.g. 2027-01-05T12:00Z")
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.add_argument("--imu", choices=["mems", "tactical"], default="mems", help="IMU model")
    p.add_argument(
        "--uncalibrated",
        action="store_true",
        help="the IMU without its sky calibration (default: calibrated by a simulated "
        "10-image session of the seed's unit, cached; the bundle records it)",
    )
    p.add_argument(
        "--body",
        choices=["moon", "earth"],
        help="the body (default: the one the DEM's CRS names); checked against it",
    )
    p.add_argument(
        "--attitude",
        choices=["auto", "stars", "sun"],
        default="auto",
        help="what the first image is: auto = stars on the Moon; on Earth the Sun "
        "(with gravity) by day, the stars by night (Sun below -12 deg)",
    )
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="new bundle directory")
    p.add_argument("--gnss-sigma-m", type=float, metavar="M",
                   help="also write gnss.json: 1 Hz GNSS fixes at the truth with this 1-sigma "
                   "per horizontal axis (twice it vertically): truth for field-report")  # fmt: skip


def _add_locate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "locate",
        help="solve a capture bundle: stars -> attitude, gyro through the slew, horizon -> fix",
        formatter_class=_Formatter,
        description=(
            "Locate from a capture bundle: star attitude (tetra3rs, database cached once per "
            "FOV), the gyro carried through the slew, the horizon extracted from the image, "
            "then the horizon-profile fit and the chosen solver. Writes result.json into the "
            "bundle. With --json prints {ok, reason, lat_deg, lon_deg, height_m, "
            "position_body_m, covariance_enu_m2, integrity, stages, elapsed_s}. The covariance "
            "counts pixel noise, the attitude chain, the DEM's height error (posting x slope "
            "plus the relief the map lacks round the prior, from its own deviogram and at "
            "most the product's stated error) and the camera's calibration and thermal drift: "
            "the figures used are in stages.solve.error_model. integrity = "
            "{status: ok | ambiguous | fault, hpl_m (the horizontal protection level: the "
            "error stays below it but for integrity_risk, 1e-4), test_statistic, threshold "
            "(the residual chi-square test), hypotheses [{lat_deg, lon_deg, cost, "
            "covariance_enu_m2}]}. A fault is ok false (the horizon does not match the map: "
            "retake); ambiguous is ok true with several places kept (press again facing "
            "another way)."
        ),
    )
    p.add_argument("bundle", type=Path, metavar="DIR", help="capture bundle directory")
    p.add_argument("--dem", required=True, type=Path, metavar="PATH", help="DEM (the map)")
    p.add_argument("--prior-lat", type=float, metavar="DEG", help="prior latitude (else bundle's)")
    p.add_argument("--prior-lon", type=float, metavar="DEG", help="prior longitude")
    p.add_argument("--prior-sigma-m", type=float, default=100.0, help="prior 1-sigma (m)")
    p.add_argument("--solver", choices=["tdlt", "epnp", "sqpnp"], default="tdlt")
    p.add_argument(
        "--body",
        choices=["moon", "earth"],
        help="the body (default: the one the DEM's CRS names); checked against it",
    )
    p.add_argument(
        "--map-sigma-m", type=float, metavar="M",
        help="the map's height error (1 sigma, m) when you know it better than the press "
        "measures it (a survey DTM: about 1); 0 says the map is the ground (only true of a "
        "simulation on its own DEM). Default: the bundle config's solver.map_sigma_m, else "
        "measured from the map's roughness round the prior",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="horizon-nav",
        description=(
            "Horizon Nav: locate yourself on the Moon (or rugged Earth terrain) from the stars "
            "and the horizon. `simulate` renders a button press into a capture bundle, `locate` "
            "solves one from its images; `horizon` predicts a horizon; `batch` is the paper's "
            "Monte Carlo of the fix, `filter-mc` that of the navigation filter; `demo` runs on "
            "built-in terrain; `bench` writes BENCHMARKS.md."
        ),
        formatter_class=_Formatter,
        epilog=EPILOG,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    _add_horizon(sub)
    _add_demo(sub)
    _add_device(sub)
    from horizon_nav.commands import ground

    ground.add_parser(sub, _Formatter)
    _add_bench(sub)
    _add_batch(sub)
    from horizon_nav.commands import filter_mc

    filter_mc.add_parser(sub, _Formatter)
    from horizon_nav.commands import integrity

    integrity.add_parser(sub, _Formatter)
    from horizon_nav.commands import plan

    plan.add_parser(sub, _Formatter)
    from horizon_nav.commands import field_report

    field_report.add_parser(sub, _Formatter)
    from horizon_nav.commands import calibrate as calibrate_cmd
    from horizon_nav.commands import hw as hw_cmd
    from horizon_nav.commands import stars as stars_cmd

    hw_cmd.add_parser(sub, _Formatter)
    calibrate_cmd.add_parser(sub, _Formatter)
    from horizon_nav.commands import calibrate_imu as calibrate_imu_cmd

    calibrate_imu_cmd.add_parser(sub, _Formatter)
    from horizon_nav.commands import warm_up as warm_up_cmd

    warm_up_cmd.add_parser(sub, _Formatter)
    from horizon_nav.commands import soak as soak_cmd

    soak_cmd.add_parser(sub, _Formatter)
    stars_cmd.add_parser(sub, _Formatter)
    _add_dem_resample(sub)
    _add_simulate(sub)
    _add_locate(sub)
    return parser


def _cmd_horizon(args: argparse.Namespace) -> int:
    from horizon_nav.commands import horizon

    req = horizon.HorizonRequest(
        dem_paths=tuple(args.dem or ()),
        lat_deg=args.lat,
        lon_deg=args.lon,
        height_m=args.height_m,
        azimuth_deg=args.azimuth_deg,
        fov_deg=args.fov_deg,
        points=args.points,
        method=args.method,
        max_range_m=args.max_range_m,
    )
    res = horizon.run(req)
    if args.plot:
        horizon.write_plot(res, args.plot)
    if args.json:
        print(json.dumps(horizon.to_json(res)))
    else:
        print(horizon.summary(res))
        if args.plot:
            print(f"plot      {args.plot}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from horizon_nav.commands import demo

    report, out = demo.run(
        out_dir=args.out,
        dem_paths=tuple(args.dem or ()),
        lat_deg=args.lat,
        lon_deg=args.lon,
        zenoh_listen=args.zenoh_listen,
        imu=args.imu,
        imu_calibrated=not args.uncalibrated,
        terrain_plots=not args.no_terrain_plots,
        wait_for_press=args.wait_for_press,
        wait_for_viewer_s=args.wait_for_viewer_s,
        stay_s=args.stay_s,
        deterministic=args.deterministic,
    )
    if args.json:
        print(json.dumps(out))
    else:
        print(report)
    return 0 if out["ok"] else 1


def _cmd_ground(args: argparse.Namespace) -> int:
    from horizon_nav.commands import ground

    return ground.run(args)


def _cmd_device(args: argparse.Namespace) -> int:
    from horizon_nav.appliance.config import load
    from horizon_nav.commands import device

    sets = list(args.set)
    if args.sim and not any(x.startswith("storage.root") for x in sets):
        from horizon_nav.commands.terrain_source import cache_dir

        sets.append(f"storage.root={json.dumps(str(cache_dir() / 'captures'))}")
    config = load(args.config, sets)
    if args.print_config:
        print(config.to_toml(), end="")
        return 0
    if args.self_test:
        report = device.self_test(config, sim=args.sim)
        print(json.dumps(report.to_json()) if args.json else report.table())
        return 0 if report.ok else 1
    return device.run(config, sim=args.sim)


def _cmd_bench(args: argparse.Namespace) -> int:
    from horizon_nav.batch import bench

    if args.images:
        from horizon_nav.batch.bench_images import run_images_section
        from horizon_nav.commands.terrain_source import cache_dir

        text = run_images_section(data_dir=args.data, out=args.out, cache=cache_dir())
    elif args.imu:
        from horizon_nav.batch.bench_imu import run_imu_section

        text = run_imu_section(data_dir=args.data, out=args.out)
    elif args.headings:
        from horizon_nav.batch.bench_headings import run_headings_section

        text = run_headings_section(data_dir=args.data, out=args.out)
    elif args.speed:
        from horizon_nav.batch.bench_speed import run_speed_section

        text = run_speed_section(data_dir=args.data, out=args.out)
    elif args.batch:
        text = bench.run_batch_section(args.batch, out=args.out, commands=args.batch_command)
    elif args.device:
        from horizon_nav.batch.bench_device import run_device_section

        text = run_device_section(out=args.out)
    elif args.cold_start:
        from horizon_nav.batch.bench_cold_start import run_cold_start_section

        text = run_cold_start_section(out=args.out, data_dir=args.data)
    elif args.filter:
        text = bench.run_filter_section(args.filter, out=args.out, commands=args.batch_command)
    else:
        text = bench.run(data_dir=args.data, out=args.out, repeats=args.repeats)
    print(text)
    return 0


def _cmd_batch(args: argparse.Namespace) -> int:
    from horizon_nav.batch.scenario import BatchConfig
    from horizon_nav.commands import batch

    config = BatchConfig(
        dem=str(args.dem),
        region=tuple(args.region),
        runs=args.runs,
        solver=args.solver,
        method=args.method,
        gnc_residual=args.gnc_residual,
        refine_attitude=args.refine_attitude,
        perturb_m=args.perturb_m,
        prior_distribution=args.prior,
        pixel_noise_px=args.pixel_noise_px,
        attitude_noise_arcsec=args.attitude_noise_arcsec,
        map_dem=None if args.map_dem is None else str(args.map_dem),
        seed=args.seed,
        observed_points=args.observed_points,
    )
    result = batch.run(
        config,
        json_out=args.json,
        report_dir=args.report,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.no_progress,
    )
    print(batch.summary_text(result))
    print(f"json              {args.json}")
    if args.report:
        print(f"report            {args.report / 'summary.md'}")
    return 0


def _cmd_filter_mc(args: argparse.Namespace) -> int:
    from horizon_nav.commands import filter_mc

    return filter_mc.run(args)


def _cmd_integrity(args: argparse.Namespace) -> int:
    from horizon_nav.commands import integrity

    return integrity.run(args)


def _cmd_field_report(args: argparse.Namespace) -> int:
    from horizon_nav.commands import field_report

    return field_report.run(args)


def _cmd_dem_resample(args: argparse.Namespace) -> int:
    from horizon_nav.commands import dem_resample

    info = dem_resample.resample(args.dem, args.out, args.pixel_m)
    for k, v in info.items():
        print(f"{k:16s}  {v:.6g}" if isinstance(v, float) else f"{k:16s}  {v}")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from horizon_nav.commands import capture

    info = capture.simulate(
        dem=args.dem,
        lat_deg=args.lat,
        lon_deg=args.lon,
        azimuth_deg=args.azimuth_deg,
        utc=args.utc,
        seed=args.seed,
        imu=args.imu,
        out=args.out,
        body=args.body,
        attitude=None if args.attitude == "auto" else args.attitude,
        gnss_sigma_m=args.gnss_sigma_m,
        calibrated=not args.uncalibrated,
    )
    print(f"bundle   {info['bundle']}\nutc      {info['utc']}\nrendered {info['elapsed_s']:.1f} s")
    sun_az, sun_el = info["sun_azimuth_deg"], info["sun_elevation_deg"]
    print(f"sun      azimuth {sun_az:.1f} deg, {sun_el:.1f} deg up")
    sys.stdout.flush()
    if info["view_to_sun_deg"] < 90.0 and sun_el > 0.0:
        back = (info["sun_azimuth_deg"] + 180.0) % 360.0
        print(
            f"warning: the view is {info['view_to_sun_deg']:.0f} deg from the Sun: the terrain "
            "facing the camera may be unlit and the horizon invisible; "
            f"try --azimuth-deg {back:.0f}",
            file=sys.stderr,
        )
    return 0


def _cmd_locate(args: argparse.Namespace) -> int:
    from horizon_nav.commands import capture
    from horizon_nav.core.integrity.summary import integrity_line

    res = capture.locate(
        bundle_dir=args.bundle,
        dem=args.dem,
        prior_lat_deg=args.prior_lat,
        prior_lon_deg=args.prior_lon,
        prior_sigma_m=args.prior_sigma_m,
        solver=args.solver,
        body=args.body,
        map_sigma_m=args.map_sigma_m,
    )
    if args.json:
        print(json.dumps(res))
    elif res["ok"]:
        t = res["elapsed_s"]
        lat, lon, h = res["lat_deg"], res["lon_deg"], res["height_m"]
        print(f"fix      {lat:.6f} N {lon:.6f} E, height {h:.1f} m")
        if "truth_error_m" in res:
            print(f"truth    {res['truth_error_m']['horizontal']:.2f} m horizontal")
        print("stages   " + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in t.items()))
    else:
        print(f"no fix: {res['reason']}")
    line = integrity_line(res.get("integrity"))
    if line is not None and not args.json:  # the JSON holds it; stdout stays one document
        print(line)
    return 0 if res["ok"] else 1


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    from horizon_nav.appliance.hal.base import HalError
    from horizon_nav.commands import calibrate as calibrate_cmd
    from horizon_nav.commands import calibrate_imu as calibrate_imu_cmd
    from horizon_nav.commands import hw as hw_cmd
    from horizon_nav.commands import plan as plan_cmd
    from horizon_nav.commands import soak as soak_cmd
    from horizon_nav.commands import stars as stars_cmd
    from horizon_nav.commands import warm_up as warm_up_cmd
    from horizon_nav.core.bundle import BundleError
    from horizon_nav.core.camera import CameraModelError
    from horizon_nav.core.dem.errors import DemError
    from horizon_nav.ground.sinks import SinkError

    handlers = {
        "horizon": _cmd_horizon,
        "demo": _cmd_demo,
        "device": _cmd_device,
        "ground": _cmd_ground,
        "bench": _cmd_bench,
        "batch": _cmd_batch,
        "filter-mc": _cmd_filter_mc,
        "integrity": _cmd_integrity,
        "plan": plan_cmd.run,
        "field-report": _cmd_field_report,
        "dem-resample": _cmd_dem_resample,
        "simulate": _cmd_simulate,
        "locate": _cmd_locate,
        "hw": hw_cmd.run,
        "calibrate": calibrate_cmd.run,
        "calibrate-imu": calibrate_imu_cmd.run,
        "warm-up": warm_up_cmd.run,
        "soak": soak_cmd.run,
        "stars": stars_cmd.run,
    }
    try:
        return handlers[args.command](args)
    except (DemError, CameraModelError, BundleError, HalError, SinkError, ValueError,
            OSError) as exc:  # fmt: skip
        print(f"horizon-nav {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
