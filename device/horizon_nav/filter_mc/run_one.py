"""One filter Monte Carlo run in a worker: draw a site and its truth trajectory, start the
filter from a perturbed prior, take a fix at every epoch, record the post-update errors.

Every random draw comes from ``numpy.random.default_rng([seed, index])``: a run is the same
whichever worker runs it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.errors import DemError, DemOutsideCoverage
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.ekf import (
    ConstantVelocity,
    EkfInputError,
    NavigationEkf,
    SharedFixError,
    nees,
    surface_update,
)
from horizon_nav.core.frames import R_enu_from_body_radial
from horizon_nav.core.horizon.predict import predict_camera_horizon
from horizon_nav.core.integrity import filter_takes
from horizon_nav.core.locate import LocateFix
from horizon_nav.core.locate_profile import ProfileLocateOptions, locate_profile
from horizon_nav.filter_mc.config import FilterMcConfig
from horizon_nav.filter_mc.realism import FixWorld, fix_world, given_attitude
from horizon_nav.sim.trajectories import (
    TruthEpoch,
    epoch_times,
    landmark_azimuth,
    rotation,
    traverse,
)

F64 = NDArray[np.float64]
ARCSEC = math.pi / (180.0 * 3600.0)
SITE_ATTEMPTS = 20
MIN_POINTS = 16


@dataclass(frozen=True)
class _Fix:
    z: F64 | None  # None: the pipeline gave no fix
    R: F64 | None
    reason: str | None
    elapsed_s: float
    integrity: str | None = None  # the fix's status (`core.integrity`); None: no test ran
    hpl_m: float | None = None
    shared: SharedFixError | None = None  # the part the next fix of this view shares


def draw_trajectory(
    terrain: Terrain, config: FilterMcConfig, rng: np.random.Generator, camera: CameraModel
) -> tuple[float, float, list[TruthEpoch]]:
    """(lat deg, lon deg, epochs) of a site uniform in the region whose whole trajectory stays
    on the DEM with a horizon in view at every epoch."""
    la0, la1, lo0, lo1 = config.region
    times = epoch_times(config.duration_s, config.interval_s)
    for _ in range(SITE_ATTEMPTS):
        lat, lon = float(rng.uniform(la0, la1)), float(rng.uniform(lo0, lo1))
        az0 = float(rng.uniform(0.0, 2.0 * math.pi))
        try:
            if config.scenario == "traverse":
                heading = landmark_azimuth(terrain, math.radians(lat), math.radians(lon))
                epochs = traverse(terrain, math.radians(lat), math.radians(lon),
                                  heading_rad=heading, speed_m_s=config.speed_m_s, times_s=times,
                                  eye_height_m=config.height_above_ground_m)  # fmt: skip
            else:
                epochs = rotation(terrain, math.radians(lat), math.radians(lon),
                                  azimuth0_rad=az0, times_s=times,
                                  eye_height_m=config.height_above_ground_m)  # fmt: skip
        except DemOutsideCoverage:
            continue
        return lat, lon, epochs
    raise DemOutsideCoverage(
        f"no site with DEM heights along the whole {config.scenario} after {SITE_ATTEMPTS} "
        f"draws in region {config.region}; check that the region lies inside the DEM"
    )


def _pipeline_fix(
    w: FixWorld, config: FilterMcConfig, epoch: TruthEpoch, prior_p: F64, prior_cov: F64,
    rng: np.random.Generator,
) -> _Fix:  # fmt: skip
    """Ray-trace the horizon at the true pose, add the noise, locate from the prior: the
    attitude refined within its prior (so that the fix's covariance holds the attitude's
    share of the error), the ambiguity check on (a wrong valley must not claim a small
    covariance)."""
    seen = predict_camera_horizon(
        w.truth, p_cam_body=epoch.p_body, R_cam_from_body=epoch.R_cam_from_body,
        camera=w.seen_by, n_points=config.observed_points, fov_widening=1.0,
    )  # fmt: skip
    uv = seen.image_px[seen.in_image]
    # Draw the noise whatever happens, so later epochs see the same numbers.
    noise = rng.normal(0.0, w.pixel_sigma_px, uv.shape)
    omega = rng.normal(0.0, config.attitude_noise_arcsec * ARCSEC, 3)
    if uv.shape[0] < MIN_POINTS:
        return _Fix(None, None, f"only {uv.shape[0]} horizon points in the image", 0.0)
    att = given_attitude(w, config, epoch.R_cam_from_body, epoch.p_body, omega)
    if isinstance(att, str):
        return _Fix(None, None, f"attitude: {att}", 0.0)
    R_given, fit_options = att
    t0 = time.perf_counter()
    try:
        fix = locate_profile(
            w.chart, camera=w.nominal, uv_observed_px=uv + noise, R_cam_from_body=R_given,
            prior_position_body_m=prior_p,
            prior_covariance_body_m2=prior_cov + np.eye(3) * config.fit_prior_floor_m**2,
            solver=config.solver,  # type: ignore[arg-type]
            options=ProfileLocateOptions(fit=fit_options),
        )  # fmt: skip
    except (ValueError, DemError) as exc:
        return _Fix(None, None, f"error: {exc}", time.perf_counter() - t0)
    elapsed = time.perf_counter() - t0
    if not isinstance(fix, LocateFix):
        status = fix.integrity.status if fix.integrity is not None else None
        return _Fix(None, None, fix.reason, elapsed, integrity=status)
    if fix.covariance_body_m2 is None:
        return _Fix(None, None, "the solver gave no covariance", elapsed)
    integ = fix.integrity
    return _Fix(fix.position_body_m, fix.covariance_body_m2, None, elapsed,
                integrity=integ.status if integ is not None else None,
                hpl_m=integ.hpl_m if integ is not None else None,
                shared=fix.shared_error if config.shared_fix_errors else None)  # fmt: skip


def _gaussian_fix(config: FilterMcConfig, epoch: TruthEpoch, rng: np.random.Generator) -> _Fix:
    """Truth + N(0, R), R diagonal in the true camera frame."""
    R_cam = np.diag(np.square(config.gaussian_sigma_cam_m))
    R = epoch.R_cam_from_body.T @ R_cam @ epoch.R_cam_from_body
    R = 0.5 * (R + R.T)
    z = epoch.p_body + np.linalg.cholesky(R) @ rng.normal(0.0, 1.0, 3)
    return _Fix(z, R, None, 0.0)


def _weigh_fix(ekf: NavigationEkf, t_ns: int, ep: TruthEpoch, fix: _Fix) -> dict[str, Any]:
    """Offer the fix to the filter as the device does (`core.integrity.filter_takes`: an
    ambiguous fix is held, not weighed) and record its fate: ``status`` accepted / rejected /
    reset / held / failed, the fix's own integrity status, HPL and horizontal error."""
    row: dict[str, Any] = {"t_s": ep.t_s, "fix_elapsed_s": _r(fix.elapsed_s, 5),
                           "integrity": fix.integrity,
                           "hpl_m": None if fix.hpl_m is None else _r(fix.hpl_m, 3)}  # fmt: skip
    if fix.z is None or fix.R is None:
        row.update(status="failed", reason=fix.reason, nis=None, fix_error_horizontal_m=None)
        return row
    e_fix = R_enu_from_body_radial(ep.p_body) @ (fix.z - ep.p_body)
    row["fix_error_horizontal_m"] = _r(math.hypot(e_fix[0], e_fix[1]))
    if not filter_takes(fix.integrity):
        row.update(status="held", reason=f"{fix.integrity} fix held from the filter", nis=None)
        return row
    try:
        out = ekf.update_position(t_ns, fix.z, fix.R, fix.shared)
    except EkfInputError as exc:
        row.update(status="failed", reason=f"filter refused the fix: {exc}", nis=None,
                   fix_error_horizontal_m=None)  # fmt: skip
        return row
    status = "reset" if out.reset else ("accepted" if out.accepted else "rejected")
    row.update(status=status, reason=out.reason, nis=_r(out.nis))
    return row


def _initial_covariance(p_body: F64, config: FilterMcConfig) -> tuple[F64, F64]:
    R_enu = R_enu_from_body_radial(p_body)
    s, sv = config.prior_sigma_m, config.prior_vertical_sigma_m
    P_pos = R_enu.T @ np.diag([s * s, s * s, sv * sv]) @ R_enu
    return 0.5 * (P_pos + P_pos.T), np.eye(3) * config.velocity_sigma_m_s**2


def _r(v: float, digits: int = 4) -> float | None:
    return None if not math.isfinite(v) else round(float(v), digits)


def run_one(config_json: dict[str, Any], index: int) -> dict[str, Any]:
    """One run as a JSON record: the site, and per epoch the post-update ENU error and
    sigma, NEES, the fix's outcome (accepted / rejected / reset / failed) and NIS."""
    config = FilterMcConfig.from_json(config_json)
    w = fix_world(config, index)
    rng = np.random.default_rng([config.seed, index])
    try:
        lat, lon, epochs = draw_trajectory(w.truth, config, rng, w.seen_by)
    except DemError as exc:
        return {"index": index, "failed": True, "reason": f"scenario: {exc}", "epochs": []}
    ekf = NavigationEkf(
        ConstantVelocity(config.accel_noise_horizontal, config.accel_noise_vertical),
        gate_probability=config.gate_probability,
    )
    first = epochs[0]
    P_pos, P_vel = _initial_covariance(first.p_body, config)
    p0 = first.p_body + rng.multivariate_normal(np.zeros(3), P_pos)
    v0 = first.v_body + rng.multivariate_normal(np.zeros(3), P_vel)
    ekf.initialize(0, p0, P_pos, v0, P_vel)
    rows: list[dict[str, Any]] = []
    for ep in epochs:
        t_ns = round(ep.t_s * 1e9)
        pred = ekf.predict(t_ns)
        if config.fixes == "pipeline":
            fix = _pipeline_fix(w, config, ep, pred.x[:3], pred.P[:3, :3], rng)
        else:
            fix = _gaussian_fix(config, ep, rng)
        row = _weigh_fix(ekf, t_ns, ep, fix)
        if config.surface_constraint:
            try:
                surface_update(ekf, w.chart, eye_height_m=config.height_above_ground_m,
                               sigma_m=config.surface_sigma_m)  # fmt: skip
            except EkfInputError as exc:
                row["surface"] = str(exc)
        s = ekf.state
        R_enu = R_enu_from_body_radial(ep.p_body)
        e = s.x - np.concatenate((ep.p_body, ep.v_body))
        P_enu = R_enu @ s.P[:3, :3] @ R_enu.T
        row.update(
            error_enu_m=[_r(v) for v in R_enu @ e[:3]],
            sigma_enu_m=[_r(math.sqrt(max(v, 0.0))) for v in np.diag(P_enu)],
            velocity_error_m_s=_r(float(np.linalg.norm(e[3:]))),
            nees=_r(float(nees(e, s.P))),
            nees_position=_r(float(nees(e[:3], s.P[:3, :3]))),
        )
        rows.append(row)
    out: dict[str, Any] = {"index": index, "failed": False, "reason": None, "lat_deg": lat,
                           "lon_deg": lon, "azimuth0_deg": math.degrees(epochs[0].azimuth_rad),
                           "epochs": rows}  # fmt: skip
    if w.chain_rng is not None:  # the run's drawn calibration and noise (realistic fixes)
        out["focal_error_ppm"] = w.info.get("focal_error_ppm")
        out["pixel_sigma_px"] = w.pixel_sigma_px
    if index == 0:
        out["world"] = {k: v for k, v in w.info.items() if k not in ("focal_error_ppm",
                                                                     "pixel_sigma_px")}  # fmt: skip
    return out
