"""Is the fix's covariance honest about the attitude chain? A small Monte Carlo.

Each run draws a batch scenario (`batch.scenario.draw_scenario`: site, level horizon view,
ray-traced observed horizon with pixel noise, the prior; no images rendered), then the
attitude chain's error: a star attitude error from a typical Wahba covariance, a slew from the
star pointing to the horizon (`sim.imu.SlewTrajectory`: a pitch down and a turn in azimuth)
measured by the simulated IMU (`sim.imu.simulate_imu`, the chosen profile, a 2 s still
window first), plus what the simulator does not draw: the gyro's misalignment and the
camera-to-IMU mount error, from `core.imu.errors`. The pipeline's steps follow
(`estimate_gyro_bias`, `integrate_gyro`, `propagate_camera_attitude`), and the position is fitted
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
from numpy.typing import NDArray

from horizon_nav.batch.run_one import terrains
from horizon_nav.batch.scenario import BatchConfig, draw_scenario
from horizon_nav.core.attitude_prior import ARCSEC, slew_attitude_prior
from horizon_nav.core.camera import paper_camera
from horizon_nav.core.dem.errors import DemError
from horizon_nav.core.ekf.consistency import chi2_mean_bounds
from horizon_nav.core.frames import R_enu_from_body_radial
from horizon_nav.core.imu import (
    Slew,
    SlewOptions,
    estimate_gyro_bias,
    integrate_gyro,
    propagate_camera_attitude,
)
from horizon_nav.core.imu.errors import GYRO_PROFILES
from horizon_nav.core.locate import LocateFix
from horizon_nav.core.locate_bundle import attitude_fit_options
from horizon_nav.core.locate_profile import ProfileLocateOptions, locate_profile
from horizon_nav.core.pnp import so3_exp
from horizon_nav.core.profile_fit import ProfileFitOptions
from horizon_nav.sim.imu import PROFILES, SlewTrajectory, simulate_imu

F64 = NDArray[np.float64]
R_IMU_FROM_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
STAR_SIGMA_ARCSEC = (5.0, 5.0, 40.0)  # a typical Wahba fit: pointing 5", roll 40"
RATE_HZ = 200.0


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
    fig = GYRO_PROFILES[options.imu]
    model = PROFILES[options.imu]
    records: list[dict[str, Any]] = []
    failed = 0
    for i in range(config.runs):
        try:
            sc = draw_scenario(truth, config, i, cam)
        except DemError:
            failed += 1
            continue
        rng = np.random.default_rng([config.seed, i, 99])
        # the chain's truth: slew (IMU axes) and mount; the star camera from the horizon one
        pitch = math.radians(rng.uniform(*options.pitch_deg))
        turn = math.radians(rng.uniform(-options.turn_deg, options.turn_deg))
        traj = SlewTrajectory(axis1=(0.0, 1.0, 0.0), angle1_rad=pitch, axis2=(0.0, 0.0, 1.0),
                              angle2_rad=turn, duration_s=options.slew_s, start_s=2.5)  # fmt: skip
        mu = rng.normal(0.0, fig.mount_sigma_rad, 3)
        R_ic_true = R_IMU_FROM_CAM @ so3_exp(mu)
        t_star_s, t_hor_s = 2.0, 2.5 + options.slew_s + 0.5
        S_true = traj.R_imu0_from_imu(t_hor_s) @ traj.R_imu0_from_imu(t_star_s).T
        R_cam0_true = R_ic_true.T @ S_true @ R_ic_true @ sc.R_true
        C0 = np.diag(np.square(np.asarray(STAR_SIGMA_ARCSEC) * ARCSEC))
        R_cam0 = so3_exp(rng.multivariate_normal(np.zeros(3), C0)) @ R_cam0_true
        up_imu0 = R_ic_true @ R_cam0_true @ (sc.p_true_body / np.linalg.norm(sc.p_true_body))
        imu = simulate_imu(traj, t0_ns=0, duration_s=t_hor_s + 0.5, rate_hz=RATE_HZ, model=model,
                           up_imu0=up_imu0, gravity_m_s2=1.62, rng=rng)  # fmt: skip
        D = np.zeros((3, 3))
        D[~np.eye(3, dtype=bool)] = rng.normal(0.0, fig.misalignment_rad, 6)
        imu = type(imu).from_arrays(imu.t_ns, imu.gyro_rad_s @ (np.eye(3) + D).T, imu.accel_m_s2)
        t_star, t_hor = int(t_star_s * 1e9), int(t_hor_s * 1e9)
        still = estimate_gyro_bias(imu, 0, t_star)
        b = still.bias_rad_s if still.still else np.zeros(3)
        slew = integrate_gyro(
            imu, t_star, t_hor, SlewOptions(bias_rad_s=(float(b[0]), float(b[1]), float(b[2])))
        )
        if not isinstance(slew, Slew):
            failed += 1
            continue
        R_given = propagate_camera_attitude(R_cam0, slew, R_IMU_FROM_CAM)
        prior = slew_attitude_prior(
            initial_covariance_rad2=C0, initial_source="drawn star error", slew=slew,
            R_cam1_from_cam0=R_given @ R_cam0.T, R_imu_from_cam=R_IMU_FROM_CAM, figures=fig,
            figures_source=options.imu, bias_sigma_rad_s=still.sigma_rad_s if still.still else None,
            bias_age_s=0.5 * t_hor_s,
        )  # fmt: skip
        from scipy.spatial.transform import Rotation

        omega = Rotation.from_matrix(sc.R_true @ R_given.T).as_rotvec()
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
