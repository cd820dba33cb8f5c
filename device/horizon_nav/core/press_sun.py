"""The press's attitude by day on Earth: the Sun's disc and gravity (`core.sun`).

Two steps, because the second needs the slew: `sun_stage` gives the Sun image's attitude
from the still window before it; once the gyro has carried the attitude to the horizon image,
`two_window_stage` takes "up" again from both still windows (`core.sun.two_window`: the turn
away from the Sun separates the accelerometer's bias from gravity) and keeps that attitude
when it fixes the rotation about the Sun line better.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.bodies import body_by_name
from horizon_nav.core.bundle import Bundle
from horizon_nav.core.frames import geodetic_to_body
from horizon_nav.core.imu.calibration import (
    ImuCalibration,
    accel_matrix_sigma,
    residual_accel_bias_m_s2,
)
from horizon_nav.core.imu.errors import (
    G0,
    AccelErrorFigures,
    GyroErrorFigures,
    accel_figures_for_bundle,
    gyro_figures_for_bundle,
)
from horizon_nav.core.stars.frames import refraction_lift_rad, sun_direction_body
from horizon_nav.core.sun import (
    SunDiscFailed,
    SunGravityFailed,
    find_sun_disc,
    gravity_up_cam,
    sun_gravity_attitude,
)
from horizon_nav.core.sun.disc import SUN_RADIUS_RAD
from horizon_nav.core.sun.two_window import (
    ReadingErrors,
    StillWindow,
    SunObservation,
    still_window_after,
    sun_attitude_two_windows,
)

F64 = NDArray[np.float64]
ARCSEC = math.pi / (180.0 * 3600.0)
SUN_HIGH_DEG = 60.0  # above it gravity fixes the rotation about the Sun line 2x worse or more
# The horizon image faces at least this far in azimuth from the Sun: no glare in it, and by
# day the turn from the Sun image separates the accelerometer's bias from gravity.
SUN_CLEARANCE_DEG = 100.0


@dataclass(frozen=True)
class SunStage:
    """The Sun image's attitude (camera from body), its covariance (camera axes), the stage's
    JSON and what the Sun image gave (for `two_window_stage`)."""

    R_cam0: F64
    covariance_rad2: F64
    stage: dict[str, Any]
    observation: SunObservation


def imu_temperature_c(config: dict[str, Any]) -> float | None:
    """The IMU's temperature the bundle recorded (``imu.temperature_c``), or None."""
    t = (config.get("imu") or {}).get("temperature_c")
    return None if t is None else float(t)


def accel_bias_m_s2(bundle: Bundle, cal: ImuCalibration | None) -> float:
    """The accelerometer bias left in the samples (1 sigma per axis): the config's figure when
    it states one (``imu.accel_bias_g``), else `residual_accel_bias_m_s2` (the calibration's,
    its repeatability and temperature drift; or the part's uncalibrated datasheet figure)."""
    stated = (bundle.info.config.get("imu") or {}).get("accel_bias_g")
    if stated is not None:
        return float(stated) * G0
    fig = accel_figures_for_bundle(bundle.info.imu_sensor)
    return residual_accel_bias_m_s2(fig, cal, imu_temperature_c(bundle.info.config))


def reading_errors(cal: ImuCalibration | None, accel: AccelErrorFigures,
                   gyro: GyroErrorFigures, bias_m_s2: float) -> ReadingErrors:  # fmt: skip
    """The two windows' `ReadingErrors`: the calibration's residual accelerometer matrix and
    mounting (the datasheet's figures without one), the part's non-linearity (no calibration
    takes it out) and the bias left (``bias_m_s2``)."""
    mount = (np.eye(3) * gyro.mount_sigma_rad**2 if cal is None
             else np.asarray(cal.mount_covariance_rad2, dtype=np.float64))  # fmt: skip
    return ReadingErrors(bias_prior_sigma_m_s2=bias_m_s2,
                         matrix_sigma=accel_matrix_sigma(cal, accel),
                         nonlinearity=accel.nonlinearity, full_scale_m_s2=accel.full_scale_m_s2,
                         mount_covariance_rad2=mount)  # fmt: skip


def _first_window(bundle: Bundle) -> NDArray[np.float64] | str:
    imu, info = bundle.imu, bundle.info
    still = (imu.t_ns >= imu.t_ns[0]) & (imu.t_ns <= info.star.t_ns)
    if np.count_nonzero(still) < 20:
        return "fewer than 20 IMU samples before the Sun image: hold still for 2 s first"
    accel: NDArray[np.float64] = np.asarray(imu.accel_m_s2, dtype=np.float64)[still]
    return accel


def sun_stage(bundle: Bundle, up_body: F64, cal: ImuCalibration | None) -> SunStage | str:
    """The Sun image's attitude from the Sun's disc and the still window's gravity, or why
    not."""
    info, cam = bundle.info, bundle.info.camera
    disc = find_sun_disc(bundle.star, expected_radius_px=SUN_RADIUS_RAD * cam.fx_px)
    if isinstance(disc, SunDiscFailed):
        return disc.reason
    accel = _first_window(bundle)
    if isinstance(accel, str):
        return accel
    try:
        up_cam = gravity_up_cam(accel, info.R_imu_from_cam)
    except ValueError as exc:
        return str(exc)
    # The gravity's sigma: the still window's scatter of the mean, and the accelerometer's
    # bias (the calibration's residual, or the sensor's class).
    g = float(np.linalg.norm(accel.mean(axis=0)))
    scatter = float(np.linalg.norm(accel.std(axis=0))) / math.sqrt(len(accel)) / g
    sigma_g = math.hypot(scatter, accel_bias_m_s2(bundle, cal) / g)
    p_obs = geodetic_to_body(math.radians(info.prior.lat_deg), math.radians(info.prior.lon_deg),
                             0.0, body_by_name(info.body))  # fmt: skip
    sun_body = sun_direction_body(info.star.t_ns, info.body, p_obs)
    el = math.asin(float(np.clip(sun_body @ up_body, -1.0, 1.0)))
    lift = float(refraction_lift_rad(el)) if info.body == "earth" else 0.0
    att = sun_gravity_attitude(disc.uv_px, sun_sigma_px=disc.sigma_px, camera=cam, up_cam=up_cam,
                               gravity_sigma_rad=sigma_g, sun_dir_body=sun_body, up_body=up_body,
                               refraction_lift_rad=lift)  # fmt: skip
    if isinstance(att, SunGravityFailed):
        return att.reason
    obs = SunObservation(uv_px=np.asarray(disc.uv_px, dtype=np.float64),
                         sigma_px=disc.sigma_px, sun_dir_body=sun_body, up_body=up_body,
                         refraction_lift_rad=lift)  # fmt: skip
    stage = {
        "ok": True,
        "gravity_from": "the still window before the Sun image",
        "advice": sun_geometry_advice(att.sun_elevation_rad, att.covariance_rad2, att.sun_cam),
        "disc_uv_px": disc.uv_px.tolist(),
        "disc_radius_px": disc.radius_px,
        "disc_sigma_px": disc.sigma_px,
        "sun_elevation_deg": math.degrees(att.sun_elevation_rad),
        "gravity_sigma_arcsec": sigma_g / ARCSEC,
        "mismatch_arcsec": att.residual_rad / ARCSEC,
        **_attitude_json(att.covariance_rad2, att.sun_cam),
    }
    return SunStage(att.R_cam_from_body, att.covariance_rad2, stage, obs)


def _attitude_json(cov: F64, sun_cam: F64) -> dict[str, Any]:
    return {
        "sigma_arcsec": (np.sqrt(np.diag(cov)) / ARCSEC).tolist(),
        "covariance_rad2": cov.tolist(),
        "sun_cam": sun_cam.tolist(),
    }


def two_window_stage(
    bundle: Bundle,
    first: SunStage,
    *,
    M_cam1_from_cam0: F64,
    M_covariance_rad2: F64,
    cal: ImuCalibration | None,
) -> SunStage:
    """``first`` again with "up" from both still windows (module docstring), or ``first``
    itself, its stage saying why, when the horizon image has no still window or the two
    windows fix the Sun line no better."""
    info, imu = bundle.info, bundle.imu
    mask = still_window_after(imu.t_ns, imu.gyro_rad_s, info.horizon.t_ns)
    accel0 = _first_window(bundle)
    if isinstance(mask, str) or isinstance(accel0, str):
        why = mask if isinstance(mask, str) else str(accel0)
        return _keep(first, f"one window: {why}")
    accel = np.asarray(imu.accel_m_s2, dtype=np.float64)
    w0 = StillWindow.from_samples(accel0, info.R_imu_from_cam)
    w1 = StillWindow.from_samples(accel[mask], info.R_imu_from_cam)
    errors = reading_errors(cal, accel_figures_for_bundle(info.imu_sensor),
                            gyro_figures_for_bundle(info.imu_sensor, info.config)[0],
                            accel_bias_m_s2(bundle, cal))  # fmt: skip
    out = sun_attitude_two_windows(
        first.observation, info.camera, w0, w1, M_cam1_from_cam0=M_cam1_from_cam0,
        M_covariance_rad2=M_covariance_rad2, errors=errors,
    )  # fmt: skip
    if isinstance(out, SunGravityFailed):
        return _keep(first, f"one window: the two windows disagree with the Sun: {out.reason}")
    att, g = out
    if att.covariance_rad2[2, 2] >= first.covariance_rad2[2, 2]:
        return _keep(first, f"one window: the turn of {g.turn_deg:.0f} deg between the windows "
                            "does not fix the Sun line better (face away from the Sun for the "
                            "horizon image)")  # fmt: skip
    stage = {
        **first.stage,
        "gravity_from": f"both still windows (turned {g.turn_deg:.0f} deg between them)",
        "advice": sun_geometry_advice(att.sun_elevation_rad, att.covariance_rad2, att.sun_cam),
        "gravity_sigma_arcsec": g.sigma_rad / ARCSEC,
        "accel_bias_estimated_mg": (g.bias_cam_m_s2 / G0 * 1e3).tolist(),
        "mismatch_arcsec": att.residual_rad / ARCSEC,
        "one_window_sigma_arcsec": first.stage["sigma_arcsec"],
        **_attitude_json(att.covariance_rad2, att.sun_cam),
    }
    return SunStage(att.R_cam_from_body, att.covariance_rad2, stage, first.observation)


def _keep(first: SunStage, why: str) -> SunStage:
    return SunStage(first.R_cam0, first.covariance_rad2, {**first.stage, "gravity_from": why},
                    first.observation)  # fmt: skip


def sun_geometry_advice(sun_elevation_rad: float, covariance_rad2: F64, sun_cam: F64
                        ) -> str | None:  # fmt: skip
    """What to do when the Sun is too high for gravity to fix the rotation about the Sun
    line (its sigma, from the attitude's covariance, is the gravity's over the sine of the
    Sun's zenith angle); None when fine."""
    el = math.degrees(sun_elevation_rad)
    if el <= SUN_HIGH_DEG:
        return None
    s = sun_cam / np.linalg.norm(sun_cam)
    about = math.sqrt(max(float(s @ covariance_rad2 @ s), 0.0)) / ARCSEC
    return (
        f"the Sun is {el:.0f} deg up: gravity fixes the rotation about the Sun line only to "
        f'{about:.0f}" (1 sigma); for a better attitude press when the Sun is below '
        f"{SUN_HIGH_DEG:.0f} deg, or at night with the stars"
    )
