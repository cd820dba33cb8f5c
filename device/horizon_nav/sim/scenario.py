"""A whole press-to-locate capture, simulated: star image, slew, IMU samples, horizon image.

Truth: the user stands ``height_above_ground_m`` above the DEM at (lat, lon), points the
camera at the sky (``star_elevation_deg`` up, at ``azimuth_deg``) at UTC ``t_ns``, slews
down to the horizon at ``azimuth_deg`` (the boresight pitched to the predicted horizon
there, so it sits mid-image) and takes the horizon image ``slew_s + 3`` seconds later. The
IMU (`sim.imu`, mounted with ``R_imu_from_cam``) samples from 2 s before the star image (a
still window for the gyro bias) until after the horizon image. Everything is drawn from
``seed``; the bundle's prior is the truth offset by ``prior_offset_m`` in a random
horizontal direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav import __version__
from horizon_nav.core.bundle import BundleInfo, Exposure, Prior, write_bundle
from horizon_nav.core.camera import CameraModel, paper_camera
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import (
    R_cam_from_enu,
    R_enu_from_body,
    azimuth_elevation_enu,
    body_to_geodetic,
)
from horizon_nav.core.horizon.predict import HorizonOptions, horizon_profile, observer_above_ground
from horizon_nav.core.imu.calibration import ImuCalibration
from horizon_nav.core.stars.frames import R_body_from_icrs
from horizon_nav.sim.imu import (
    PROFILES,
    R_IMU_FROM_CAM_NOMINAL,
    ImuUnitErrors,
    SlewTrajectory,
    simulate_imu,
)
from horizon_nav.sim.render_horizon import HorizonRenderOptions, render_horizon, sun_direction_body
from horizon_nav.sim.render_stars import StarFieldOptions, render_star_field
from horizon_nav.sim.star_catalog import load_hipparcos

F64 = NDArray[np.float64]
GRAVITY_M_S2 = {"moon": 1.62, "earth": 9.80665}
EARTH_RATE_RAD_S = 7.2921159e-5  # sidereal rotation, about the ITRS z axis


class ScenarioError(ValueError):
    """A scenario that cannot be rendered as asked (the message says what to change)."""


@dataclass(frozen=True)
class ScenarioOptions:
    azimuth_deg: float
    t_ns: int
    seed: int = 0
    imu_profile: str = "mems"
    imu_rate_hz: float = 200.0
    star_elevation_deg: float = 60.0
    slew_s: float = 6.0
    prior_offset_m: float = 300.0
    prior_sigma_m: float = 300.0
    min_sun_elevation_deg: float = 3.0
    height_above_ground_m: float = 1.7
    gnss_sigma_m: float | None = None  # gnss.json: horizontal per axis; vertical twice it
    # "stars" or "sun" (Earth by day: a Sun image through the ND filter, then gravity);
    # None: stars on the Moon; on the Earth the Sun by day, the stars by night.
    attitude: str | None = None
    temperature_c: float = 20.0  # the IMU's, recorded in the bundle


def _so3_log(R: F64) -> F64:
    from scipy.spatial.transform import Rotation

    out: F64 = np.asarray(Rotation.from_matrix(R).as_rotvec(), dtype=np.float64)
    return out


def simulate_capture(
    terrain: Terrain,
    *,
    lat_deg: float,
    lon_deg: float,
    out_dir: Path,
    options: ScenarioOptions,
    cache_dir: Path | None = None,
    camera: CameraModel | None = None,
    unit: ImuUnitErrors | None = None,
    calibration: ImuCalibration | None = None,
) -> Path:
    """Render and write the capture bundle (see module docstring); returns its path.

    ``unit``: the device's own IMU errors (None: a unit drawn from the seed, an unknown part);
    ``calibration``: the device's sky calibration of that unit, recorded in the bundle (its
    mount is the one the bundle states; None: uncalibrated, the nominal mount)."""
    o = options
    if o.imu_profile not in PROFILES:
        raise ScenarioError(f"--imu must be one of {sorted(PROFILES)}, got {o.imu_profile!r}")
    cam = paper_camera() if camera is None else camera
    rng = np.random.default_rng(o.seed)
    body = terrain.body.name.lower()
    obs = observer_above_ground(
        terrain, math.radians(lat_deg), math.radians(lon_deg),
        height_above_ground_m=o.height_above_ground_m,
    )  # fmt: skip
    az = math.radians(o.azimuth_deg)
    prof = horizon_profile(terrain, obs, np.array([az]), HorizonOptions(method="sweep"))
    el = float(prof.elevation_rad[0]) if prof.ok[0] else 0.0
    R_cam1 = R_cam_from_enu(az, el) @ obs.R_enu_from_body
    # The user looks up at the stars in the direction they will then face: a pitch-down slew.
    R_cam0 = R_cam_from_enu(az, math.radians(o.star_elevation_deg)) @ obs.R_enu_from_body

    t_star = int(o.t_ns)
    t_horizon = t_star + int((o.slew_s + 3.0) * 1e9)
    sun = sun_direction_body(t_horizon, body, obs.p_body)
    # The vertical gravity defines: the ellipsoid normal (radial on the Moon's sphere).
    up_true = R_enu_from_body(math.radians(lat_deg), math.radians(lon_deg))[2]
    sun_enu = obs.R_enu_from_body @ sun
    sun_el = math.degrees(math.asin(float(np.clip(sun_enu[2], -1, 1))))
    sun_az = math.degrees(math.atan2(float(sun_enu[0]), float(sun_enu[1]))) % 360.0
    attitude = o.attitude or ("stars" if body == "moon" or sun_el < -12.0 else "sun")
    if attitude not in ("stars", "sun"):
        raise ScenarioError(f"attitude must be 'stars' or 'sun', got {attitude!r}")
    if body == "moon" and sun_el < o.min_sun_elevation_deg:
        raise ScenarioError(
            f"the Sun is {sun_el:.1f} deg above the horizon at {lat_deg:.4f}, {lon_deg:.4f} at "
            f"that time (need >= {o.min_sun_elevation_deg:g} deg to light the terrain): choose "
            "another --utc (a lunar day lasts 29.5 Earth days)"
        )
    if attitude == "stars" and body == "earth" and sun_el > -12.0:
        raise ScenarioError(
            f"the Sun is {sun_el:.1f} deg up: stars need a dark sky (Sun below -12 deg); "
            "choose a night --utc, or let the Sun give the attitude"
        )
    if attitude == "sun" and sun_el < o.min_sun_elevation_deg:
        raise ScenarioError(
            f"the Sun is {sun_el:.1f} deg above the horizon: the day attitude needs it at least "
            f"{o.min_sun_elevation_deg:g} deg up; choose another --utc (or a night one)"
        )
    if attitude == "sun":
        # The user points the camera at the Sun (within a few degrees), ND filter on; it
        # moves 15"/s across the sky, so at the Sun image's own time.
        sun_app = sun_direction_body(t_star, body, obs.p_body)
        if body == "earth":
            from horizon_nav.core.stars.refraction import refracted_directions

            sun_app = refracted_directions(sun_app, up_true)[0]
        s_az, s_el = azimuth_elevation_enu(obs.R_enu_from_body @ sun_app)
        R_cam0 = R_cam_from_enu(float(s_az) + rng.normal(0, math.radians(2.0)),
                                float(s_el) + rng.normal(0, math.radians(2.0)),
                                rng.normal(0, math.radians(3.0))) @ obs.R_enu_from_body  # fmt: skip

    # The slew: one smooth rotation from the star pointing to the horizon pointing.
    model = PROFILES[o.imu_profile]
    if unit is None:
        unit = ImuUnitErrors.for_device(model, o.seed)
    # The IMU turns as the true mount says; the bundle states the calibrated (or nominal) one.
    R_imu_from_cam = unit.R_imu_from_cam(R_IMU_FROM_CAM_NOMINAL)
    R_imu_stated = R_IMU_FROM_CAM_NOMINAL if calibration is None else calibration.R_imu_from_cam
    R_imu0_from_imu1 = R_imu_from_cam @ R_cam0 @ R_cam1.T @ R_imu_from_cam.T
    phi = _so3_log(R_imu0_from_imu1)
    angle = float(np.linalg.norm(phi))
    trajectory = SlewTrajectory(
        axis1=tuple(phi / angle), angle1_rad=angle, axis2=(0.0, 0.0, 1.0), angle2_rad=0.0,  # type: ignore[arg-type]
        duration_s=o.slew_s, start_s=3.0,
    )  # fmt: skip
    t_imu0 = t_star - 2_000_000_000
    up_imu0 = R_imu_from_cam @ R_cam0 @ up_true
    # The Earth's rotation is in every gyro reading (15 deg/h: 0.04 deg over a slew); the
    # Moon's 0.55 deg/h is neglected, as the pipeline does.
    spin = None
    if body == "earth":
        spin = R_imu_from_cam @ R_cam0 @ np.array([0.0, 0.0, EARTH_RATE_RAD_S])
    imu = simulate_imu(
        trajectory, t0_ns=t_imu0, duration_s=o.slew_s + 3.0 + 2.0 + 1.0, rate_hz=o.imu_rate_hz,
        model=model, up_imu0=up_imu0, gravity_m_s2=GRAVITY_M_S2.get(body, 1.62),
        rng=rng, body_rate_imu0_rad_s=spin, unit=unit, temperature_c=o.temperature_c,
    )  # fmt: skip

    catalog = load_hipparcos(cache_dir)
    R_body_icrs = R_body_from_icrs(t_star, body)
    R_cam0_from_icrs = R_cam0 @ R_body_icrs
    if attitude == "sun":
        from horizon_nav.sim.render_sun import render_sun

        star_image = render_sun(cam, R_cam0 @ sun_app, rng)
        n_stars = 0
    else:
        apparent = None
        if body == "earth":
            from horizon_nav.core.stars.refraction import refracted_directions

            def apparent(v: F64) -> F64:
                return refracted_directions(v @ R_body_icrs.T, up_true) @ R_body_icrs

        stars = render_star_field(catalog, cam, R_cam0_from_icrs, t_ns=t_star, rng=rng,
                                  options=StarFieldOptions(), apparent=apparent)  # fmt: skip
        star_image, n_stars = stars.image, len(stars.hip)
    sky_stars = _stars_above_horizon(terrain, catalog, cam, obs.p_body, R_cam1, t_horizon, body)
    horizon = render_horizon(
        terrain, camera=cam, p_cam_body=obs.p_body, R_cam_from_body=R_cam1, sun_dir_body=sun,
        rng=rng, options=render_options_for(body, sun_el),
        stars_px_e=sky_stars if body == "moon" else None,
    )  # fmt: skip

    bearing = rng.uniform(0.0, 2.0 * math.pi)
    offset_enu = o.prior_offset_m * np.array([math.sin(bearing), math.cos(bearing), 0.0])
    lat_p, lon_p, _h = body_to_geodetic(obs.p_body + obs.R_enu_from_body.T @ offset_enu,
                                        terrain.body)  # fmt: skip
    info = BundleInfo(
        bundle_id=f"sim-{o.seed}-{t_star}",
        device_id="sim",
        software_version=__version__,
        created_t_ns=t_horizon,
        body=body,
        camera=cam,
        R_imu_from_cam=R_imu_stated,
        star=Exposure("star.png", t_star, 0.2 if attitude == "stars" else 0.001),
        horizon=Exposure("horizon.png", t_horizon, 0.01),
        imu_file="imu.csv",
        imu_sensor=f"sim {PROFILES[o.imu_profile].name}",
        prior=Prior(math.degrees(float(lat_p)), math.degrees(float(lon_p)), None, o.prior_sigma_m),
        config={
            "scenario": {k: getattr(o, k) for k in o.__dataclass_fields__},
            "imu": {"temperature_c": o.temperature_c},
            **({} if calibration is None else {"imu_calibration": calibration.to_json()}),
        },
        attitude_source=attitude,
    )
    truth: dict[str, Any] = {
        "lat_deg": lat_deg,
        "lon_deg": lon_deg,
        "height_m": obs.height_m,
        "p_body_m": obs.p_body.tolist(),
        "R_cam_from_body_star": R_cam0.tolist(),
        "R_cam_from_body_horizon": R_cam1.tolist(),
        "sun_dir_body": sun.tolist(),
        "sun_elevation_deg": sun_el,
        "sun_azimuth_deg": sun_az,
        "stars_in_image": n_stars,
        "attitude_source": attitude,
        "stars_in_horizon_sky": len(sky_stars),
        "skyline_v_px": [None if not math.isfinite(v) else float(v) for v in horizon.skyline_v_px],
    }
    gnss = None
    if o.gnss_sigma_m is not None:
        from horizon_nav.sim.gnss import simulated_gnss_fixes

        # Own generator: asking for GNSS leaves the rendered images as they were.
        fixes = simulated_gnss_fixes(
            lat_deg, lon_deg, obs.height_m, t0_ns=t_star - 3_000_000_000,
            t1_ns=t_horizon + 2_000_000_000, sigma_horizontal_m=o.gnss_sigma_m,
            sigma_vertical_m=2.0 * o.gnss_sigma_m, rng=np.random.default_rng([o.seed, 0x6E55]),
            body=terrain.body,
        )  # fmt: skip
        gnss = {"receiver": "sim", "fixes": fixes}
    return write_bundle(out_dir, info, star=star_image, horizon=horizon.image_dn, imu=imu,
                        truth=truth, gnss=gnss)  # fmt: skip


def render_options_for(body: str, sun_elevation_deg: float) -> HorizonRenderOptions:
    """The horizon camera's scene on ``body`` with the Sun this high: the Moon's black sky;
    the Earth's bright day sky (skylight filling the shadows, haze on distant ridges,
    vegetated ground of albedo ~0.3), or by night an unlit landscape against the skyglow,
    exposed about 60 times longer (twilight in between)."""
    if body != "earth":
        return HorizonRenderOptions(sky="black")
    if sun_elevation_deg > 0.0:
        return HorizonRenderOptions(sky="bright", sky_radiance=1.2, albedo=0.3, ambient=0.08,
                                    haze_visibility_m=60_000.0)  # fmt: skip
    night = sun_elevation_deg < -12.0
    sky = 0.02 if night else 0.3
    return HorizonRenderOptions(sky="bright", sky_radiance=sky, albedo=0.3, ambient=0.1 * sky,
                                haze_visibility_m=60_000.0, exposure_e=8000.0 * 1.2 / sky,
                                shadows=False)  # fmt: skip


def _stars_above_horizon(
    terrain: Terrain,
    catalog: Any,
    cam: CameraModel,
    p_body: F64,
    R_cam_from_body: F64,
    t_ns: int,
    body: str,
    *,
    zero_mag_e: float = 2.0e4,
    limit_mag: float = 6.0,
    margin_px: float = 3.0,
) -> F64:
    """(K, 3) u, v, electrons of the catalogue stars in the black sky of the horizon image
    (the 0.01 s exposure: 2e4 e- for magnitude 0), those behind the terrain left out."""
    from horizon_nav.core.horizon.predict import predict_camera_horizon

    cat = catalog.brighter_than(limit_mag)
    R_cam_from_icrs = R_cam_from_body @ R_body_from_icrs(t_ns, body)
    v = cat.unit_vectors_icrs(t_ns) @ R_cam_from_icrs.T
    front = v[:, 2] > 0.05
    uv, seen = cam.project_with_mask(v[front])
    mag = cat.mag[front]
    inside = seen & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width_px) & (uv[:, 1] >= 0)
    inside &= uv[:, 1] < cam.height_px
    uv, mag = uv[inside], mag[inside]
    skyline = predict_camera_horizon(terrain, p_cam_body=p_body, R_cam_from_body=R_cam_from_body,
                                     camera=cam, n_points=256, fov_widening=1.05)  # fmt: skip
    ok = skyline.profile.ok & np.isfinite(skyline.image_px).all(axis=1)
    if ok.sum() < 2:
        return np.zeros((0, 3))
    su, sv = skyline.image_px[ok, 0], skyline.image_px[ok, 1]
    order = np.argsort(su)
    v_horizon = np.interp(uv[:, 0], su[order], sv[order])
    above = uv[:, 1] < v_horizon - margin_px
    flux = zero_mag_e * 10.0 ** (-0.4 * mag[above])
    return np.column_stack((uv[above], flux))


def sunlit_time_ns(
    terrain: Terrain,
    lat_deg: float,
    lon_deg: float,
    *,
    start_ns: int,
    elevation_deg: tuple[float, float] = (20.0, 45.0),
    step_s: float = 6 * 3600.0,
    max_days: float = 40.0,
) -> int:
    """The first time from ``start_ns`` (in ``step_s`` steps) when the Sun stands within
    ``elevation_deg`` above the local horizontal at the site; `ScenarioError` if none."""
    obs = observer_above_ground(terrain, math.radians(lat_deg), math.radians(lon_deg))
    up = obs.R_enu_from_body[2]
    t = int(start_ns)
    for _ in range(int(max_days * 86400 / step_s)):
        sun = sun_direction_body(t, terrain.body.name)
        el = math.degrees(math.asin(float(np.clip(up @ sun, -1, 1))))
        if elevation_deg[0] <= el <= elevation_deg[1]:
            return t
        t += int(step_s * 1e9)
    raise ScenarioError(
        f"no time within {max_days:g} days of the start has the Sun {elevation_deg} deg up at "
        f"{lat_deg}, {lon_deg} (polar site?): give --utc"
    )
