"""``horizon-nav integrity``: the integrity benchmark (protection level against the error, in a
world that is not its own map), as JSON + report. The parser lives here too, to keep cli.py a
table of contents."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

DESCRIPTION = """\
Does a fix's horizontal protection level (HPL) bound its error? Simulate many fixes in a world
that is not the fix's own map and count the misleading ones (MI: a usable fix whose horizontal
error exceeds its HPL).

Realistic by default: every error source the device meets is drawn per run:
  terrain   the truth is the DEM plus the relief it does not hold: fractal relief in waves
            shorter than the DEM's effective resolution, as rough as the DEM's own deviogram
            says (core/dem/roughness.py; at most the product's stated error, GLD100 20 m,
            SRTM 4.3 m, ...: core/dem/accuracy.py), made finer than the DEM's posting over
            the region, and on the Moon small craters below the resolution (--relief
            broadband: the stated error in waves up to ten resolutions long, a stress case);
            the fit's map is the DEM as given
  attitude  the star (or Sun-and-gravity) attitude carried through a 3-5 s slew of 40-70 deg by
            the simulated IMU (--imu); the fit refines it within the prior the device claims
  camera    the horizon is seen through a focal length off by calibration (200 ppm) and
            thermal drift (20 ppm/K over +-50 K Moon, +-30 K Earth); the fit has the nominal one
  pixels    noise of a sigma drawn per run in 0.1-0.3 px; the fit is told that sigma
  prior     the batch's: uniform within +-500 m along the camera's x and z
--ideal is the source paper's set-up instead: truth = map, exact attitude, exact focal length,
0.1 px. The fit knows what the device knows: the map's height error as the device measures it
from the map (core/press_errors.py, the same figure the truth's relief has), the camera's
focal uncertainty and the pixel sigma, not the draws themselves; its covariance, residual
test and HPL come from those (core/integrity)."""

EPILOG = """\
examples:
  # 20 realistic runs on GLD100 (Taurus-Serenitatis), one worker
  horizon-nav integrity --dem ../shared/data/moon/gld100_taurus_serenitatis_18N30N_24E36E.tif \\
      --region 25 26 30 31 --runs 20 --workers 1 --json integ.json --report integ_report
  # the same runs in the paper's ideal set-up
  horizon-nav integrity --dem GLD100.tif --region 25 26 30 31 --runs 20 --ideal --json ideal.json
  # Earth by day: SRTM, attitude from the Sun and gravity, a tactical IMU
  horizon-nav integrity --dem ../shared/data/earth/srtm_bigtujunga30m_utm11.tif --body earth \\
      --region 34.27 34.37 -118.28 -118.02 --attitude sun --imu tactical --runs 40 --json sun.json

Status of a run: ok (one fix, its residuals pass), ambiguous (several hypotheses, the HPL holds
them all), fault (the fit's integrity test refused the fix), unavailable (no fix at all: the
fit or its solve failed, the attitude chain failed, e.g. the Sun too far from the measured
vertical, or no site with a horizon). AVAILABILITY = (ok + ambiguous) / runs. Until the fit
reports its own integrity, every fix is "ok" with HPL = sqrt(largest eigenvalue of its 2x2
east/north covariance) x sqrt(-2 ln 1e-4) (integrity_source "covariance-only").

The first press faces the heading the device suggests, as shipped (--heading drawn: wherever
the stars were): from the prior, the best predicted fix among the headings whose horizon is
far enough for the map, clear of the run's Sun (drawn 8-45 deg up; nothing is rendered) and,
on the Moon, with the crests in view lit. After a fault that facing elsewhere can cure (fault
"near_horizon" or "residual") the user presses again at the same site facing the heading
the device then suggests, with a new star image and slew (--no-retry: first presses only).

OUT holds {"config", "summary": {"runs", "availability", "mi_count", "ambiguous_fraction",
"fault_fraction", "median_horizontal_m", "p95_horizontal_m", "median_hpl_m", "nees2_mean",
"nees2_bounds": [lo, hi], "faults": {KIND: {"count", "withheld_median_m", "withheld_p90_m"}},
"after_retry": {"retried", "availability", "mi_count", ...}, ...}, "runs": [...]}: the
figures over the first presses (mi_count counts the retries' too), "after_retry" the same over
each run's last press; errors and HPL over the usable fixes; nees2 is
the horizontal (east, north) NEES of the reported covariance, its bounds the chi-square 95 %
bounds of a mean over that many runs (2 dof). Each run: index, lat/lon, azimuth, error_en_m,
horizontal_error_m, covariance_en_m2, nees2, status, hpl_m, test_statistic, threshold,
n_hypotheses, integrity_source, mi, fault (residual | attitude | near_horizon | outside_prior),
withheld_error_m (a fault: how far off the refused fix was), attitude_error_arcsec,
focal_error_ppm, pixel_sigma_px, elapsed_s, reason, and retry (the second press's record).
A run is drawn from (seed, index) alone: the same for any --workers.
--report DIR draws the Stanford diagram (error against HPL), availability against the alert
limit and the ablation (min(N, 200) runs again with the error sources switched on one after
another: pixels only, + attitude chain, + focal length, + DEM relief)."""


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser], formatter: Any) -> None:
    p = sub.add_parser(
        "integrity",
        help="integrity benchmark: protection level vs error, MI, "
        "availability (realistic by default)",
        formatter_class=formatter,
        description=DESCRIPTION,
        epilog=EPILOG,
    )
    p.add_argument(
        "--dem",
        required=True,
        type=Path,
        metavar="PATH",
        help="the DEM: the fit's map, and the truth's base (plus relief)",
    )
    p.add_argument(
        "--region",
        required=True,
        nargs=4,
        type=float,
        metavar=("LATMIN", "LATMAX", "LONMIN", "LONMAX"),
        help="sites uniform in this box (deg); must lie inside the DEM",
    )
    p.add_argument("--runs", required=True, type=int, metavar="N", help="Monte Carlo runs")
    p.add_argument(
        "--body",
        choices=["moon", "earth"],
        help="the DEM's body (None: the DEM's own; given, it must match)",
    )
    p.add_argument(
        "--truth-dem",
        type=Path,
        metavar="PATH",
        help="the truth terrain as given, instead of the DEM plus relief",
    )
    p.add_argument(
        "--map-dem",
        type=Path,
        metavar="PATH",
        help="the fit's map instead of --dem (the truth stays --dem plus relief)",
    )
    p.add_argument(
        "--imu",
        choices=["mems", "tactical"],
        default="mems",
        help="IMU profile of the slew: mems = the BOM's TDK ICM-42688-P, tactical = "
        "LN-200S class (core/imu/errors.py)",
    )
    p.add_argument(
        "--attitude",
        choices=["stars", "sun"],
        default="stars",
        help="the first image's attitude: a star fit, or (Earth by day) the Sun's disc "
        "and gravity, whose tilt error is the IMU's accelerometer bias",
    )
    p.add_argument(
        "--ideal",
        action="store_true",
        help="the paper's set-up: truth = map, exact attitude and focal, 0.1 px",
    )
    p.add_argument(
        "--dem-product",
        metavar="NAME",
        help="the DEM product whose effective resolution and stated accuracy bound the relief "
        "(gld100, lola, srtm, cop30, procedural; None: guessed from the file name and tags)",
    )
    p.add_argument(
        "--relief",
        choices=["sub-resolution", "broadband", "none"],
        default="sub-resolution",
        help="the truth's relief (core/dem/relief.py): sub-resolution = the waves shorter than "
        "the DEM's effective resolution, as rough as the DEM's own deviogram implies (at most "
        "the product's stated accuracy); broadband = the product's stated accuracy spread "
        "into waves up to ten resolutions long (a stress case: stereo artefacts); none = the "
        "truth is the map (every other source realistic; the set-up says 'map = truth': a "
        "procedural map such as the demo's, which has no roughness to measure)",
    )
    p.add_argument(
        "--no-retry",
        action="store_true",
        help="first presses only: no second press after a fault the device's guidance can "
        "cure (a near horizon, residuals the map cannot explain: the user faces the heading "
        "the device suggests, the best predicted fix among headings whose horizon is far "
        "enough for the map, and presses again)",
    )
    p.add_argument(
        "--heading",
        choices=["drawn", "advised"],
        default="advised",
        help="the first press's heading: advised (the heading the device suggests from its "
        "prior, as shipped: far enough for the map, clear of the run's Sun, its crests lit; "
        "the rule of the second press) or drawn (uniform: wherever the stars were; --ideal "
        "always draws)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (the world and every run)")
    p.add_argument(
        "--workers",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="local worker processes (1 = in this process)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="Dask scheduler (tcp://host:port) instead of local workers",
    )
    p.add_argument("--json", required=True, type=Path, metavar="OUT", help="result file")
    p.add_argument(
        "--report",
        type=Path,
        metavar="DIR",
        help="write the Stanford diagram, availability, ablation + summary.md here",
    )
    p.add_argument(
        "--max-range-m",
        type=float,
        default=150_000.0,
        help="horizon search range (smaller loads less terrain)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--fresh",
        action="store_true",
        help="discard the runs an earlier, stopped run of this command kept in OUT.runs.jsonl "
        "(by default they are reused and only the missing runs are made; more --runs than "
        "before adds runs to the same set)",
    )


def _check_inputs(args: argparse.Namespace) -> str:
    """Files exist, the region lies inside the DEM, the body matches; returns the body."""
    from horizon_nav.core.dem.io import open_dem

    for flag, path in (
        ("--dem", args.dem),
        ("--truth-dem", args.truth_dem),
        ("--map-dem", args.map_dem),
    ):
        if path is not None and not Path(path).is_file():
            raise FileNotFoundError(f"{flag} {path}: no such file")
    if args.runs < 1:
        raise ValueError(f"--runs must be >= 1, got {args.runs}")
    la0, la1, lo0, lo1 = args.region
    with open_dem(args.dem) as src:
        body = src.body.name.lower()
        c = src.coverage
        corners = [(la, lo) for la in (la0, la1) for lo in (lo0, lo1)]
        outside = [
            f"{la:g} {lo:g}"
            for la, lo in [*corners, (0.5 * (la0 + la1), 0.5 * (lo0 + lo1))]
            if not src.contains(la, lo)
        ]
    if outside:
        raise ValueError(
            f"--region {la0:g} {la1:g} {lo0:g} {lo1:g} is not inside {args.dem.name} (covers "
            f"lat {c.lat_south_deg:.4f}..{c.lat_north_deg:.4f}, lon {c.lon_west_deg:.4f}.."
            f"{c.lon_east_deg:.4f}; outside: {', '.join(outside)}): choose a region inside it"
        )
    if args.body is not None and args.body != body:
        raise ValueError(f"--body {args.body} but {args.dem.name} is a DEM of the {body}")
    if body not in ("moon", "earth"):
        raise ValueError(f"{args.dem.name} is a DEM of {body}: the benchmark knows moon, earth")
    return body


def config_from_args(args: argparse.Namespace) -> Any:
    from horizon_nav.batch.integrity import IntegrityConfig

    body = _check_inputs(args)
    cfg = IntegrityConfig(
        dem=str(args.dem),
        region=tuple(args.region),
        runs=args.runs,
        body=body,  # type: ignore[arg-type]
        truth_dem=None if args.truth_dem is None else str(args.truth_dem),
        map_dem=None if args.map_dem is None else str(args.map_dem),
        imu=args.imu,
        attitude=args.attitude,
        seed=args.seed,
        dem_product=args.dem_product,
        relief_band="sub-resolution" if args.relief == "none" else args.relief,
        relief=args.relief != "none",
        stage="realistic" if args.relief != "none" else "realistic, map = truth",
        max_range_m=args.max_range_m,
        retry=not args.no_retry,
        heading=args.heading,
    )
    return cfg.as_ideal() if args.ideal else cfg


def run(args: argparse.Namespace) -> int:
    from horizon_nav.batch.bench import _commit
    from horizon_nav.batch.integrity import run_ablation, run_integrity
    from horizon_nav.commands.batch import _check_writable, write_json_atomic

    config = config_from_args(args)
    _check_writable(args.json)
    if args.report is not None:
        args.report.mkdir(parents=True, exist_ok=True)
    kw = {"workers": args.workers, "scheduler": args.scheduler}
    checkpoint = _checkpoint(args, config)
    result = _with_bar(
        args,
        config.runs,
        f"integrity {config.stage}",
        lambda tick: run_integrity(config, progress=tick, checkpoint=checkpoint, **kw),
    )
    result["config"]["commit"] = _commit()
    if args.report is not None and config.relief:  # the ablation ends with the relief on
        n = min(config.runs, 200)
        reuse = result if config.stage == "realistic" else None
        result["ablation"] = _with_bar(
            args,
            4 * n,
            "ablation",
            lambda tick: run_ablation(config, runs=n, reuse=reuse, progress=_offset(tick, n), **kw),
        )
    write_json_atomic(args.json, result)
    checkpoint.remove()
    print(summary_text(result))
    print(f"json              {args.json}")
    if args.report is not None:
        from horizon_nav.batch.integrity_report import write_report

        write_report(result, args.report)
        print(f"report            {args.report / 'summary.md'}")
    return 0


def _checkpoint(args: argparse.Namespace, config: Any) -> Any:
    """The run checkpoint beside ``--json`` (`batch.checkpoint`): a stopped run set goes on
    where it stopped when the same command runs again; ``--fresh`` discards it."""
    from horizon_nav.batch.checkpoint import RunCheckpoint, checkpoint_path

    path = checkpoint_path(args.json)
    if args.fresh:
        path.unlink(missing_ok=True)
    cp = RunCheckpoint(path, config.to_json())
    done = sum(1 for i in cp.load() if i < config.runs)
    if done:
        print(f"resuming: {done} of {config.runs} runs already done in {path} (--fresh to "
              "start again)", file=sys.stderr)  # fmt: skip
    return cp


def _offset(tick: Any, n: int) -> Any:
    """A progress callback over several run sets of ``n``: counts on from the last set."""
    state = {"base": 0, "last": 0}

    def cb(done: int) -> None:
        if done < state["last"]:
            state["base"] += n
        state["last"] = done
        tick(state["base"] + done)

    return cb


def _with_bar(args: argparse.Namespace, total: int, desc: str, fn: Any) -> Any:
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=total, unit="run", desc=desc, file=sys.stderr)

    def tick(done: int) -> None:
        if bar is not None:
            bar.n = done
            bar.refresh()

    try:
        return fn(tick)
    finally:
        if bar is not None:
            bar.close()


def summary_text(result: dict[str, Any]) -> str:
    from horizon_nav.batch.integrity import attitude_label

    s, c = result["summary"], result["config"]

    def m(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.3g} m"

    lo, hi = s["nees2_bounds"]
    bounds = "n/a" if lo is None else f"{lo:.2f}-{hi:.2f}"
    nees = "n/a" if s["nees2_mean"] is None else f"{s['nees2_mean']:.3g}"
    pct = {k: f"{100 * s[k + '_fraction']:.1f} %" for k in ("ambiguous", "fault", "unavailable")}
    sources = ", ".join(s["integrity_sources"])
    return "\n".join(
        [
            f"set-up            {c['stage']} ({c['body']}, {attitude_label(c)}, "
            f"heading {c.get('heading', 'drawn')})",
            f"runs              {s['runs']}: availability {100 * s['availability']:.1f} %, "
            f"ambiguous {pct['ambiguous']}, fault {pct['fault']}, "
            f"unavailable {pct['unavailable']}",
            f"misleading (MI)   {s['mi_count']} (error > HPL, {sources})",
            f"horizontal error  median {m(s['median_horizontal_m'])}, "
            f"p95 {m(s['p95_horizontal_m'])}",
            f"HPL               median {m(s['median_hpl_m'])}",
            f"NEES (2 dof)      mean {nees} (95 % bounds {bounds})",
            f"time per run      median {s['median_elapsed_s']:.3g} s",
            *_fault_lines(s),
        ]
    )


def _fault_lines(s: dict[str, Any]) -> list[str]:
    """The faults by kind, and the figures after the guided second press."""
    lines = []
    for kind, f in (s.get("faults") or {}).items():
        w = f.get("withheld_median_m")
        where = "" if w is None else f" (the refused fix {w:.3g} m off, median)"
        lines.append(f"fault {kind:<12} {f['count']}{where}")
    for name, f in (s.get("by_true_skyline") or {}).items():
        med = f.get("median_horizontal_m")
        lines.append(f"true skyline {name:<4} {f['runs']} runs: availability "
                     f"{100 * f['availability']:.1f} %, MI {f['mi_count']}, median "
                     f"{'n/a' if med is None else f'{med:.3g} m'}")  # fmt: skip
    a = s.get("after_retry") or {}
    if a.get("retried"):
        med = a.get("median_horizontal_m")
        lines.append(f"after the retry   {a['retried']} pressed again facing the suggested "
                     f"heading: availability {100 * a['availability']:.1f} %, MI "
                     f"{a['mi_count']}, median "
                     f"{'n/a' if med is None else f'{med:.3g} m'}")  # fmt: skip
    return lines
