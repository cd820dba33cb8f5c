"""Lost-in-space star attitude: centroids -> identification -> weighted Wahba attitude.

`solve_star_attitude` returns a `StarAttitude` or a `StarAttitudeFailed` whose ``reason``
says what to do. Nothing here reads a clock: time the call from outside if needed.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel, CameraModelError
from horizon_nav.core.stars.attitude import (
    ARCSEC_PER_RAD,
    AttitudeOptions,
    WahbaSolution,
    boresight_radec,
    roll_rad,
    solve_wahba,
)
from horizon_nav.core.stars.centroids import CentroidOptions, Centroids, find_centroids
from horizon_nav.core.stars.frames import aberrate
from horizon_nav.core.stars.identify import (
    IdentifyFailed,
    IdentifyOptions,
    StarDatabase,
    StarMatch,
    identify_stars,
)

F64 = NDArray[np.float64]


class StarFailure(enum.Enum):
    """Why a star attitude failed."""

    SATURATED = "saturated"
    NO_STARS = "no_stars"
    TOO_FEW_STARS = "too_few_stars"
    NO_MATCH = "no_match"
    BAD_FIT = "bad_fit"


@dataclass(frozen=True)
class StarAttitudeOptions:
    """Options of `solve_star_attitude`.

    ``centroids``, ``identify``, ``attitude``: the stages' options. ``min_stars`` (4): fewest
    centroids worth identifying (the pattern search needs 4). ``use_saturated`` (True):
    saturated stars take part in identification; in the attitude fit their sigma is
    ``saturated_sigma_px``. ``sigma_floor_px`` (0.1 px): added in quadrature to every
    centroid's own sigma (unmodelled distortion, PSF asymmetry, catalogue errors).
    """

    centroids: CentroidOptions = field(default_factory=CentroidOptions)
    identify: IdentifyOptions = field(default_factory=IdentifyOptions)
    attitude: AttitudeOptions = field(default_factory=AttitudeOptions)
    min_stars: int = 4
    use_saturated: bool = True
    saturated_sigma_px: float = 0.5
    sigma_floor_px: float = 0.1

    def __post_init__(self) -> None:
        if self.min_stars < 2:
            raise ValueError(f"min_stars must be >= 2, got {self.min_stars}")
        if not self.saturated_sigma_px > 0.0:
            raise ValueError(f"saturated_sigma_px must be > 0, got {self.saturated_sigma_px}")
        if not self.sigma_floor_px >= 0.0:
            raise ValueError(f"sigma_floor_px must be >= 0, got {self.sigma_floor_px}")


@dataclass(frozen=True, eq=False)
class StarAttitude:
    """A star attitude.

    ``R_cam_from_icrs`` (3, 3): ``v_cam = R_cam_from_icrs @ v_icrs`` (camera axes OpenCV).
    ``covariance_rad2`` (3, 3): small-angle attitude error in camera axes (see `attitude`).
    ``n_centroids``: stars detected; ``n_matched``: stars identified; ``n_used``: inliers of the
    attitude fit; ``residual_rms_arcsec`` over those. ``centroids``, ``match``, ``fit``: the
    stages' results (``match.centroid_index`` indexes ``centroids``; ``fit.inlier`` and
    ``fit.residual_rad`` follow ``match``).
    """

    R_cam_from_icrs: F64
    covariance_rad2: F64
    n_centroids: int
    n_matched: int
    n_used: int
    residual_rms_arcsec: float
    centroids: Centroids
    match: StarMatch
    fit: WahbaSolution

    @property
    def boresight_ra_rad(self) -> float:
        return boresight_radec(self.R_cam_from_icrs)[0]

    @property
    def boresight_dec_rad(self) -> float:
        return boresight_radec(self.R_cam_from_icrs)[1]

    @property
    def roll_rad(self) -> float:
        """Position angle of image up (camera -y) at the boresight, north through east."""
        return roll_rad(self.R_cam_from_icrs)

    @property
    def sigma_rad(self) -> F64:
        """(3,) 1-sigma about camera x, y (pointing) and z (roll about the boresight)."""
        out: F64 = np.sqrt(np.diag(self.covariance_rad2))
        return out


@dataclass(frozen=True, eq=False)
class StarAttitudeFailed:
    """No attitude: ``failure`` (the kind), ``reason`` (what happened, what to do)."""

    failure: StarFailure
    reason: str
    n_centroids: int = 0
    centroids: Centroids | None = None
    match: StarMatch | None = None


def _centroid_sigma_rad(
    camera: CameraModel, centroids: Centroids, index: NDArray[np.int64], opts: StarAttitudeOptions
) -> F64:
    sig_px = np.sqrt(0.5 * np.trace(centroids.cov_px2[index], axis1=1, axis2=2))
    sig_px = np.where(centroids.saturated[index], opts.saturated_sigma_px, sig_px)
    sig_px = np.sqrt(sig_px**2 + opts.sigma_floor_px**2)
    # Angular size of a pixel at each star: ~ 1 / f for the narrow fields of star cameras,
    # refined by the local scale cos^2 of the off-axis angle.
    uv = centroids.uv_px[index]
    rays = camera.unproject(uv)
    f_px = 0.5 * (camera.fx_px + camera.fy_px)
    out: F64 = sig_px * rays[:, 2] ** 2 / f_px
    return out


def solve_star_attitude(
    image: ArrayLike,
    camera: CameraModel,
    database: StarDatabase,
    options: StarAttitudeOptions = StarAttitudeOptions(),
    *,
    observer_velocity_icrs_m_s: ArrayLike | None = None,
) -> StarAttitude | StarAttitudeFailed:
    """Lost-in-space attitude from one star-field image (H, W), 16-bit grey normally.

    ``camera``: the calibrated model of the camera that took it (size must match the image).
    ``database``: `load_star_database` for this camera. ``observer_velocity_icrs_m_s`` (3,):
    the observer's barycentric velocity (`frames.observer_velocity_icrs_m_s`); when given the
    catalogue directions are aberrated to apparent ones (up to ~20 arcsec), otherwise the
    attitude is the one that fits the catalogue directions as they are.
    """
    img = np.asarray(image)
    if img.ndim != 2 or img.shape != (camera.height_px, camera.width_px):
        raise CameraModelError(
            f"image shape {img.shape} does not match the camera model "
            f"({camera.height_px}, {camera.width_px}); use the calibration of this camera mode"
        )
    cents = find_centroids(img, options.centroids)
    n = cents.count
    if cents.reason is not None:
        return StarAttitudeFailed(StarFailure.SATURATED, cents.reason, n, cents)
    usable = np.flatnonzero(~cents.saturated) if not options.use_saturated else np.arange(n)
    if n == 0:
        return StarAttitudeFailed(
            StarFailure.NO_STARS,
            f"no stars found above {options.centroids.threshold_sigma:g} sigma "
            f"(background {cents.background_dn:.0f} DN, noise {cents.noise_dn:.1f} DN, "
            f"{cents.n_hot_pixels} hot pixels rejected): lengthen the exposure, check the focus "
            "and the lens cap, and point at a dark sky away from the Sun, the Earth and the Moon",
            n,
            cents,
        )
    if usable.size < options.min_stars:
        return StarAttitudeFailed(
            StarFailure.TOO_FEW_STARS,
            f"only {usable.size} usable stars found (need {options.min_stars}; "
            f"{int(cents.saturated.sum())} saturated): lengthen the exposure, or shorten it if "
            "the stars are saturated, or widen the field of view",
            n,
            cents,
        )
    try:
        xy = camera.pixel_to_normalized(cents.uv_px[usable])
    except CameraModelError as exc:
        return StarAttitudeFailed(
            StarFailure.BAD_FIT, f"cannot undistort the centroids: {exc}", n, cents
        )
    ident = identify_stars(
        xy,
        cents.flux_dn[usable],
        camera,
        database,
        options.identify,
        observer_velocity_icrs_m_s=observer_velocity_icrs_m_s,
    )
    if isinstance(ident, IdentifyFailed):
        kind = StarFailure.TOO_FEW_STARS if ident.status == "too_few" else StarFailure.NO_MATCH
        return StarAttitudeFailed(kind, ident.reason, n, cents)
    index = usable[ident.centroid_index]
    match = StarMatch(
        centroid_index=index,
        catalog_id=ident.catalog_id,
        v_icrs=ident.v_icrs,
        magnitude=ident.magnitude,
        R_cam_from_icrs_solver=ident.R_cam_from_icrs_solver,
        fov_rad=ident.fov_rad,
        probability=ident.probability,
        solver_rmse_arcsec=ident.solver_rmse_arcsec,
    )
    v_cam = np.column_stack((xy[ident.centroid_index], np.ones(index.size)))
    v_ref = (
        match.v_icrs
        if observer_velocity_icrs_m_s is None
        else aberrate(match.v_icrs, observer_velocity_icrs_m_s)
    )
    sigma = _centroid_sigma_rad(camera, cents, index, options)
    fit = solve_wahba(v_cam, v_ref, sigma, options.attitude)
    if isinstance(fit, str):
        return StarAttitudeFailed(StarFailure.BAD_FIT, fit, n, cents, match)
    return StarAttitude(
        R_cam_from_icrs=fit.R_cam_from_icrs,
        covariance_rad2=fit.covariance_rad2,
        n_centroids=n,
        n_matched=match.count,
        n_used=fit.n_inliers,
        residual_rms_arcsec=fit.rms_rad * ARCSEC_PER_RAD,
        centroids=cents,
        match=match,
        fit=fit,
    )


def angle_between_rad(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Rotation angle (rad) of ``R_a @ R_b.T``."""
    M = np.asarray(R_a, dtype=np.float64) @ np.asarray(R_b, dtype=np.float64).T
    c = (np.trace(M) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, c)))
