"""Lost-in-space star attitude: centroids -> identification -> attitude and focal-length fit.

`solve_star_attitude` returns a `StarAttitude` or a `StarAttitudeFailed` whose ``reason``
says what to do. Nothing here reads a clock: time the call from outside if needed.

Pipeline: centroids (pixels) are undistorted through the calibrated `CameraModel` and handed
to the pattern solver (`identify`), which names the stars and estimates the field of view.
The attitude is then fitted to the matched stars in pixels through the whole camera model,
with the focal length scaled from the solver's field of view and fitted too when the stars
support it (`camera_fit`). The result must pass two integrity tests before it is a success:

* match fraction: at least ``min_used_fraction`` of the identified stars fit the attitude
  (a fit on a small, self-consistent subset of the matches is how a wrong focal length or a
  partial mismatch gives a confident wrong answer);
* residual chi-square: the inliers' squared residuals over the modelled centroid sigmas
  (background and shot noise of each centroid, ``sigma_floor_px`` in quadrature, saturated
  stars at ``saturated_sigma_px``) must not be improbable under that noise model:
  ``P(chi2_dof >= chi2) >= min_chi2_probability``.

A fitted focal length further than ``max_focal_error`` from the calibration's fails too (the
calibration is for another lens or camera mode). Every result carries the fitted against the
calibrated field of view (`StarAttitudeDiagnostics`).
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
)
from horizon_nav.core.stars.camera_fit import FocalFit, FocalFitOptions, fit_attitude_and_focal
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
    CAMERA_MODEL = "camera_model"


@dataclass(frozen=True)
class StarAttitudeOptions:
    """Options of `solve_star_attitude`.

    ``centroids``, ``identify``, ``attitude``, ``focal``: the stages' options (``focal``: when
    the focal length is fitted, `camera_fit.FocalFitOptions`). ``min_stars`` (4): fewest
    centroids worth identifying (the pattern search needs 4). ``use_saturated`` (True):
    saturated stars take part in identification; in the attitude fit their sigma is
    ``saturated_sigma_px`` (0.5 px). ``sigma_floor_px`` (0.1 px): added in quadrature to every
    centroid's own sigma (unmodelled distortion, PSF asymmetry, catalogue errors).

    Integrity (module doc): ``min_used_fraction`` (0.75): fewest inliers of the fit as a
    fraction of the identified stars. ``min_chi2_probability`` (1e-6): smallest accepted
    probability of the inliers' residual chi-square under the modelled sigmas (about a
    reduced chi-square of 1.8 for 50 stars, 2.6 for 10). ``max_focal_error`` (0.15): largest
    accepted relative difference between the fitted and the calibrated focal length.
    """

    centroids: CentroidOptions = field(default_factory=CentroidOptions)
    identify: IdentifyOptions = field(default_factory=IdentifyOptions)
    attitude: AttitudeOptions = field(default_factory=AttitudeOptions)
    focal: FocalFitOptions = field(default_factory=FocalFitOptions)
    min_stars: int = 4
    use_saturated: bool = True
    saturated_sigma_px: float = 0.5
    sigma_floor_px: float = 0.1
    min_used_fraction: float = 0.75
    min_chi2_probability: float = 1e-6
    max_focal_error: float = 0.15

    def __post_init__(self) -> None:
        if self.min_stars < 2:
            raise ValueError(f"min_stars must be >= 2, got {self.min_stars}")
        if not self.saturated_sigma_px > 0.0:
            raise ValueError(f"saturated_sigma_px must be > 0, got {self.saturated_sigma_px}")
        if not self.sigma_floor_px >= 0.0:
            raise ValueError(f"sigma_floor_px must be >= 0, got {self.sigma_floor_px}")
        if not 0.0 <= self.min_used_fraction <= 1.0:
            raise ValueError(f"min_used_fraction must be in [0, 1], got {self.min_used_fraction}")
        if not 0.0 <= self.min_chi2_probability < 1.0:
            raise ValueError(
                f"min_chi2_probability must be in [0, 1), got {self.min_chi2_probability}"
            )
        if not self.max_focal_error > 0.0:
            raise ValueError(f"max_focal_error must be > 0, got {self.max_focal_error}")


@dataclass(frozen=True)
class StarAttitudeDiagnostics:
    """The fit against the calibration and the integrity tests.

    ``fov_rad``: horizontal field of view of the fitted camera (the calibration with the
    fitted focal length); ``fov_calibrated_rad``: the calibration's; ``fov_solver_rad``: the
    pattern solver's estimate (the fit's start). ``focal_scale``: fitted / calibrated focal
    length (1 when held); ``focal_scale_sigma``: its relative 1-sigma (0 when held);
    ``focal_fitted``: whether the stars determined it. ``used_fraction``: inliers / identified.
    ``chi2``, ``chi2_dof``, ``chi2_probability``: the residual test (``chi2_probability`` is
    ``P(chi2_dof >= chi2)``).
    """

    fov_rad: float
    fov_calibrated_rad: float
    fov_solver_rad: float
    focal_scale: float
    focal_scale_sigma: float
    focal_fitted: bool
    used_fraction: float
    chi2: float
    chi2_dof: int
    chi2_probability: float

    @property
    def focal_error(self) -> float:
        """Relative difference of the fitted focal length from the calibrated one."""
        return self.focal_scale - 1.0


@dataclass(frozen=True, eq=False)
class StarAttitude:
    """A star attitude.

    ``R_cam_from_icrs`` (3, 3): ``v_cam = R_cam_from_icrs @ v_icrs`` (camera axes OpenCV).
    ``covariance_rad2`` (3, 3): small-angle attitude error in camera axes (see `attitude`;
    the focal length's uncertainty included when it was fitted). ``n_centroids``: stars
    detected; ``n_matched``: stars identified; ``n_used``: inliers of the attitude fit;
    ``residual_rms_arcsec`` over those. ``centroids``, ``match``, ``fit``: the stages' results
    (``match.centroid_index`` indexes ``centroids``; ``fit.inlier`` and ``fit.residual_rad``
    follow ``match``). ``camera``: the calibration with the fitted focal length.
    ``diagnostics``: fitted against calibrated field of view, the integrity tests.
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
    camera: CameraModel
    diagnostics: StarAttitudeDiagnostics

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
    def fov_rad(self) -> float:
        """Fitted horizontal field of view (the calibrated one when the focal length is held)."""
        return self.diagnostics.fov_rad

    @property
    def sigma_rad(self) -> F64:
        """(3,) 1-sigma about camera x, y (pointing) and z (roll about the boresight)."""
        out: F64 = np.sqrt(np.diag(self.covariance_rad2))
        return out


@dataclass(frozen=True, eq=False)
class StarAttitudeFailed:
    """No attitude: ``failure`` (the kind), ``reason`` (what happened, what to do).
    ``diagnostics``: the fit's numbers when a fit was made and failed an integrity test."""

    failure: StarFailure
    reason: str
    n_centroids: int = 0
    centroids: Centroids | None = None
    match: StarMatch | None = None
    diagnostics: StarAttitudeDiagnostics | None = None


def _centroid_sigma_px(
    centroids: Centroids, index: NDArray[np.int64], opts: StarAttitudeOptions
) -> F64:
    sig_px = np.sqrt(0.5 * np.trace(centroids.cov_px2[index], axis1=1, axis2=2))
    sig_px = np.where(centroids.saturated[index], opts.saturated_sigma_px, sig_px)
    out: F64 = np.sqrt(sig_px**2 + opts.sigma_floor_px**2)
    return out


def _find_stars(
    img: NDArray[np.generic], options: StarAttitudeOptions
) -> tuple[Centroids, NDArray[np.int64]] | StarAttitudeFailed:
    """Centroids and the indices of the usable ones, or the failure."""
    cents = find_centroids(img, options.centroids)
    n = cents.count
    if cents.reason is not None:
        saturated = cents.saturated_fraction >= options.centroids.saturated_image_fraction
        kind = StarFailure.SATURATED if saturated else StarFailure.NO_STARS
        return StarAttitudeFailed(kind, cents.reason, n, cents)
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
    return cents, usable


def _identify(
    camera: CameraModel,
    database: StarDatabase,
    cents: Centroids,
    usable: NDArray[np.int64],
    options: StarAttitudeOptions,
    velocity: ArrayLike | None,
) -> StarMatch | StarAttitudeFailed:
    """Undistort the usable centroids and identify them (indices into ``cents``)."""
    n = cents.count
    try:
        xy = camera.pixel_to_normalized(cents.uv_px[usable])
    except CameraModelError as exc:
        return StarAttitudeFailed(
            StarFailure.CAMERA_MODEL,
            f"cannot undistort the centroids: {exc}; check the camera file's distortion",
            n,
            cents,
        )
    ident = identify_stars(
        xy,
        cents.flux_dn[usable],
        camera,
        database,
        options.identify,
        observer_velocity_icrs_m_s=velocity,
    )
    if isinstance(ident, IdentifyFailed):
        kind = StarFailure.TOO_FEW_STARS if ident.status == "too_few" else StarFailure.NO_MATCH
        return StarAttitudeFailed(kind, ident.reason, n, cents)
    return StarMatch(
        centroid_index=usable[ident.centroid_index],
        catalog_id=ident.catalog_id,
        v_icrs=ident.v_icrs,
        magnitude=ident.magnitude,
        R_cam_from_icrs_solver=ident.R_cam_from_icrs_solver,
        fov_rad=ident.fov_rad,
        probability=ident.probability,
        solver_rmse_arcsec=ident.solver_rmse_arcsec,
    )


def solver_focal_scale(camera: CameraModel, fov_rad: float) -> float:
    """The focal length (over the calibrated ``fx_px``) of the pattern solver's horizontal
    field of view ``fov_rad`` (its pinhole spans ``width_px`` at that field of view)."""
    if not 0.0 < fov_rad < math.pi:
        return math.nan
    return 0.5 * camera.width_px / math.tan(0.5 * fov_rad) / camera.fx_px


def _diagnostics(camera: CameraModel, match: StarMatch, fit: FocalFit) -> StarAttitudeDiagnostics:
    from scipy.special import gammaincc

    # P(chi2_dof >= chi2) = Q(dof / 2, chi2 / 2), the regularised upper incomplete gamma.
    p = float(gammaincc(0.5 * fit.dof, 0.5 * fit.chi2)) if fit.dof > 0 else math.nan
    return StarAttitudeDiagnostics(
        fov_rad=fit.camera.hfov_rad,
        fov_calibrated_rad=camera.hfov_rad,
        fov_solver_rad=match.fov_rad,
        focal_scale=fit.scale,
        focal_scale_sigma=fit.scale_sigma,
        focal_fitted=fit.scale_fitted,
        used_fraction=fit.solution.n_inliers / max(1, match.count),
        chi2=fit.chi2,
        chi2_dof=fit.dof,
        chi2_probability=p,
    )


def integrity_failure(
    diag: StarAttitudeDiagnostics, fit: FocalFit, n_matched: int, options: StarAttitudeOptions
) -> tuple[StarFailure, str] | None:
    """The first integrity test the fit fails (kind, reason), or None (module doc)."""
    used = fit.solution.n_inliers
    what = "one attitude and focal length" if fit.scale_fitted else "one attitude"
    if diag.used_fraction < options.min_used_fraction:
        return StarFailure.BAD_FIT, (
            f"only {used} of {n_matched} identified stars fit {what} (need "
            f"{options.min_used_fraction:.0%}): the identification or the camera model is "
            "doubtful; check the camera file (focal length, distortion) is for this lens and "
            "camera mode, and retake the image"
        )
    if fit.dof > 0 and not diag.chi2_probability >= options.min_chi2_probability:
        held = "" if fit.scale_fitted else " (focal length held at the calibration's)"
        return StarFailure.BAD_FIT, (
            f"the {used} stars' residuals ({fit.solution.rms_arcsec:.1f} arcsec rms) are "
            f"{math.sqrt(fit.solution.chi2_reduced):.1f} times what the centroid noise explains"
            f"{held} (chi-square probability {diag.chi2_probability:.1e} < "
            f"{options.min_chi2_probability:g}): the camera model does not fit these stars or "
            "the match is wrong; check or redo the camera calibration, and retake the image"
        )
    if abs(diag.focal_error) > options.max_focal_error:
        return StarFailure.CAMERA_MODEL, (
            f"the stars fit a focal length {100.0 * diag.focal_error:+.1f} % from the "
            f"calibration's (horizontal field of view {math.degrees(diag.fov_rad):.3f} deg, "
            f"calibrated {math.degrees(diag.fov_calibrated_rad):.3f} deg), more than "
            f"{options.max_focal_error:.0%}: the camera file is not for this lens or camera "
            "mode; use the right one or recalibrate"
        )
    return None


def solve_star_attitude(
    image: ArrayLike,
    camera: CameraModel,
    database: StarDatabase,
    options: StarAttitudeOptions = StarAttitudeOptions(),
    *,
    observer_velocity_icrs_m_s: ArrayLike | None = None,
) -> StarAttitude | StarAttitudeFailed:
    """Lost-in-space attitude from one star-field image (H, W), 16-bit grey normally.

    ``camera``: the calibrated model of the camera that took it (size must match the image;
    its distortion is undone before identification and in the fit; its focal length is the
    one the fit starts from and is compared with). ``database``: `load_star_database` for
    this camera. ``observer_velocity_icrs_m_s`` (3,): the observer's barycentric velocity
    (`frames.observer_velocity_icrs_m_s`); when given the catalogue directions are aberrated
    to apparent ones (up to ~20 arcsec), otherwise the attitude is the one that fits the
    catalogue directions as they are.
    """
    img = np.asarray(image)
    if img.ndim != 2 or img.shape != (camera.height_px, camera.width_px):
        raise CameraModelError(
            f"image shape {img.shape} does not match the camera model "
            f"({camera.height_px}, {camera.width_px}); use the calibration of this camera mode"
        )
    found = _find_stars(img, options)
    if isinstance(found, StarAttitudeFailed):
        return found
    cents, usable = found
    match = _identify(camera, database, cents, usable, options, observer_velocity_icrs_m_s)
    if isinstance(match, StarAttitudeFailed):
        return match
    n = cents.count
    v_ref = (
        match.v_icrs
        if observer_velocity_icrs_m_s is None
        else aberrate(match.v_icrs, observer_velocity_icrs_m_s)
    )
    fit = fit_attitude_and_focal(
        cents.uv_px[match.centroid_index],
        v_ref,
        _centroid_sigma_px(cents, match.centroid_index, options),
        camera,
        start_scale=solver_focal_scale(camera, match.fov_rad),
        options=options.focal,
        attitude=options.attitude,
    )
    if isinstance(fit, str):
        reason = f"{fit}: the identification is doubtful; retake the image"
        return StarAttitudeFailed(StarFailure.BAD_FIT, reason, n, cents, match)
    diag = _diagnostics(camera, match, fit)
    failed = integrity_failure(diag, fit, match.count, options)
    if failed is not None:
        return StarAttitudeFailed(failed[0], failed[1], n, cents, match, diag)
    return StarAttitude(
        R_cam_from_icrs=fit.solution.R_cam_from_icrs,
        covariance_rad2=fit.solution.covariance_rad2,
        n_centroids=n,
        n_matched=match.count,
        n_used=fit.solution.n_inliers,
        residual_rms_arcsec=fit.solution.rms_rad * ARCSEC_PER_RAD,
        centroids=cents,
        match=match,
        fit=fit.solution,
        camera=fit.camera,
        diagnostics=diag,
    )


def angle_between_rad(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Rotation angle (rad) of ``R_a @ R_b.T``."""
    M = np.asarray(R_a, dtype=np.float64) @ np.asarray(R_b, dtype=np.float64).T
    c = (np.trace(M) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, c)))
