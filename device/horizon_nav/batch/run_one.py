"""Execute one batch run in a worker: draw the scenario, locate, measure the errors.

Terrain is loaded once per worker process and kept (`_terrains`): a worker runs hundreds of
runs on the same region.
"""

from __future__ import annotations

import functools
import math
import time
from typing import Any

import numpy as np

from horizon_nav.batch.scenario import BatchConfig, Scenario, draw_scenario
from horizon_nav.core.associate import GncOptions, associate_gnc
from horizon_nav.core.camera import CameraModel, paper_camera
from horizon_nav.core.dem.errors import DemError
from horizon_nav.core.dem.site import load_site_terrain
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_enu_from_body_radial
from horizon_nav.core.locate import LocateFailed, LocateFix, LocateOptions, locate
from horizon_nav.core.locate_profile import ProfileLocateOptions, locate_profile
from horizon_nav.core.pnp import Pose
from horizon_nav.core.profile_fit import ProfileFitOptions

_terrains: dict[tuple[str, str | None, tuple[float, ...], float], tuple[Terrain, Terrain]] = {}


def region_radius_m(
    region: tuple[float, float, float, float], max_range_m: float, body_radius_m: float
) -> float:
    """Radius around the region's centre that holds every site's horizon out to max range."""
    la0, la1, lo0, lo1 = region
    lat_c, lon_c = math.radians(0.5 * (la0 + la1)), math.radians(0.5 * (lo0 + lo1))
    worst = 0.0
    for la in (la0, la1):
        for lo in (lo0, lo1):
            a, b = math.radians(la), math.radians(lo)
            c = math.sin(a) * math.sin(lat_c) + math.cos(a) * math.cos(lat_c) * math.cos(b - lon_c)
            worst = max(worst, math.acos(max(-1.0, min(1.0, c))))
    return worst * body_radius_m + max_range_m * 1.02 + 1000.0


def region_terrains(
    dem: str, map_dem: str | None, region: tuple[float, float, float, float], max_range_m: float
) -> tuple[Terrain, Terrain]:
    """(truth, map) terrain of a region, cached per process (the map is the truth unless a
    separate ``map_dem`` is given)."""
    key = (dem, map_dem, tuple(region), max_range_m)
    if key not in _terrains:
        from horizon_nav.core.dem.io import open_dem

        la0, la1, lo0, lo1 = region
        lat_c, lon_c = 0.5 * (la0 + la1), 0.5 * (lo0 + lo1)
        with open_dem(dem) as src:
            radius = region_radius_m(region, max_range_m, src.body.mean_radius_m)
        truth = load_site_terrain([dem], lat_deg=lat_c, lon_deg=lon_c, radius_m=radius)
        chart = truth
        if map_dem:
            chart = load_site_terrain([map_dem], lat_deg=lat_c, lon_deg=lon_c, radius_m=radius)
        _terrains[key] = (truth, chart)
    return _terrains[key]


def terrains(config: BatchConfig) -> tuple[Terrain, Terrain]:
    """(truth, map) terrain of the batch's region, cached per process."""
    return region_terrains(config.dem, config.map_dem, config.region, config.max_range_m)


def run_one(config_json: dict[str, Any], index: int) -> dict[str, Any]:
    """One run as the JSON record of the CLI contract (plus ``iterations`` and timings)."""
    config = BatchConfig(**{**config_json, "region": tuple(config_json["region"])})
    truth, chart = terrains(config)
    camera = paper_camera()
    try:
        sc = draw_scenario(truth, config, index, camera)
    except DemError as exc:
        return _failed_record(index, None, f"scenario: {exc}", 0.0)
    t0 = time.perf_counter()
    try:
        fix = _locate(chart, camera, sc, config)
    except (ValueError, DemError) as exc:
        return _failed_record(index, sc, f"error: {exc}", time.perf_counter() - t0)
    elapsed = time.perf_counter() - t0
    if not isinstance(fix, LocateFix):
        rec = _failed_record(index, sc, fix.reason, elapsed)
        rec["iterations"] = fix.iterations
        return rec
    return _record(sc, fix, elapsed, six_dof=config.solver != "tdlt")


def _locate(
    chart: Terrain, camera: CameraModel, sc: Scenario, config: BatchConfig
) -> LocateFix | LocateFailed:
    """Our method (``profile``) or the paper's bootstrap with GNC association (``paper``)."""
    if config.method == "profile":
        return locate_profile(
            chart,
            camera=camera,
            uv_observed_px=sc.uv_observed_px,
            R_cam_from_body=sc.R_given,
            prior_position_body_m=sc.prior_body,
            prior_covariance_body_m2=sc.prior_covariance_body_m2,
            solver=config.solver,
            options=ProfileLocateOptions(
                fit=ProfileFitOptions(
                    pixel_sigma_px=max(config.pixel_noise_px, 0.01),
                    # refine the attitude within its noise (when asked and perturbed)
                    attitude_sigma_rad=(config.attitude_noise_arcsec * math.pi / 648000.0)
                    if config.refine_attitude and config.attitude_noise_arcsec > 0
                    else None,
                )
            ),
            timer=time.perf_counter,
        )
    # The paper's trust region: a covariance over the step in camera axes, (3, 3) for TDLT,
    # (6, 6) [rotation, translation] for the 6-DOF solvers.
    cov_cam = sc.R_given @ sc.prior_covariance_body_m2 @ sc.R_given.T
    cov_cam = 0.5 * (cov_cam + cov_cam.T)
    if config.solver != "tdlt":
        sigma_rot = max(config.attitude_noise_arcsec, 5.0) * math.pi / (180.0 * 3600.0)
        cov = np.zeros((6, 6))
        cov[:3, :3] = np.eye(3) * sigma_rot**2
        cov[3:, 3:] = cov_cam
        cov_cam = cov
    associate = functools.partial(
        associate_gnc,
        pixel_sigma_px=max(config.pixel_noise_px, 0.01),
        solver=config.solver,
        options=GncOptions(residual=config.gnc_residual),
    )
    return locate(
        chart,
        camera=camera,
        uv_observed_px=sc.uv_observed_px,
        R_cam_from_body=sc.R_given,
        prior_position_body_m=sc.prior_body,
        prior_covariance=cov_cam,
        associate=associate,
        options=LocateOptions(),
        timer=time.perf_counter,
    )


def _base(index: int, sc: Scenario | None) -> dict[str, Any]:
    return {
        "index": index,
        "lat_deg": None if sc is None else sc.lat_deg,
        "lon_deg": None if sc is None else sc.lon_deg,
        "azimuth_deg": None if sc is None else sc.azimuth_deg,
        "prior_offset_cam_m": None if sc is None else [float(v) for v in sc.prior_offset_cam_m],
    }


def _failed_record(index: int, sc: Scenario | None, reason: str, elapsed: float) -> dict[str, Any]:
    return {
        **_base(index, sc),
        "error_cam_m": None,
        "error_horizontal_m": None,
        "error_3d_m": None,
        "rotation_error_deg": None,
        "failed": True,
        "reason": reason,
        "elapsed_s": elapsed,
        "iterations": 0,
        "elapsed_per_iteration_s": None,
        "sigma_horizontal_m": None,
    }


def _record(sc: Scenario, fix: LocateFix, elapsed: float, *, six_dof: bool) -> dict[str, Any]:
    e_body = fix.position_body_m - sc.p_true_body
    e_cam = sc.R_true @ e_body
    e_enu = R_enu_from_body_radial(sc.p_true_body) @ e_body
    rot = None
    if six_dof:
        rot = [math.degrees(v) for v in _rotation_error(fix.pose, sc.R_true)]
    per_it = [s.elapsed_s for s in fix.steps if s.elapsed_s is not None]
    sig_h = None
    if fix.covariance_enu_m2 is not None:
        sig_h = float(math.sqrt(max(np.trace(fix.covariance_enu_m2[:2, :2]), 0.0)))
    return {
        **_base(sc.index, sc),
        "error_cam_m": [float(v) for v in e_cam],
        "error_horizontal_m": float(math.hypot(e_enu[0], e_enu[1])),
        "error_3d_m": float(np.linalg.norm(e_body)),
        "rotation_error_deg": rot,
        "failed": False,
        "reason": None,
        "elapsed_s": elapsed,
        "iterations": fix.iterations,
        "predictions": fix.predictions,
        "elapsed_per_iteration_s": float(np.mean(per_it)) if per_it else None,
        "sigma_horizontal_m": sig_h,
    }


def _rotation_error(pose: Pose, R_true: np.ndarray) -> np.ndarray:
    """Rotation vector (rad, camera axes) of the estimated attitude relative to the truth."""
    from scipy.spatial.transform import Rotation

    out: np.ndarray = Rotation.from_matrix(pose.R_cam_from_body @ R_true.T).as_rotvec()
    return out
