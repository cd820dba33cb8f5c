"""Attitude from matched star vectors: weighted Wahba problem (SVD), covariance, outliers.

Model: ``b_i = R_cam_from_icrs @ r_i`` up to noise, with ``b_i`` the measured unit rays in the
camera frame and ``r_i`` the catalogue unit vectors in ICRS; each star has an isotropic
angular sigma ``sigma_i`` (radians, perpendicular to the ray). The weighted least-squares
rotation (Wahba's problem, weights ``1 / sigma_i^2``) is solved in closed form by the SVD of
``B = sum w_i b_i r_i^T`` (Markley 1988).

Covariance (QUEST measurement model, Shuster 1981): the small rotation error ``theta`` in camera
axes, ``v_cam_true = exp([theta]x) R_cam_from_icrs v_icrs``, has covariance
``P = (sum w_i (I - b_i b_i^T))^-1`` rad^2, scaled by the reduced chi-square of the fit when
that exceeds one (the sigmas were optimistic).

Outliers: a match whose residual exceeds ``outlier_sigma`` times its sigma (scaled by the
robust spread of the normalised residuals) or ``max_residual_rad`` is dropped and the solution
repeated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

ARCSEC_PER_RAD = 180.0 * 3600.0 / math.pi
_RAYLEIGH_MEDIAN = math.sqrt(2.0 * math.log(2.0))


@dataclass(frozen=True)
class AttitudeOptions:
    """Options of `solve_wahba`.

    ``outlier_sigma`` (5): residuals beyond this many (robustly scaled) sigmas are outliers.
    ``max_residual_rad`` (120 arcsec): residuals beyond this are outliers whatever the sigma.
    ``min_stars`` (3): fewest inlier stars for a solution (2 determine it; 3 give a check).
    ``max_iterations`` (5): rounds of outlier rejection.
    ``scale_covariance`` (True): inflate the covariance by the reduced chi-square when > 1.
    """

    outlier_sigma: float = 5.0
    max_residual_rad: float = 120.0 / ARCSEC_PER_RAD
    min_stars: int = 3
    max_iterations: int = 5
    scale_covariance: bool = True

    def __post_init__(self) -> None:
        if not self.outlier_sigma > 0.0:
            raise ValueError(f"outlier_sigma must be > 0, got {self.outlier_sigma}")
        if not self.max_residual_rad > 0.0:
            raise ValueError(f"max_residual_rad must be > 0, got {self.max_residual_rad}")
        if self.min_stars < 2:
            raise ValueError(f"min_stars must be >= 2, got {self.min_stars}")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")


@dataclass(frozen=True, eq=False)
class WahbaSolution:
    """``R_cam_from_icrs`` (3, 3); ``covariance_rad2`` (3, 3), small-angle, camera axes;
    ``residual_rad`` (N,) angle between each measured ray and its rotated catalogue vector
    (all stars, outliers included); ``inlier`` (N,) bool; ``rms_rad`` over the inliers
    (unweighted); ``weighted_rms_rad`` (weights 1 / sigma^2, so dominated by the bright stars);
    ``chi2_reduced`` of the inliers (with the given sigmas, before any scaling)."""

    R_cam_from_icrs: F64
    covariance_rad2: F64
    residual_rad: F64
    inlier: BoolArray
    rms_rad: float
    weighted_rms_rad: float
    chi2_reduced: float

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inlier))

    @property
    def rms_arcsec(self) -> float:
        return self.rms_rad * ARCSEC_PER_RAD

    @property
    def weighted_rms_arcsec(self) -> float:
        return self.weighted_rms_rad * ARCSEC_PER_RAD


def _as_unit(v: ArrayLike, name: str) -> F64:
    a = np.asarray(v, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {a.shape}")
    n = np.linalg.norm(a, axis=1, keepdims=True)
    if not np.all(np.isfinite(a)) or np.any(n == 0.0):
        raise ValueError(f"{name} must hold finite non-zero vectors")
    out: F64 = a / n
    return out


def wahba_svd(b_cam: F64, r_icrs: F64, weight: F64) -> F64:
    """Rotation R minimising ``sum w_i |b_i - R r_i|^2`` (proper rotation, det +1)."""
    B = (weight[:, None, None] * b_cam[:, :, None] * r_icrs[:, None, :]).sum(axis=0)
    U, _, Vt = np.linalg.svd(B)
    d = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    R: F64 = U @ np.diag([1.0, 1.0, d if d != 0.0 else 1.0]) @ Vt
    return R


def residual_angles(R: F64, b_cam: F64, r_icrs: F64) -> F64:
    """(N,) angles (rad) between ``b_i`` and ``R r_i`` (atan2 form, accurate when small)."""
    p = r_icrs @ R.T
    cross = np.linalg.norm(np.cross(b_cam, p), axis=1)
    dot = np.sum(b_cam * p, axis=1)
    out: F64 = np.arctan2(cross, dot)
    return out


def solve_wahba(
    v_cam: ArrayLike,
    v_icrs: ArrayLike,
    sigma_rad: ArrayLike,
    options: AttitudeOptions = AttitudeOptions(),
) -> WahbaSolution | str:
    """Weighted attitude from N matched pairs; a string (the reason) when it cannot be solved.

    ``v_cam``: (N, 3) measured rays, camera frame. ``v_icrs``: (N, 3) catalogue directions.
    ``sigma_rad``: (N,) or scalar angular sigma per star.
    """
    b = _as_unit(v_cam, "v_cam")
    r = _as_unit(v_icrs, "v_icrs")
    if b.shape != r.shape:
        raise ValueError(f"v_cam {b.shape} and v_icrs {r.shape} must have the same shape")
    sigma = np.broadcast_to(np.asarray(sigma_rad, dtype=np.float64), (b.shape[0],)).copy()
    if not np.all(np.isfinite(sigma) & (sigma > 0.0)):
        raise ValueError("sigma_rad must be finite and > 0")
    n = b.shape[0]
    if n < options.min_stars:
        return f"{n} matched stars, need at least {options.min_stars}"
    w = 1.0 / sigma**2
    inlier = np.ones(n, dtype=np.bool_)
    R = wahba_svd(b, r, w)
    for _ in range(options.max_iterations):
        res = residual_angles(R, b, r)
        z = res / sigma
        # |2-D residual| / sigma is Rayleigh(1) for correct sigmas: median sqrt(2 ln 2).
        spread = max(1.0, float(np.median(z[inlier])) / _RAYLEIGH_MEDIAN)
        new = (z <= options.outlier_sigma * spread) & (res <= options.max_residual_rad)
        if np.count_nonzero(new) < options.min_stars:
            return (
                f"only {int(np.count_nonzero(new))} of {n} matched stars agree on one attitude "
                f"(need {options.min_stars}): the identification is doubtful; retake the image"
            )
        if np.array_equal(new, inlier):
            break
        inlier = new
        R = wahba_svd(b[inlier], r[inlier], w[inlier])
    res = residual_angles(R, b, r)
    bi, wi = b[inlier], w[inlier]
    info = (wi[:, None, None] * (np.eye(3)[None] - bi[:, :, None] * bi[:, None, :])).sum(axis=0)
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        return "the matched stars are collinear: the roll about them is not observable"
    m = int(np.count_nonzero(inlier))
    dof = 2 * m - 3
    chi2 = float(np.sum((res[inlier] / sigma[inlier]) ** 2))
    chi2_red = chi2 / dof if dof > 0 else math.nan
    if options.scale_covariance and dof > 0 and chi2_red > 1.0:
        cov = cov * chi2_red
    cov = 0.5 * (cov + cov.T)
    return WahbaSolution(
        R_cam_from_icrs=R,
        covariance_rad2=cov,
        residual_rad=res,
        inlier=inlier,
        rms_rad=float(np.sqrt(np.mean(res[inlier] ** 2))),
        weighted_rms_rad=float(np.sqrt(np.sum(wi * res[inlier] ** 2) / np.sum(wi))),
        chi2_reduced=chi2_red,
    )


def boresight_radec(R_cam_from_icrs: ArrayLike) -> tuple[float, float]:
    """(ra_rad in [0, 2 pi), dec_rad) of the camera's +z axis."""
    z_icrs = np.asarray(R_cam_from_icrs, dtype=np.float64)[2]
    ra = math.atan2(z_icrs[1], z_icrs[0]) % (2.0 * math.pi)
    dec = math.asin(max(-1.0, min(1.0, z_icrs[2])))
    return ra, dec


def roll_rad(R_cam_from_icrs: ArrayLike) -> float:
    """Roll in [0, 2 pi): the angle from celestial north at the boresight to the image's up
    direction (camera -y), positive from north through east (position angle of image up).
    Undefined (NaN) with the boresight at a celestial pole."""
    R = np.asarray(R_cam_from_icrs, dtype=np.float64)
    z = R[2]
    up = -R[1]
    north = np.array([0.0, 0.0, 1.0]) - z[2] * z
    nn = float(np.linalg.norm(north))
    if nn < 1e-12:
        return math.nan
    north /= nn
    east = np.cross(np.array([0.0, 0.0, 1.0]), z)  # direction of increasing RA
    east /= float(np.linalg.norm(east))
    return math.atan2(float(up @ east), float(up @ north)) % (2.0 * math.pi)
