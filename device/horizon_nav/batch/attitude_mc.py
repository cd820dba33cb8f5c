"""Is the fix's covariance honest about the attitude chain? A small Monte Carlo.

Each run draws a batch scenario (`batch.scenario.draw_scenario`: site, level horizon view,
ray-traced observed horizon with pixel noise, the prior; no images rendered), then the
attitude chain's error: a star attitude error from a typical Wahba covariance, a slew from the
star pointing to the horizon (`sim.imu.SlewTrajectory`: a pitch down and a turn in azimuth)
measured by the simulated IMU (`sim.imu.simulate_imu`, the chosen profile, a 2 s still
window first), plus what the simulator does not draw: the gyro's misalignment and the
camera-to-IMU mount error, from `core.imu.errors`. The pipeline's steps follow
(`estimate_gyro_bias`, `integrate_gyro`, `propagate_camera_attitude`); the draw is
`batch.attitude_chain.draw_attitude_chain`, shared with the integrity benchmark (a fixed 3 s
slew here). The position is fitted
twice from the same observations: with the old fixed 30" isotropic attitude prior ("before")
and as `locate_bundle` now does, within the chain's own covariance (`core.attitude_prior`,
`locate_bundle.attitude_fit_options`: "after").

The horizontal NEES (east, north) of each fix against its reported covariance, averaged over
the runs, is compared with the chi-square 95 % bounds of that mean (2 degrees of freedom).

    uv run python -m horizon_nav.batch.attitude_mc --dem GLD100.tif --runs 150
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from horizon_nav.batch.attitude_chain import ChainOptions, draw_attitude_chain
from horizon_nav.batch.run_one import terrains
from horizon_nav.batch.scenario import BatchConfig, draw_scenario
from horizon_nav.core.attitude_prior import ARCSEC
from horizon_nav.core.camera import paper_camera
from horizon_nav.core.dem.errors import DemError
from horizon_nav.core.ekf.consistency import chi2_mean_bounds
from horizon_nav.core.frames import R_enu_from_body_radial
from horizon_nav.core.imu.errors import GYRO_PROFILES
from horizon_nav.core.locate import LocateFix
from horizon_nav.core.locate_bundle import attitude_fit_options
from horizon_nav.core.locate_profile import ProfileLocateOptions, locate_profile
from horizon_nav.core.profile_fit import ProfileFitOptions


@dataclass(frozen=True)
class AttitudeMcOptions:
    """``imu`` profile (mems | tactical); ``slew_s`` the slew's duration; ``pitch_deg`` the
    range of the pitch from the stars down to the horizon, ``turn_deg`` of the azimuth turn
    (uniform, either sign); ``old_sigma_arcsec`` the fixed prior of before (30")."""

    imu: str = "mems"
    slew_s: float = 3.0
    pitch_deg: tuple[float, float] = (40.0, 70.0)
    turn_deg: float = 60.0
    old_sigma_arcsec: float = 30.0


def run_attitude_mc(config: BatchConfig, options: AttitudeMcOptions = AttitudeMcOptions()
                    ) -> dict[str, Any]:  # fmt: skip
    """``{"before": {...}, "after": {...}, "bounds": [lo, hi], "runs": [...]}``: mean NEES and
    counts of each; runs whose fit failed (either way) are left out and counted."""
    truth, chart = terrains(config)
    cam = paper_camera()
    chain_options = ChainOptions(
        imu=options.imu,
        slew_s=(options.slew_s, options.slew_s),
        pitch_deg=options.pitch_deg,
        turn_deg=options.turn_deg,
    )
    records: list[dict[str, Any]] = []
    failed = 0
    for i in range(config.runs):
        try:
            sc = draw_scenario(truth, config, i, cam)
        except DemError:
            failed += 1
            continue
        rng = np.random.default_rng([config.seed, i, 99])
        chain = draw_attitude_chain(sc.R_true, sc.p_true_body, rng, chain_options, cam)
        if isinstance(chain, str):
            failed += 1
            continue
        R_given, prior, omega = chain.R_given, chain.prior, chain.omega_rad
        rec: dict[str, Any] = {
            "index": i,
            "attitude_error_arcsec": (omega / ARCSEC).tolist(),
            "prior_sigma_arcsec": (prior.sigma_rad / ARCSEC).tolist(),
            "prior_nees": float(omega @ np.linalg.solve(prior.covariance_rad2, omega)),
        }
        fits = {
            "before": ProfileFitOptions(attitude_sigma_rad=options.old_sigma_arcsec * ARCSEC),
            "after": attitude_fit_options(prior),
        }
        ok = True
        for name, fo in fits.items():
            fix = locate_profile(
                chart, camera=cam, uv_observed_px=sc.uv_observed_px, R_cam_from_body=R_given,
                prior_position_body_m=sc.prior_body,
                prior_covariance_body_m2=sc.prior_covariance_body_m2,
                options=ProfileLocateOptions(fit=fo),
            )  # fmt: skip
            if not isinstance(fix, LocateFix) or fix.covariance_enu_m2 is None:
                ok = False
                break
            e = R_enu_from_body_radial(sc.p_true_body) @ (fix.position_body_m - sc.p_true_body)
            P = fix.covariance_enu_m2[:2, :2]
            rec[name] = {
                "error_en_m": e[:2].tolist(),
                "sigma_en_m": np.sqrt(np.diag(P)).tolist(),
                "nees": float(e[:2] @ np.linalg.solve(P, e[:2])),
            }
        if not ok:
            failed += 1
            continue
        records.append(rec)
    n = len(records)
    lo, hi = chi2_mean_bounds(2, n) if n else (math.nan, math.nan)
    out: dict[str, Any] = {"runs": n, "failed": failed, "bounds": [lo, hi],
                           "imu": options.imu}  # fmt: skip
    for name in ("before", "after"):
        v = np.array([r[name]["nees"] for r in records])
        out[name] = {
            "mean_nees": float(v.mean()) if n else math.nan,
            "within_bounds": bool(lo <= v.mean() <= hi) if n else False,
            "beyond_3_sigma": int(np.count_nonzero(v > 11.83)),  # chi2(2) 99.73 %
            "median_error_m": float(np.median([math.hypot(*r[name]["error_en_m"])
                                               for r in records])) if n else math.nan,
        }  # fmt: skip
    out["prior_mean_nees"] = float(np.mean([r["prior_nees"] for r in records])) if n else math.nan
    out["records"] = records
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dem", required=True)
    ap.add_argument("--region", nargs=4, type=float, default=(25.4, 25.6, 30.4, 30.6))
    ap.add_argument("--runs", type=int, default=150)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--imu", default="mems", choices=sorted(GYRO_PROFILES))
    ap.add_argument("--records", action="store_true", help="print every run too")
    a = ap.parse_args(argv)
    cfg = BatchConfig(dem=a.dem, region=tuple(a.region), runs=a.runs, seed=a.seed,
                      max_range_m=40_000.0, observed_points=256, perturb_m=200.0)  # fmt: skip
    out = run_attitude_mc(cfg, AttitudeMcOptions(imu=a.imu))
    if not a.records:
        out.pop("records")
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
