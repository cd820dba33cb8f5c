"""Gravity from two still windows: the accelerometer's bias taken out by the slew itself.

By day on Earth the rotation about the Sun line comes from gravity alone, and a bias b tilts
the measured "up" by b / g (a calibrated MEMS part still has about 1 mg of power-on bias:
206"). The press already holds the device still twice: before the Sun image (camera 0) and
at the horizon image (camera 1), and the gyro measures the turn between them
(``M = R_cam1 R_cam0^T``, which the device faces away from the Sun: 100-180 deg in azimuth).
Gravity is fixed in the world, so in camera axes it turns by ``M``; the bias is fixed in the
device, so it does not:

    f0 = G0 + b + n0
    f1 = M G0 + b + n1

Their difference, ``(I - M) G0``, gives gravity's components across the turn's axis free of
the bias; the bias along that axis is left to its prior (the calibration's residual). A
generalised least-squares solve of ``(G0, b)`` with that prior weighs the two windows by
their scatter, the gyro's error of ``M`` (it turns ``M G0`` by a small rotation with the
slew's covariance) and the calibration's residual accelerometer matrix error; the direction
of ``G0`` and its covariance follow. A pure pitch (the turn's axis the camera's x) leaves the
bias across the Sun line where it was: the covariance says so, and the press keeps whichever
of the one- and two-window estimates is the better.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.sun.attitude import SunGravityAttitude, SunGravityFailed, sun_gravity_attitude

F64 = NDArray[np.float64]
MIN_SAMPLES = 20
COV_FLOOR_M2_S4 = 1e-10  # (10 ug)^2: below any accelerometer's noise over a still window


@dataclass(frozen=True)
class StillWindow:
    """A still window's mean specific force ``f_cam`` (3,) m/s^2 in camera axes and the
    covariance of that mean ``cov_m2_s4`` (3, 3) from the samples' scatter."""

    f_cam: F64
    cov_m2_s4: F64
    n: int

    @classmethod
    def from_samples(cls, accel_imu_m_s2: ArrayLike, R_imu_from_cam: ArrayLike) -> StillWindow:
        """The window from its accelerometer samples (N, 3), IMU axes; ValueError when it holds
        fewer than `MIN_SAMPLES` samples."""
        a = np.asarray(accel_imu_m_s2, dtype=np.float64).reshape(-1, 3)
        if a.shape[0] < MIN_SAMPLES:
            raise ValueError(f"only {a.shape[0]} accelerometer samples in the still window "
                             f"(at least {MIN_SAMPLES}): hold still longer")  # fmt: skip
        R_ci = np.asarray(R_imu_from_cam, dtype=np.float64).reshape(3, 3).T
        f = R_ci @ a.mean(axis=0)
        # A floor (10 ug): identical samples (a replay, a stuck register) must not make
        # the window infinitely sure and the solve singular.
        cov = R_ci @ np.cov(a.T, ddof=1) @ R_ci.T / a.shape[0] + np.eye(3) * COV_FLOOR_M2_S4
        return cls(f_cam=f, cov_m2_s4=0.5 * (cov + cov.T), n=int(a.shape[0]))


@dataclass(frozen=True)
class ReadingErrors:
    """What the two windows' readings carry besides their scatter (1 sigma):
    ``bias_prior_sigma_m_s2`` the bias left after the calibration, per axis (the prior of the
    bias along the turn's axis, which the windows cannot see); ``matrix_sigma`` the residual
    scale and cross-axis error (a fraction of the reading); ``nonlinearity`` the scale change
    at ``full_scale_m_s2`` (a reading f errs by ``nl f |f| / full scale`` per axis), both
    taken per window as independent (gravity moves between the axes from one window to the
    other, so neither cancels); ``mount_covariance_rad2`` (3, 3, camera axes) the
    camera-to-IMU mounting's error, which turns "up" against the Sun image directly."""

    bias_prior_sigma_m_s2: float
    matrix_sigma: float = 0.0
    nonlinearity: float = 0.0
    full_scale_m_s2: float = 19.6133
    mount_covariance_rad2: F64 | None = None

    def __post_init__(self) -> None:
        if not self.bias_prior_sigma_m_s2 > 0.0:
            raise ValueError(f"bias_prior_sigma_m_s2 must be > 0, got "
                             f"{self.bias_prior_sigma_m_s2}")  # fmt: skip


@dataclass(frozen=True)
class TwoWindowGravity:
    """``up_cam0`` (3,) unit "up" in the first camera's axes; ``covariance_rad2`` (3, 3) of
    its direction (small rotation, rank 2: across ``up_cam0``); ``sigma_rad`` its larger
    1-sigma; ``bias_cam_m_s2`` (3,) the estimated accelerometer bias (camera axes) and
    ``bias_sigma_m_s2`` (3,) its 1-sigma; ``turn_deg`` the angle of ``M``."""

    up_cam0: F64
    covariance_rad2: F64
    sigma_rad: float
    bias_cam_m_s2: F64
    bias_sigma_m_s2: F64
    turn_deg: float


def _skew(v: F64) -> F64:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def two_window_gravity(
    w0: StillWindow,
    w1: StillWindow,
    *,
    M_cam1_from_cam0: ArrayLike,
    M_covariance_rad2: ArrayLike,
    errors: ReadingErrors,
) -> TwoWindowGravity:
    """Gravity's direction at the first camera from the two windows (module docstring).

    ``M_covariance_rad2`` (3, 3): the error of the gyro's turn, a small rotation in the
    second camera's axes (`core.attitude_prior.slew_attitude_prior` with no initial error);
    ``errors``: the accelerometer's and the mounting's (`ReadingErrors`)."""
    M = np.asarray(M_cam1_from_cam0, dtype=np.float64).reshape(3, 3)
    S = np.asarray(M_covariance_rad2, dtype=np.float64).reshape(3, 3)
    e = errors

    def reading(w: StillWindow) -> F64:
        f = w.f_cam
        nl = e.nonlinearity * np.abs(f) * float(np.linalg.norm(f)) / e.full_scale_m_s2
        return w.cov_m2_s4 + np.eye(3) * e.matrix_sigma**2 * float(f @ f) + np.diag(nl**2)

    K = _skew(w1.f_cam)
    R0 = reading(w0)
    R1 = reading(w1) + K @ S @ K.T
    eye, zero = np.eye(3), np.zeros((3, 3))
    H = np.block([[eye, eye], [M, eye], [zero, eye]])
    z = np.concatenate([w0.f_cam, w1.f_cam, np.zeros(3)])
    W = np.zeros((9, 9))
    W[:3, :3] = np.linalg.inv(R0)
    W[3:6, 3:6] = np.linalg.inv(R1)
    W[6:, 6:] = eye / e.bias_prior_sigma_m_s2**2
    info = H.T @ W @ H
    P = np.linalg.inv(0.5 * (info + info.T))
    x = P @ (H.T @ W @ z)
    G0, b = x[:3], x[3:]
    n = float(np.linalg.norm(G0))
    u = G0 / n
    # A small rotation r of up moves it by r x u: the direction's covariance is that of
    # u x dG / |G| (rank 2, across u).
    Ku = _skew(u)
    C = Ku @ P[:3, :3] @ Ku.T / n**2
    if e.mount_covariance_rad2 is not None:
        C = C + Ku @ e.mount_covariance_rad2 @ Ku.T
    C = 0.5 * (C + C.T)
    angle = math.degrees(math.acos(float(np.clip(0.5 * (np.trace(M) - 1.0), -1.0, 1.0))))
    return TwoWindowGravity(
        up_cam0=u,
        covariance_rad2=C,
        sigma_rad=math.sqrt(max(float(np.linalg.eigvalsh(C)[-1]), 0.0)),
        bias_cam_m_s2=b,
        bias_sigma_m_s2=np.sqrt(np.maximum(np.diag(P[3:, 3:]), 0.0)),
        turn_deg=angle,
    )


@dataclass(frozen=True)
class SunObservation:
    """What the Sun image gave: the disc centroid ``uv_px`` (2,) with ``sigma_px``, and the
    reference directions (body frame): the Sun from the observer (unrefracted), the local
    vertical, and the atmosphere's lift at the Sun's elevation (0 on the Moon)."""

    uv_px: F64
    sigma_px: float
    sun_dir_body: F64
    up_body: F64
    refraction_lift_rad: float = 0.0


def still_window_after(
    t_ns: ArrayLike, gyro_rad_s: ArrayLike, t_image_ns: int, *, lead_s: float = 0.3,
    max_rate_std_rad_s: float = 0.01,
) -> NDArray[np.bool_] | str:  # fmt: skip
    """The samples of the still window at the horizon image: from ``lead_s`` before it to the
    record's end (the device is held still to expose), or why there is none."""
    t = np.asarray(t_ns, dtype=np.int64)
    m = t >= t_image_ns - round(lead_s * 1e9)
    n = int(np.count_nonzero(m))
    if n < MIN_SAMPLES:
        return f"only {n} IMU samples at the horizon image (at least {MIN_SAMPLES})"
    std = np.asarray(gyro_rad_s, dtype=np.float64)[m].std(axis=0, ddof=1)
    if float(std.max()) > max_rate_std_rad_s:
        return (f"the device moved at the horizon image (rate std "
                f"{math.degrees(float(std.max())):.2f} deg/s)")  # fmt: skip
    return m


def sun_attitude_two_windows(
    sun: SunObservation,
    camera: CameraModel,
    w0: StillWindow,
    w1: StillWindow,
    *,
    M_cam1_from_cam0: ArrayLike,
    M_covariance_rad2: ArrayLike,
    errors: ReadingErrors,
) -> tuple[SunGravityAttitude, TwoWindowGravity] | SunGravityFailed:
    """The Sun image's attitude with "up" from both still windows (`two_window_gravity`)."""
    g = two_window_gravity(w0, w1, M_cam1_from_cam0=M_cam1_from_cam0,
                           M_covariance_rad2=M_covariance_rad2, errors=errors)  # fmt: skip
    att = sun_gravity_attitude(sun.uv_px, sun_sigma_px=sun.sigma_px, camera=camera,
                               up_cam=g.up_cam0, gravity_sigma_rad=g.sigma_rad,
                               sun_dir_body=sun.sun_dir_body, up_body=sun.up_body,
                               refraction_lift_rad=sun.refraction_lift_rad,
                               gravity_covariance_rad2=g.covariance_rad2)  # fmt: skip
    if isinstance(att, SunGravityFailed):
        return att
    return att, g
