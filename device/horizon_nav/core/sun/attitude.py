"""The camera's attitude from two vectors: the Sun (its disc in the image) and up (the
accelerometer's specific force while the device is held still).

Reference directions, body frame: the Sun from the observer (`core.stars.frames`), lifted
by the atmosphere's refraction at its elevation; up, the ellipsoid normal at the prior
position (the deflection of the vertical, typically 5-30", is neglected and is part of the
stated error). The two pairs are combined by a weighted Wahba solve (SVD), which is TRIAD
with each vector trusted by its sigma; the covariance is the inverse of the two vectors'
information: about the Sun's sigma across the Sun line, and the gravity's sigma divided by
the sine of the Sun-zenith angle about it. The gravity dominates: an accelerometer bias b
tilts "up" by b / g (300 ug: 62", a tactical IMU; 20 mg: 1.1 deg, a raw MEMS part, which
needs a tumble calibration first).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.stars.attitude import wahba_svd

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class SunGravityAttitude:
    """``R_cam_from_body`` (3, 3) at the Sun image; ``covariance_rad2`` (3, 3) small-angle
    error in camera axes; ``sun_cam``/``up_cam`` the measured unit vectors; the Sun's
    apparent elevation and the angle between the two vectors (the geometry's strength);
    ``residual_rad`` the angle mismatch between the measured and reference separations."""

    R_cam_from_body: F64
    covariance_rad2: F64
    sun_cam: F64
    up_cam: F64
    sun_elevation_rad: float
    separation_rad: float
    residual_rad: float


@dataclass(frozen=True)
class SunGravityFailed:
    reason: str


def gravity_up_cam(accel_still_m_s2: ArrayLike, R_imu_from_cam: ArrayLike) -> F64:
    """Up in camera axes from the still window's accelerometer samples (N, 3), IMU frame."""
    f = np.asarray(accel_still_m_s2, dtype=np.float64).reshape(-1, 3).mean(axis=0)
    n = float(np.linalg.norm(f))
    if not np.isfinite(n) or n < 0.5:
        raise ValueError(f"specific force of {n:.3f} m/s^2 while still: the accelerometer "
                         "is not reading gravity (free fall, dead sensor?)")  # fmt: skip
    up: F64 = np.asarray(R_imu_from_cam, dtype=np.float64).T @ (f / n)
    return up


def sun_gravity_attitude(
    sun_uv_px: ArrayLike,
    *,
    sun_sigma_px: float,
    camera: CameraModel,
    up_cam: ArrayLike,
    gravity_sigma_rad: float,
    sun_dir_body: ArrayLike,
    up_body: ArrayLike,
    refraction_lift_rad: float = 0.0,
    max_mismatch_rad: float = math.radians(1.0),
    gravity_covariance_rad2: ArrayLike | None = None,
) -> SunGravityAttitude | SunGravityFailed:
    """The attitude (module doc). ``sun_dir_body``: the Sun from the observer (unrefracted);
    ``up_body``: the local vertical; ``refraction_lift_rad``: how much the atmosphere raises
    the Sun at its elevation (0 on the Moon); ``gravity_covariance_rad2`` (3, 3, camera axes,
    across "up") when the vertical's error is not the same about every axis (two still
    windows, `core.sun.two_window`), else ``gravity_sigma_rad`` about each. A Sun too near
    the zenith (the two vectors almost parallel) or a measured Sun-to-up angle far from the
    predicted one (the wrong time, a bad disc, a device that was moving) fail with the
    reason."""
    s_ref = np.asarray(sun_dir_body, dtype=np.float64).reshape(3)
    u_ref = np.asarray(up_body, dtype=np.float64).reshape(3)
    s_ref, u_ref = s_ref / np.linalg.norm(s_ref), u_ref / np.linalg.norm(u_ref)
    el = math.asin(float(np.clip(s_ref @ u_ref, -1.0, 1.0)))
    if refraction_lift_rad:
        horiz = s_ref - (s_ref @ u_ref) * u_ref
        horiz /= np.linalg.norm(horiz)
        e = el + refraction_lift_rad
        s_ref = math.cos(e) * horiz + math.sin(e) * u_ref
    s_cam = camera.unproject(np.asarray(sun_uv_px, dtype=np.float64).reshape(1, 2))[0]
    s_cam = s_cam / np.linalg.norm(s_cam)
    u_cam = np.asarray(up_cam, dtype=np.float64).reshape(3)
    u_cam = u_cam / np.linalg.norm(u_cam)
    sep_ref = math.acos(float(np.clip(s_ref @ u_ref, -1.0, 1.0)))
    sep = math.acos(float(np.clip(s_cam @ u_cam, -1.0, 1.0)))
    if min(sep_ref, math.pi - sep_ref) < math.radians(5.0):
        return SunGravityFailed(
            f"the Sun is {math.degrees(sep_ref):.1f} deg from the zenith: Sun and gravity "
            "nearly parallel leave the heading unknown; wait for a lower Sun or use the stars"
        )
    if abs(sep - sep_ref) > max_mismatch_rad:
        return SunGravityFailed(
            f"the Sun is {math.degrees(sep):.2f} deg from the measured vertical but should be "
            f"{math.degrees(sep_ref):.2f} deg at this time and place: check the clock and the "
            "prior, hold still before the Sun image, and retake"
        )
    f = camera.fx_px
    sigma_s = max(sun_sigma_px / f, 1e-9)
    sigma_g = max(gravity_sigma_rad, 1e-9)
    b = np.stack([s_cam, u_cam])
    r = np.stack([s_ref, u_ref])
    w = np.array([1.0 / sigma_s**2, 1.0 / sigma_g**2])
    R = wahba_svd(b, r, w)
    info = sum(wi * (np.eye(3) - np.outer(bi, bi)) for wi, bi in zip(w, b, strict=True))
    if gravity_covariance_rad2 is not None:
        Cg = np.asarray(gravity_covariance_rad2, dtype=np.float64).reshape(3, 3)
        info = w[0] * (np.eye(3) - np.outer(s_cam, s_cam)) + np.linalg.pinv(Cg, hermitian=True)
    cov = np.linalg.inv(info)
    return SunGravityAttitude(
        R_cam_from_body=R,
        covariance_rad2=0.5 * (cov + cov.T),
        sun_cam=s_cam,
        up_cam=u_cam,
        sun_elevation_rad=el + refraction_lift_rad,
        separation_rad=sep,
        residual_rad=abs(sep - sep_ref),
    )
