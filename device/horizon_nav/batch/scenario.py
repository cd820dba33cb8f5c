"""One run of the batch analysis: the paper's set-up, drawn from (seed, run index).

Site uniform in the region (re-drawn where the truth DEM has no height), observer
``height_above_ground_m`` above the truth DEM, a level boresight at a uniform azimuth,
observed horizon ray-traced at the true pose (``observed_points`` across the image) plus
Gaussian pixel noise, the attitude given to the solver perturbed by ``attitude_noise_arcsec``
(1 sigma per axis), and the prior offset in the true camera frame's x and z (uniform in
``±perturb_m`` or Gaussian with sigma ``perturb_m``).

Every random draw comes from ``numpy.random.default_rng([seed, index])``: a run is the same
whichever worker runs it and in whatever order.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.camera import CameraModel, paper_camera
from horizon_nav.core.dem.errors import DemOutsideCoverage
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_cam_from_enu
from horizon_nav.core.horizon.predict import (
    HorizonOptions,
    Observer,
    horizon_profile,
    observer_above_ground,
    predict_camera_horizon,
)
from horizon_nav.core.pnp import so3_exp

F64 = NDArray[np.float64]
ARCSEC = math.pi / (180.0 * 3600.0)
SITE_ATTEMPTS = 20


@dataclass(frozen=True)
class BatchConfig:
    """The batch set-up (what ``config`` in the JSON holds)."""

    dem: str
    region: tuple[float, float, float, float]  # lat min, lat max, lon min, lon max (deg)
    runs: int
    solver: Literal["tdlt", "epnp", "sqpnp"] = "tdlt"
    method: Literal["profile", "paper"] = "profile"
    gnc_residual: Literal["point", "normal"] = "point"  # method "paper" only
    refine_attitude: bool = False  # profile: refine the attitude within its noise
    perturb_m: float = 500.0
    prior_distribution: Literal["uniform", "gaussian"] = "uniform"
    pixel_noise_px: float = 0.1
    attitude_noise_arcsec: float = 0.0
    map_dem: str | None = None
    seed: int = 0
    observed_points: int = 512
    height_above_ground_m: float = 1.7
    max_range_m: float = 150_000.0

    def __post_init__(self) -> None:
        la0, la1, lo0, lo1 = self.region
        if not (-90.0 <= la0 < la1 <= 90.0) or not lo0 < lo1:
            raise ValueError(
                f"--region LATMIN LATMAX LONMIN LONMAX must have LATMIN < LATMAX within ±90 and "
                f"LONMIN < LONMAX, got {self.region}"
            )
        if self.runs < 1:
            raise ValueError(f"--runs must be >= 1, got {self.runs}")
        if self.perturb_m < 0 or self.pixel_noise_px < 0 or self.attitude_noise_arcsec < 0:
            raise ValueError("--perturb-m, --pixel-noise-px, --attitude-noise-arcsec must be >= 0")
        if self.method not in ("profile", "paper"):
            raise ValueError(f"--method must be 'profile' or 'paper', got {self.method!r}")
        if self.gnc_residual not in ("point", "normal"):
            raise ValueError(
                f"--gnc-residual must be 'point' or 'normal', got {self.gnc_residual!r}"
            )
        if self.observed_points < 16:
            raise ValueError(f"--observed-points must be >= 16, got {self.observed_points}")

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["region"] = list(self.region)
        return d

    def prior_sigma_m(self) -> float:
        """1-sigma of the prior offset per axis (uniform ±a: a / sqrt 3)."""
        a = max(self.perturb_m, 1.0)
        return a / math.sqrt(3.0) if self.prior_distribution == "uniform" else a


@dataclass(frozen=True)
class Scenario:
    """A drawn run: truth, observations and the prior handed to the pipeline."""

    index: int
    lat_deg: float
    lon_deg: float
    azimuth_deg: float
    p_true_body: F64
    R_true: F64  # camera from body
    R_given: F64  # the attitude the solver is told (noisy)
    uv_observed_px: F64
    prior_offset_cam_m: F64  # (3,) in the true camera frame
    prior_body: F64
    prior_covariance_body_m2: F64


@dataclass(frozen=True)
class SiteView:
    """A level camera at a random site and heading, and the horizon pixels it sees."""

    lat_deg: float
    lon_deg: float
    azimuth_deg: float
    p_body: F64
    R: F64  # camera from body
    uv_px: F64
    # the median distance to the horizon points in view: a skyline a few tens of metres off is
    # ground no map holds, whatever the heading advisor predicted from the map
    range_m: float = math.nan


def try_site_view(
    terrain: Terrain,
    rng: np.random.Generator,
    region: tuple[float, float, float, float],
    height_above_ground_m: float,
    camera: CameraModel,
    n_points: int,
) -> SiteView | None:
    """One draw of a site (uniform in ``region``) and a heading (uniform), from ``rng`` in
    that order; None when the DEM has no height there or fewer than 16 horizon pixels are in
    the image (the caller draws again)."""
    la0, la1, lo0, lo1 = region
    lat = float(rng.uniform(la0, la1))
    lon = float(rng.uniform(lo0, lo1))
    az = float(rng.uniform(0.0, 360.0))
    return site_view_at(terrain, lat, lon, az, height_above_ground_m, camera, n_points)


def site_view_at(
    terrain: Terrain,
    lat_deg: float,
    lon_deg: float,
    azimuth_deg: float,
    height_above_ground_m: float,
    camera: CameraModel,
    n_points: int,
    pitch_to_horizon: bool = False,
) -> SiteView | None:
    """The view of a level camera at this site and heading; None as `try_site_view`.
    ``pitch_to_horizon``: where a level camera sees no horizon (a canyon's wall above its
    field), pitch it to the horizon's elevation at the heading, as a user told to face that
    heading does (the slew guidance shows it)."""
    lat, lon, az = float(lat_deg), float(lon_deg), float(azimuth_deg)
    try:
        obs = observer_above_ground(terrain, math.radians(lat), math.radians(lon),
                                    height_above_ground_m=height_above_ground_m)  # fmt: skip
    except DemOutsideCoverage:
        return None
    view = _view(terrain, obs, lat, lon, az, 0.0, camera, n_points)
    if view is None and pitch_to_horizon:
        prof = horizon_profile(terrain, obs, np.array([math.radians(az)]), HorizonOptions())
        if prof.ok[0]:
            el = float(prof.elevation_rad[0])
            view = _view(terrain, obs, lat, lon, az, el, camera, n_points)
    return view


def _view(terrain: Terrain, obs: Observer, lat: float, lon: float, az: float, el_rad: float,
          camera: CameraModel, n_points: int) -> SiteView | None:  # fmt: skip
    R = R_cam_from_enu(math.radians(az), el_rad) @ obs.R_enu_from_body
    hz = predict_camera_horizon(terrain, p_cam_body=obs.p_body, R_cam_from_body=R, camera=camera,
                                n_points=n_points, fov_widening=1.0)  # fmt: skip
    uv = hz.image_px[hz.in_image]
    if uv.shape[0] < 16:
        return None
    rng = float(np.median(np.linalg.norm(hz.p_body[hz.in_image] - obs.p_body, axis=1)))
    return SiteView(lat, lon, az, obs.p_body, R, uv, rng)


def draw_scenario(
    terrain: Terrain, config: BatchConfig, index: int, camera: CameraModel | None = None
) -> Scenario:
    """Draw run ``index`` (see module docstring). ``DemOutsideCoverage`` when no site in
    ``SITE_ATTEMPTS`` tries has a height and a horizon in view."""
    cam = paper_camera() if camera is None else camera
    rng = np.random.default_rng([config.seed, index])
    for _ in range(SITE_ATTEMPTS):
        view = try_site_view(terrain, rng, config.region, config.height_above_ground_m, cam,
                             config.observed_points)  # fmt: skip
        if view is None:
            continue
        lat, lon, az, R, uv = view.lat_deg, view.lon_deg, view.azimuth_deg, view.R, view.uv_px
        uv = uv + rng.normal(0.0, config.pixel_noise_px, uv.shape)
        omega = rng.normal(0.0, config.attitude_noise_arcsec * ARCSEC, 3)
        R_given = so3_exp(omega) @ R
        if config.prior_distribution == "uniform":
            ox, oz = rng.uniform(-config.perturb_m, config.perturb_m, 2)
        else:
            ox, oz = rng.normal(0.0, config.perturb_m, 2)
        offset = np.array([ox, 0.0, oz])
        s = config.prior_sigma_m()
        cov_cam = np.diag([s * s, 25.0, s * s])
        cov_body = R_given.T @ cov_cam @ R_given
        return Scenario(
            index=index,
            lat_deg=lat,
            lon_deg=lon,
            azimuth_deg=az,
            p_true_body=view.p_body,
            R_true=R,
            R_given=R_given,
            uv_observed_px=uv,
            prior_offset_cam_m=offset,
            prior_body=view.p_body + R.T @ offset,
            prior_covariance_body_m2=0.5 * (cov_body + cov_body.T),
        )
    raise DemOutsideCoverage(
        f"run {index}: no site with DEM heights and a horizon in view after {SITE_ATTEMPTS} "
        f"draws in region {config.region}; check that the region lies inside the DEM"
    )
