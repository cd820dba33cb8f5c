"""Geometry survey behind `budget.GLD100_SURVEY`: range and geometry factors of the visible
horizon at random sites, and the per-site information-matrix prediction of the fix error.

At each site (uniform in the region, observer ``height_above_ground_m`` above the DEM, a level
boresight at a uniform azimuth, like the batch) the horizon is predicted across the camera's
field, and each point's coefficients ``c_lat``, ``c_depth`` (`budget` docstring) give the
translation-only information matrix ``J^T J / sigma^2`` with ``J = [c_lat, c_depth] / R_i``.
Its inverse is the site's 2-D covariance for pixel noise alone; sampling those Gaussians gives
the median horizontal error the batch should see if the fit were perfect.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.errors import DemOutsideCoverage
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_cam_from_enu
from horizon_nav.core.horizon.predict import observer_above_ground, predict_camera_horizon
from horizon_nav.instrument.budget import Geometry


@dataclass(frozen=True)
class SurveyResult:
    geometry: Geometry  # medians over the sites
    sites: int
    median_points: float
    info_median_horizontal_m: float  # from the per-site information matrices
    info_p95_horizontal_m: float


def site_coefficients(
    azimuth_off_rad: np.ndarray, elevation_rad: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(c_lat, c_depth)`` of horizon points sorted by azimuth off the boresight."""
    slope = np.gradient(elevation_rad, azimuth_off_rad)
    c_lat = slope * np.cos(azimuth_off_rad) + elevation_rad * np.sin(azimuth_off_rad)
    c_depth = elevation_rad * np.cos(azimuth_off_rad) - slope * np.sin(azimuth_off_rad)
    return c_lat, c_depth


def survey_geometry(
    terrain: Terrain,
    region: tuple[float, float, float, float],
    camera: CameraModel,
    *,
    sites: int = 120,
    pixel_noise_px: float = 0.1,
    height_above_ground_m: float = 1.7,
    seed: int = 1234,
    n_points: int = 512,
) -> SurveyResult:
    """Survey ``sites`` random sites in ``region`` (lat min, lat max, lon min, lon max, deg)."""
    la0, la1, lo0, lo1 = region
    sigma = pixel_noise_px * camera.hfov_rad / camera.width_px
    ranges, g_lat, g_depth, npts, samples = [], [], [], [], []
    draw = np.random.default_rng([seed, 1])
    for i in range(sites):
        rng = np.random.default_rng([seed, 0, i])
        lat, lon, az = rng.uniform(la0, la1), rng.uniform(lo0, lo1), rng.uniform(0.0, 360.0)
        try:
            obs = observer_above_ground(
                terrain,
                math.radians(lat),
                math.radians(lon),
                height_above_ground_m=height_above_ground_m,
            )
        except DemOutsideCoverage:
            continue
        R = R_cam_from_enu(math.radians(az), 0.0) @ obs.R_enu_from_body
        hz = predict_camera_horizon(
            terrain,
            p_cam_body=obs.p_body,
            R_cam_from_body=R,
            camera=camera,
            n_points=n_points,
            fov_widening=1.0,
        )
        prof = hz.profile
        m = hz.in_image & np.isfinite(prof.range_m) & np.isfinite(prof.elevation_rad)
        if m.sum() < 16:
            continue
        a = (prof.azimuth_rad[m] - math.radians(az) + math.pi) % (2.0 * math.pi) - math.pi
        order = np.argsort(a)
        a, e, r = a[order], prof.elevation_rad[m][order], prof.range_m[m][order]
        c_lat, c_depth = site_coefficients(a, e)
        J = np.stack((c_lat / r, c_depth / r), axis=1)
        info = J.T @ J / sigma**2
        try:
            cov = np.linalg.inv(info)
        except np.linalg.LinAlgError:
            continue
        ranges.append(float(np.median(r)))
        g_lat.append(float(np.sqrt(np.mean(c_lat**2))))
        g_depth.append(float(np.sqrt(np.mean(c_depth**2))))
        npts.append(float(m.sum()))
        d = draw.multivariate_normal(np.zeros(2), 0.5 * (cov + cov.T), 200)
        samples.append(np.hypot(d[:, 0], d[:, 1]))
    if not ranges:
        raise DemOutsideCoverage(f"no site in region {region} had a horizon in view")
    err = np.concatenate(samples)
    return SurveyResult(
        geometry=Geometry(
            range_m=float(np.median(ranges)),
            g_lateral=float(np.median(g_lat)),
            g_depth=float(np.median(g_depth)),
            source=f"survey of {len(ranges)} sites in {list(region)}",
        ),
        sites=len(ranges),
        median_points=float(np.median(npts)),
        info_median_horizontal_m=float(np.median(err)),
        info_p95_horizontal_m=float(np.percentile(err, 95)),
    )
