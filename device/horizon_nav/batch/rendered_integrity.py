"""Does the protection level hold on rendered presses? Error, HPL and NEES of whole presses.

The integrity benchmark (`batch.integrity`) draws its observed horizon from the map's own
geometry plus noise: it cannot see what a rendered image does to the extraction. Here each
run is a press rendered end to end (`sim.scenario.simulate_capture`: star image, the BOM's
MEMS part sky-calibrated and slewed, the horizon image lit by the Sun with its shadows) and
located by `locate_bundle` as `horizon-nav locate` does, from a prior 300 m off (500 m
sigma). Per run (drawn from (seed, index)): a site in the case's box, a time with the Sun
8-45 deg up, a heading within 40 deg of away from the Sun (where the device sends the user).
**The map is the truth** (the terrain the image is rendered from): what is measured is the
extraction, the attitude chain and the fit, not the map's error.

    python -m horizon_nav.batch.rendered_integrity --sites 120 --seed 8 --json out.json

Reports availability (ok or ambiguous), MI (a usable fix farther from the truth than its
HPL), the horizontal NEES of the usable fixes (its mean, and how many exceed the 2-dof 99 %
point 9.21 against the 1 % expected) and the worst error/HPL ratio.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from horizon_nav.batch.bench_headings import CASES, _terrain, draw_lit_site, render_and_locate

PRIOR_OFFSET_M = 300.0
PRIOR_SIGMA_M = 500.0
HEADING_SPREAD_DEG = 40.0  # about away from the Sun
NEES2_99 = 9.21  # chi-square, 2 dof, 99 %


def _site(cfg: dict[str, Any], index: int) -> tuple[float, float, int, float]:
    """(lat, lon, UTC ns, heading deg) of run ``index``."""
    lat, lon, t, obs, sun, rng = draw_lit_site(cfg, index)
    e = obs.R_enu_from_body @ sun
    away = math.degrees(math.atan2(float(e[0]), float(e[1]))) + 180.0
    az = (away + float(rng.uniform(-HEADING_SPREAD_DEG, HEADING_SPREAD_DEG))) % 360.0
    return lat, lon, t, az


def run_one(cfg: dict[str, Any], index: int) -> dict[str, Any]:
    """One rendered press, located: its status, HPL, error and NEES against the truth."""
    from horizon_nav.core.frames import R_enu_from_body_radial

    lat, lon, t, az = _site(cfg, index)
    res, p_true = render_and_locate(_terrain(cfg), lat, lon, t, az, int(cfg["seed"]) * 1000 + index,
                                    PRIOR_OFFSET_M, PRIOR_SIGMA_M)  # fmt: skip
    integ = res.get("integrity") or {}
    out: dict[str, Any] = {"index": index, "lat_deg": lat, "lon_deg": lon, "azimuth_deg": az,
                           "status": integ.get("status") or ("ok" if res["ok"] else "unavailable"),
                           "hpl_m": integ.get("hpl_m"), "reason": res.get("reason"),
                           "error_m": None, "nees2": None}  # fmt: skip
    if res.get("position_body_m") is not None and res.get("covariance_enu_m2") is not None:
        d = (R_enu_from_body_radial(p_true) @ (np.asarray(res["position_body_m"]) - p_true))[:2]
        C = np.asarray(res["covariance_enu_m2"], dtype=np.float64)[:2, :2]
        out["error_m"] = float(np.hypot(d[0], d[1]))
        out["nees2"] = float(d @ np.linalg.solve(C, d))
    return out


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Availability, MI, NEES figures and the error/HPL ratio over the usable fixes."""
    usable = [r for r in records if r["status"] in ("ok", "ambiguous") and r["error_m"] is not None]
    err = np.array([r["error_m"] for r in usable])
    hpl = np.array([r["hpl_m"] if r["hpl_m"] is not None else math.inf for r in usable])
    nees = np.array([r["nees2"] for r in usable])
    if not usable:
        return {"runs": len(records), "usable": 0}
    return {
        "runs": len(records),
        "usable": len(usable),
        "availability": len(usable) / len(records),
        "median_error_m": float(np.median(err)),
        "p90_error_m": float(np.percentile(err, 90)),
        "max_error_m": float(err.max()),
        "median_hpl_m": float(np.median(hpl)),
        "mi": int((err > hpl).sum()),
        "max_error_over_hpl": float(np.max(err / hpl)),
        "nees2_mean": float(nees.mean()),
        "nees2_beyond_99": int((nees > NEES2_99).sum()),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n")[0],
        epilog="The demo terrain needs no data; GLD100 reads HORIZON_NAV_DATA (../shared/data).",
    )
    ap.add_argument(
        "--case",
        choices=["demo", "gld100"],
        default="demo",
        help="demo: the built-in procedural terrain; gld100: GLD100 25-26 N 30-31 E",
    )
    ap.add_argument("--sites", type=int, default=120, help="runs (one press each)")
    ap.add_argument("--seed", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path, metavar="OUT", help="write the records and the summary")
    ap.add_argument("--no-progress", action="store_true")  # fmt: skip
    args = ap.parse_args(argv)
    if args.sites < 1:
        ap.error("--sites must be at least 1")
    if args.workers < 1:
        ap.error("--workers must be at least 1")
    from tqdm import tqdm

    from horizon_nav.batch.bench import _data_dir
    from horizon_nav.batch.parallel import map_runs

    case = CASES[0] if args.case == "demo" else CASES[1]
    dem = None if case.dem is None else str(_data_dir(None) / case.dem)
    if dem is not None and not Path(dem).is_file():
        ap.error(f"{dem} not found: set HORIZON_NAV_DATA to the shared data directory")
    if args.json is not None and not args.json.parent.is_dir():
        ap.error(f"--json {args.json}: there is no directory {args.json.parent}")
    cfg = {"dem": dem, "box": list(case.box), "radius_m": case.radius_m, "seed": args.seed}
    with tqdm(total=args.sites, desc="rendered presses", unit="press",
              disable=args.no_progress or None) as bar:  # fmt: skip
        records = map_runs(run_one, cfg, args.sites, workers=args.workers,
                           progress=lambda k: bar.update(k - bar.n))  # fmt: skip
    summary = summarise(records)
    print(json.dumps(summary))
    if args.json:
        try:
            args.json.write_text(json.dumps({"config": cfg, "summary": summary, "runs": records}))
        except OSError as exc:  # a full disk: the summary printed above is what is left
            print(f"rendered_integrity: could not write {args.json}: {exc}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
