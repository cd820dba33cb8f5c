"""One run of the integrity benchmark in a worker (`batch.integrity` has the model).

Random streams, each ``numpy.random.default_rng([seed, index, k])``: k = 0 the site and
heading, 1 the pixel noise, 2 the attitude chain, 3 the focal length, 4 the prior offset, 5
the Sun; so switching one error source off (the ablation) leaves the others' draws unchanged.
The Sun (azimuth uniform, `SUN_ELEVATION_DEG` up) renders nothing here: it is where the
device's suggestions may point (`core.planning.far_view.headings_clear_of_sun`, and on a
black-sky body only views whose crests it lights). A retry
(the press after a fault the guidance can cure) draws its noise and attitude chain from
``[seed, index, k, 1]``. Terrains are
built once per worker process and kept (`_WORLDS`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.batch.integrity import (
    INTEGRITY_RISK,
    SITE_ATTEMPTS,
    USABLE,
    IntegrityConfig,
    hpl_from_covariance,
)
from horizon_nav.batch.scenario import try_site_view
from horizon_nav.core.camera import CameraModel, paper_camera
from horizon_nav.core.camera_uncertainty import DEFAULT_CAMERA_UNCERTAINTY, with_focal_error
from horizon_nav.core.dem.errors import DemError, DemOutsideCoverage
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_enu_from_body_radial, body_to_geodetic
from horizon_nav.core.integrity.model import FACE_AWAY_FAULTS
from horizon_nav.core.locate import LocateFailed, LocateFix
from horizon_nav.core.profile_fit import ProfileFitOptions
from horizon_nav.core.profile_fit.error_model import NEAR_HORIZON_RESOLUTIONS

if TYPE_CHECKING:
    from horizon_nav.core.dem.accuracy import VerticalAccuracy
    from horizon_nav.core.dem.roughness import Roughness

F64 = NDArray[np.float64]
ARCSEC = math.pi / (180.0 * 3600.0)
GRAVITY_M_S2 = {"moon": 1.62, "earth": 9.80665}
_WORLDS: dict[tuple[Any, ...], tuple[Terrain, Terrain, dict[str, Any]]] = {}


@dataclass(frozen=True)
class View:
    """A drawn site and its observed horizon (before pixel noise)."""

    lat_deg: float
    lon_deg: float
    azimuth_deg: float
    p_true_body: F64
    R_true: F64
    uv_px: F64
    horizon_range_m: float = math.nan  # of the true skyline in view (median)


def world(config: IntegrityConfig) -> tuple[Terrain, Terrain, dict[str, Any]]:
    """(truth, map, what the truth is) for the config, cached per process."""
    from horizon_nav.batch.run_one import region_terrains

    key = (
        config.dem,
        config.truth_dem,
        config.map_dem,
        config.region,
        config.max_range_m,
        config.relief,
        config.relief_band,
        config.seed,
        config.dem_product,
        config.body,
    )
    if key in _WORLDS:
        return _WORLDS[key]
    dem_truth, chart = region_terrains(
        config.dem, config.map_dem, config.region, config.max_range_m
    )
    info: dict[str, Any] = {"truth": "the DEM as given (truth = map)"}
    if config.truth_dem is not None:
        truth, _ = region_terrains(config.truth_dem, None, config.region, config.max_range_m)
        info = {"truth": f"--truth-dem {config.truth_dem} as given"}
    elif config.relief:
        truth, info = _relief_truth(dem_truth, config)
    else:
        truth = dem_truth
    _WORLDS[key] = (truth, chart, info)
    return _WORLDS[key]


def _relief_truth(dem: Terrain, config: IntegrityConfig) -> tuple[Terrain, dict[str, Any]]:
    from horizon_nav.core.dem.relief import ReliefOptions, truth_terrain

    acc, sigma, rough = relief_sigma(dem, config)
    opts = ReliefOptions(
        sigma_m=sigma,
        region=config.region,
        seed=config.seed,
        effective_resolution_m=rough.resolution_m,
        craters=config.body == "moon",
        band=config.relief_band,
        hurst=rough.hurst if config.relief_band == "sub-resolution" else 0.8,
    )
    rel = truth_terrain(dem, opts)
    info = {
        "truth": f"the DEM plus {config.relief_band} relief",
        "product": acc.product,
        "random_sigma_m": acc.random_sigma_m,
        "relief_sigma_m": sigma,
        "accuracy_source": acc.source,
        "roughness": rough.to_json(),
        "hurst": opts.hurst,
        "corner_m": opts.corner_m,
        **rel.to_json(),
    }
    return rel.terrain, info


def relief_sigma(
    dem: Terrain, config: IntegrityConfig
) -> tuple[VerticalAccuracy, float, Roughness]:
    """(the map's product, the relief's RMS, the map's roughness round the region): for the
    sub-resolution band `core.dem.roughness.map_height_error` over the region (the figure the
    device's fit also uses), for the broadband one the product's stated accuracy."""
    from horizon_nav.core.dem.accuracy import guess_product
    from horizon_nav.core.dem.roughness import map_height_error

    acc = guess_product(config.map_dem or config.dem, override=config.dem_product)
    la0, la1, lo0, lo1 = config.region
    r = dem.body.mean_radius_m
    half = 0.5 * math.radians(max(la1 - la0, (lo1 - lo0) * math.cos(math.radians(la0)))) * r
    centre = (0.5 * (la0 + la1), 0.5 * (lo0 + lo1))
    err = map_height_error(
        dem, *centre, radius_m=max(half, 2_000.0), product=acc.product, seed=config.seed
    )
    if err.roughness is None:
        raise ValueError(f"the map's roughness over {config.region}: {err.note}")
    if config.relief_band == "broadband":
        return acc, acc.random_sigma_m, err.roughness
    return acc, err.sigma_m, err.roughness


def draw_view(truth: Terrain, config: IntegrityConfig, index: int, camera: CameraModel) -> View:
    """Site, heading and the horizon the true camera sees; `DemOutsideCoverage` when no site
    in `SITE_ATTEMPTS` tries has a height and a horizon in view."""
    rng = np.random.default_rng([config.seed, index, 0])
    for _ in range(SITE_ATTEMPTS):
        v = try_site_view(truth, rng, config.region, config.height_above_ground_m, camera,
                          config.observed_points)  # fmt: skip
        if v is not None:
            return View(v.lat_deg, v.lon_deg, v.azimuth_deg, v.p_body, v.R, v.uv_px, v.range_m)
    raise DemOutsideCoverage(
        f"run {index}: no site with DEM heights and a horizon in view after {SITE_ATTEMPTS} "
        f"draws in region {config.region}; check that the region lies inside the DEM"
    )


def _prior(view: View, R_given: F64, config: IntegrityConfig, index: int) -> tuple[F64, F64, F64]:
    """(offset in the true camera frame, prior position, prior covariance) as the batch."""
    rng = np.random.default_rng([config.seed, index, 4])
    a = config.perturb_m
    ox, oz = rng.uniform(-a, a, 2)
    offset = np.array([ox, 0.0, oz])
    s = max(a, 1.0) / math.sqrt(3.0)
    cov_body = R_given.T @ np.diag([s * s, 25.0, s * s]) @ R_given
    return offset, view.p_true_body + view.R_true.T @ offset, 0.5 * (cov_body + cov_body.T)


def _attitude(
    view: View, config: IntegrityConfig, index: int, camera: CameraModel, attempt: int = 0
) -> tuple[F64, ProfileFitOptions, dict[str, Any]] | str:
    """(attitude given to the fit, fit options, record fields), or why there is none."""
    if not config.attitude_chain:
        return (
            view.R_true,
            ProfileFitOptions(),
            {"attitude_error_arcsec": 0.0, "attitude_prior_sigma_arcsec": None},
        )
    from horizon_nav.batch.attitude_chain import ChainOptions, draw_attitude_chain, geodetic_up
    from horizon_nav.core.locate_bundle import attitude_fit_options

    opts = ChainOptions(
        imu=config.imu,
        slew_s=config.slew_s,
        pitch_deg=config.pitch_deg,
        source=config.attitude,
        gravity_m_s2=GRAVITY_M_S2[config.body],
    )
    up = geodetic_up(view.lat_deg, view.lon_deg) if config.body == "earth" else None
    rng = np.random.default_rng(_stream(config, index, 2, attempt))
    chain = draw_attitude_chain(view.R_true, view.p_true_body, rng, opts, camera, up_body=up)
    if isinstance(chain, str):
        return chain
    fields = {
        "attitude_error_arcsec": chain.error_arcsec,
        "attitude_error_axes_arcsec": (chain.omega_rad / ARCSEC).tolist(),
        "attitude_prior_sigma_arcsec": (chain.prior.sigma_rad / ARCSEC).tolist(),
        "slew_s": chain.slew_s,
        "slew_pitch_deg": chain.pitch_deg,
    }
    return chain.R_given, attitude_fit_options(chain.prior), fields


def fit_options(base: ProfileFitOptions, pixel_sigma_px: float, config: IntegrityConfig
                ) -> ProfileFitOptions:  # fmt: skip
    """``base`` told the pixel sigma (the extraction's own estimate), the map's height error
    (when the truth is not the map: the relief's RMS that `relief_sigma` takes from the map, or
    the product's stated accuracy for a --truth-dem) and the camera's focal uncertainty
    (`core.camera_uncertainty`, when the focal length is drawn): what the device knows of its
    errors, not the draws themselves."""
    from horizon_nav.core.camera_uncertainty import DEFAULT_CAMERA_UNCERTAINTY as CU
    from horizon_nav.core.profile_fit.error_model import FitErrorModel

    vertical, resolution = map_figures(config)
    errors = FitErrorModel(
        dem_error=not config.ideal, dem_vertical_sigma_m=vertical, map_resolution_m=resolution,
        focal_sigma_ppm=CU.focal_sigma_ppm(config.body) if config.focal else 0.0,
    )  # fmt: skip
    return dataclasses.replace(base, pixel_sigma_px=max(pixel_sigma_px, 0.01), errors=errors)


def map_figures(config: IntegrityConfig) -> tuple[float, float | None]:
    """(the map's height error the device knows, m; its effective resolution, m, None where
    the map is taken as the truth): `fit_options`' figures, which the suggested heading's
    far-enough range also reads."""
    from horizon_nav.core.dem.accuracy import guess_product

    if not (config.relief or config.truth_dem is not None):
        return 0.0, None
    info = world(config)[2]
    try:
        stated = guess_product(config.map_dem or config.dem, override=config.dem_product)
        vertical = float(info.get("relief_sigma_m", stated.random_sigma_m))
        rough = info.get("roughness") or {}
        resolution = rough.get("resolution_m") or stated.effective_resolution_m
    except ValueError:
        return 0.0, None
    return vertical, resolution if vertical > 0.0 else None


def _stream(config: IntegrityConfig, index: int, k: int, attempt: int) -> list[int]:
    """The seed of a run's random stream ``k`` (module docstring); a retry's own."""
    return [config.seed, index, k] if attempt == 0 else [config.seed, index, k, attempt]


SUN_ELEVATION_DEG = (8.0, 45.0)  # a time by day, as the rendered heading benchmark draws


def _sun(config: IntegrityConfig, view: View, index: int) -> F64:
    """The run's Sun (stream 5): a unit vector towards it, body frame."""
    from horizon_nav.core.frames import direction_enu

    rng = np.random.default_rng([config.seed, index, 5])
    az = rng.uniform(0.0, 2.0 * math.pi)
    el = math.radians(rng.uniform(*SUN_ELEVATION_DEG))
    out: F64 = R_enu_from_body_radial(view.p_true_body).T @ direction_enu(az, el)
    return out


def run_one(config_json: dict[str, Any], index: int) -> dict[str, Any]:
    """One run as the JSON record of the CLI contract: the first press, and under ``retry``
    the press the device's guidance asks for after a fault that facing elsewhere can cure."""
    config = IntegrityConfig.from_json(config_json)
    truth, chart, info = world(config)
    nominal = paper_camera()
    ppm = 0.0
    if config.focal:
        rng_f = np.random.default_rng([config.seed, index, 3])
        ppm = DEFAULT_CAMERA_UNCERTAINTY.draw_focal_ppm(rng_f, config.body)
    rec: dict[str, Any] = {"index": index, "focal_error_ppm": ppm}
    if index == 0:
        rec["world"] = info  # what the truth is, measured where it was built (one per run set)
    t0 = time.perf_counter()
    seen_by = with_focal_error(nominal, ppm)
    try:
        view = draw_view(truth, config, index, seen_by)
    except DemError as exc:
        return _unavailable(rec, f"scenario: {exc}", t0)
    rec.update(lat_deg=view.lat_deg, lon_deg=view.lon_deg, azimuth_deg=view.azimuth_deg)
    rng_p = np.random.default_rng([config.seed, index, 1])
    sigma_px = float(rng_p.uniform(*config.pixel_noise_px))
    given: tuple[F64, F64] | None = None
    sun = _sun(config, view, index)
    sun_enu = R_enu_from_body_radial(view.p_true_body) @ sun
    rec.update(sun_azimuth_deg=math.degrees(math.atan2(sun_enu[0], sun_enu[1])) % 360.0,
               sun_elevation_deg=math.degrees(math.asin(float(sun_enu[2]))))  # fmt: skip
    if config.heading == "advised":
        got = _advised_first(rec, config, truth, chart, seen_by, view, index, sun)
        if isinstance(got, str):
            return _unavailable(rec, f"advised heading: {got}", t0)
        view, given = got
    out, prior = _press(rec, config, chart, nominal, view, index, (sigma_px, rng_p), t0,
                        prior=given)  # fmt: skip
    if config.retry and prior is not None and out["status"] == "fault" \
            and out.get("fault") in FACE_AWAY_FAULTS:  # fmt: skip
        out["retry"] = _retry(config, truth, chart, seen_by, view, index, sigma_px, prior, sun)
    return out


def _press(
    rec: dict[str, Any],
    config: IntegrityConfig,
    chart: Terrain,
    nominal: CameraModel,
    view: View,
    index: int,
    noise: tuple[float, np.random.Generator],
    t0: float,
    attempt: int = 0,
    prior: tuple[F64, F64] | None = None,
) -> tuple[dict[str, Any], tuple[F64, F64] | None]:
    """One press on ``view`` (pixel noise of ``noise``'s sigma from its generator, the
    attitude chain's draw of ``attempt``) from ``prior`` (drawn when None): its record, and
    the prior (position, covariance) it was given (None when it never got one)."""
    from horizon_nav.core.locate_profile import ProfileLocateOptions, locate_profile

    sigma_px, rng_p = noise
    uv = view.uv_px + rng_p.normal(0.0, sigma_px, view.uv_px.shape)
    rec["pixel_sigma_px"] = sigma_px
    rec.update(_true_skyline(view, config))
    att = _attitude(view, config, index, nominal, attempt)
    if isinstance(att, str):
        return _unavailable(rec, f"attitude: {att}", t0), prior
    R_given, fo, fields = att
    rec.update(fields)
    if prior is None:
        offset, prior_p, prior_cov = _prior(view, R_given, config, index)
        rec["prior_offset_cam_m"] = offset.tolist()
        prior = (prior_p, prior_cov)
    fo = fit_options(fo, sigma_px, config)
    t_fit = time.perf_counter()
    try:
        fix = locate_profile(
            chart,
            camera=nominal,
            uv_observed_px=uv,
            R_cam_from_body=R_given,
            prior_position_body_m=prior[0],
            prior_covariance_body_m2=prior[1],
            options=ProfileLocateOptions(fit=fo),
            timer=time.perf_counter,
        )
    except (ValueError, DemError) as exc:
        return _unavailable(rec, f"error: {exc}", t0), prior
    rec["fit_s"] = time.perf_counter() - t_fit
    return _evaluate(rec, fix, view, t0), prior


def _true_skyline(view: View, config: IntegrityConfig) -> dict[str, Any]:
    """Where the true skyline in view lies (what the fit cannot know): its median range, and
    whether that is nearer than the device's near-horizon rule allows for the map
    (``NEAR_HORIZON_RESOLUTIONS`` x its effective resolution; None where map = truth). Near
    ground the map does not hold then forms the skyline: the map's far horizon is hidden."""
    r = view.horizon_range_m
    if not math.isfinite(r):
        return {"true_horizon_range_m": None, "true_skyline_near": None}
    resolution = map_figures(config)[1]
    near = None if resolution is None else bool(r < NEAR_HORIZON_RESOLUTIONS * resolution)
    return {"true_horizon_range_m": r, "true_skyline_near": near}


def _suggested_view(
    config: IntegrityConfig,
    truth: Terrain,
    chart: Terrain,
    seen_by: CameraModel,
    site: View,
    prior_p: F64,
    sun_dir_body: F64,
    avoid_azimuth_deg: float | None = None,
) -> tuple[View, float] | str:
    """The view at ``site`` facing the heading the device would suggest from ``prior_p``
    (`core.planning.far_view` on the map, far enough for the map's resolution, clear of the
    Sun with its crests lit, not the refused view's ``avoid_azimuth_deg``), and its horizon's
    median range on the map; or why there is none."""
    from horizon_nav.batch.scenario import site_view_at
    from horizon_nav.core.planning.far_view import headings_clear_of_sun, retry_heading

    lat, lon, _h = body_to_geodetic(prior_p, chart.body)
    resolution = map_figures(config)[1]
    try:
        far = retry_heading(
            chart, lat_deg=math.degrees(float(lat)), lon_deg=math.degrees(float(lon)),
            camera=paper_camera(),  # the device's model of its camera
            min_range_m=None if resolution is None else NEAR_HORIZON_RESOLUTIONS * resolution,
            azimuths_deg=headings_clear_of_sun(prior_p, sun_dir_body),
            avoid_azimuth_deg=avoid_azimuth_deg, sun_dir_body=sun_dir_body,
        )  # fmt: skip
    except (ValueError, DemError) as exc:
        return f"no heading to suggest: {exc}"
    if far.azimuth_deg is None:
        return "no horizon in the map around the prior"
    v = site_view_at(truth, site.lat_deg, site.lon_deg, far.azimuth_deg,
                     config.height_above_ground_m, seen_by, config.observed_points,
                     pitch_to_horizon=True)  # fmt: skip
    if v is None:
        return f"no horizon in view facing {far.azimuth_deg:.0f} deg"
    return View(
        v.lat_deg, v.lon_deg, v.azimuth_deg, v.p_body, v.R, v.uv_px, v.range_m
    ), far.median_range_m


def _advised_first(
    rec: dict[str, Any],
    config: IntegrityConfig,
    truth: Terrain,
    chart: Terrain,
    seen_by: CameraModel,
    view: View,
    index: int,
    sun_dir_body: F64,
) -> tuple[View, tuple[F64, F64]] | str:
    """``heading="advised"``: the first press faces the heading the device suggests from its
    prior (drawn about the random view, as always) instead of the drawn one."""
    offset, prior_p, prior_cov = _prior(view, view.R_true, config, index)
    rec["prior_offset_cam_m"] = offset.tolist()
    got = _suggested_view(config, truth, chart, seen_by, view, prior_p, sun_dir_body)
    if isinstance(got, str):
        return got
    advised, range_m = got
    rec.update(drawn_azimuth_deg=view.azimuth_deg, azimuth_deg=advised.azimuth_deg,
               suggested_range_m=range_m)  # fmt: skip
    return advised, (prior_p, prior_cov)


def _retry(
    config: IntegrityConfig,
    truth: Terrain,
    chart: Terrain,
    seen_by: CameraModel,
    first: View,
    index: int,
    sigma_px: float,
    prior: tuple[F64, F64],
    sun_dir_body: F64,
) -> dict[str, Any]:
    """The second press at the same site, facing the heading the device suggests after the
    fault (`_suggested_view`), with new pixel noise and a new attitude chain (a new star
    image and slew); the same camera and prior."""
    rec: dict[str, Any] = {"index": index}
    t0 = time.perf_counter()
    got = _suggested_view(config, truth, chart, seen_by, first, prior[0], sun_dir_body,
                          first.azimuth_deg)  # fmt: skip
    if isinstance(got, str):
        return _unavailable(rec, f"retry: {got}", t0)
    view, range_m = got
    rec.update(lat_deg=view.lat_deg, lon_deg=view.lon_deg, azimuth_deg=view.azimuth_deg,
               suggested_range_m=range_m)  # fmt: skip
    noise = (sigma_px, np.random.default_rng(_stream(config, index, 1, 1)))
    out, _ = _press(rec, config, chart, paper_camera(), view, index, noise, t0, 1, prior)
    return out


def _evaluate(
    rec: dict[str, Any], fix: LocateFix | LocateFailed, view: View, t0: float
) -> dict[str, Any]:
    """The fix's error, covariance, NEES and integrity into ``rec``."""
    if isinstance(fix, LocateFailed):
        integ = fix.integrity
        if integ is not None and integ.status == "fault":
            rec.update(_integrity_fields(integ.to_json(), "fix"))
            if integ.hypotheses:  # where the refused fix would have been: was refusing right?
                w = R_enu_from_body_radial(view.p_true_body) @ (
                    integ.hypotheses[0].p_body - view.p_true_body)  # fmt: skip
                rec["withheld_error_m"] = float(math.hypot(w[0], w[1]))
            return _finish(rec, "fault", fix.reason, t0)
        return _unavailable(rec, fix.reason, t0)
    e = R_enu_from_body_radial(view.p_true_body) @ (fix.position_body_m - view.p_true_body)
    rec["error_en_m"] = e[:2].tolist()
    rec["horizontal_error_m"] = float(math.hypot(e[0], e[1]))
    P = None if fix.covariance_enu_m2 is None else np.asarray(fix.covariance_enu_m2)[:2, :2]
    rec["covariance_en_m2"] = None if P is None else P.tolist()
    rec["nees2"] = None if P is None else float(e[:2] @ np.linalg.solve(P, e[:2]))
    if fix.integrity is not None:
        rec.update(_integrity_fields(fix.integrity.to_json(), "fix"))
    elif P is not None:
        rec.update(
            status="ok",
            hpl_m=hpl_from_covariance(P),
            test_statistic=None,
            threshold=None,
            n_hypotheses=1,
            integrity_risk=INTEGRITY_RISK,
            integrity_source="covariance-only",
        )
    else:
        return _unavailable(rec, "the fix has no covariance (no HPL)", t0)
    status = rec["status"]
    rec["mi"] = bool(
        status in USABLE and rec["hpl_m"] is not None and rec["horizontal_error_m"] > rec["hpl_m"]
    )
    return _finish(rec, status, None, t0)


def _integrity_fields(j: dict[str, Any], source: str) -> dict[str, Any]:
    return {
        "status": j["status"],
        "fault": j.get("fault"),
        "hpl_m": j.get("hpl_m"),
        "test_statistic": j.get("test_statistic"),
        "threshold": j.get("threshold"),
        "n_hypotheses": len(j.get("hypotheses") or []),
        "integrity_risk": j.get("integrity_risk"),
        "integrity_source": source,
        "hidden_fraction": j.get("hidden_fraction", 0.0),
    }


def _finish(rec: dict[str, Any], status: str, reason: str | None, t0: float) -> dict[str, Any]:
    base = {
        "lat_deg": None,
        "lon_deg": None,
        "azimuth_deg": None,
        "error_en_m": None,
        "horizontal_error_m": None,
        "covariance_en_m2": None,
        "nees2": None,
        "hpl_m": None,
        "test_statistic": None,
        "threshold": None,
        "n_hypotheses": 0,
        "fault": None,
        "withheld_error_m": None,
        "integrity_source": None,
        "mi": False,
        "attitude_error_arcsec": None,
    }
    out = {**base, **rec, "status": status, "reason": reason}
    out["elapsed_s"] = time.perf_counter() - t0
    return out


def _unavailable(rec: dict[str, Any], reason: str, t0: float) -> dict[str, Any]:
    return _finish(rec, "unavailable", reason, t0)
