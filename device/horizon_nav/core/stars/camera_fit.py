"""Attitude and focal-length scale from matched stars, through the full camera model.

Model: star ``i`` at pixel ``uv_i`` (centroid, sigma ``sigma_px_i``) is the catalogue direction
``r_i`` seen through the calibrated camera with its focal lengths (``fx, fy`` and the skew, the
whole 2 x 2 of K) multiplied by one common ``scale``: the ray ``b_i(scale) =
unproject_scale(uv_i)`` (K inverse, then the calibration's distortion undone, so a wrong focal
length also moves the undistortion as it does in the lens) equals ``R_cam_from_icrs @ r_i`` up
to noise. The unknowns are the attitude (3) and, when the match supports it, ``log(scale)``;
they are the weighted least-squares solution (Levenberg-Marquardt from the Wahba SVD start) of
the tangent-plane residuals over the per-star angular sigmas.

Angular sigma of a star: ``sigma_px / (scale f)``, divided by the local magnification of the
distortion (``sqrt |det d(distorted)/d(undistorted)|``) and by ``1 / cos^2`` of the off-axis
angle (the gnomonic pixel scale).

Covariance: ``(J^T J)^-1`` of the normalised residuals at the solution; the attitude block is
the marginal one (the scale's uncertainty included), small-angle rotation ``theta`` in camera
axes, ``v_cam_true = exp([theta]x) R_cam_from_icrs v_icrs``; scaled by the reduced
chi-square when that exceeds one (`AttitudeOptions.scale_covariance`).

Outliers follow `attitude.solve_wahba`: a residual beyond ``outlier_sigma`` (robustly scaled)
sigmas or ``max_residual_rad`` is dropped and the fit repeated.

The scale is fitted when at least ``focal_min_stars`` inliers determine it to
``focal_max_sigma`` (1-sigma, relative); otherwise it is held at the calibration's (1) and the
caller's chi-square test judges whether the calibration fits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.camera import CameraModel, CameraModelError
from horizon_nav.core.stars.attitude import (
    AttitudeOptions,
    WahbaSolution,
    residual_angles,
    wahba_svd,
)

F64 = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_RAYLEIGH_MEDIAN = math.sqrt(2.0 * math.log(2.0))
_DEFAULT_ATTITUDE = AttitudeOptions()


@dataclass(frozen=True)
class FocalFitOptions:
    """When `fit_attitude_and_focal` fits the focal-length scale.

    ``fit_focal`` (True): fit it when the match supports it; False holds the calibration's.
    ``focal_min_stars`` (6): fewest inlier stars for fitting it (with 6, 12 residuals carry 4
    unknowns). ``focal_max_sigma`` (0.005): the fitted scale's relative 1-sigma must be at most
    this (0.5 %), else the stars are too few or too close to the centre to measure it and the
    calibration's is kept. ``start_scale_limits`` ((0.7, 1.4)): a start value (the pattern
    solver's) outside these is not trusted and the calibration's (1) is the start.
    """

    fit_focal: bool = True
    focal_min_stars: int = 6
    focal_max_sigma: float = 0.005
    start_scale_limits: tuple[float, float] = (0.7, 1.4)

    def __post_init__(self) -> None:
        if self.focal_min_stars < 3:
            raise ValueError(f"focal_min_stars must be >= 3, got {self.focal_min_stars}")
        if not self.focal_max_sigma > 0.0:
            raise ValueError(f"focal_max_sigma must be > 0, got {self.focal_max_sigma}")
        lo, hi = self.start_scale_limits
        if not 0.0 < lo < 1.0 < hi:
            raise ValueError(f"start_scale_limits must bracket 1, got {self.start_scale_limits}")


@dataclass(frozen=True, eq=False)
class FocalFit:
    """Result of `fit_attitude_and_focal`.

    ``solution``: the attitude, covariance (scale marginalised), per-star residuals (all
    matches, outliers included), inliers and chi-square, as a `WahbaSolution`. ``scale``:
    fitted focal length / calibrated (1.0 when held). ``scale_sigma``: its relative 1-sigma
    (0 when held). ``scale_fitted``: whether it was fitted. ``scale_sigma_free``: the relative
    1-sigma a free fit gave (NaN when none was tried), which decided. ``camera``: the
    calibrated camera with the fitted scale applied. ``chi2``: sum of squared normalised
    residuals over the inliers (the modelled sigmas, before any scaling); ``dof``: ``2 m - 3``
    (``- 1`` with the scale). ``sigma_rad``: (N,) the angular sigmas used.
    """

    solution: WahbaSolution
    scale: float
    scale_sigma: float
    scale_fitted: bool
    scale_sigma_free: float
    camera: CameraModel
    chi2: float
    dof: int
    sigma_rad: F64


def with_focal_scale(camera: CameraModel, scale: float) -> CameraModel:
    """The camera with fx, fy and the skew multiplied by ``scale`` (principal point and
    distortion unchanged)."""
    return replace(
        camera,
        fx_px=camera.fx_px * scale,
        fy_px=camera.fy_px * scale,
        skew_px=camera.skew_px * scale,
    )


def angular_sigma_rad(camera: CameraModel, uv_px: F64, sigma_px: F64) -> F64:
    """(N,) angular 1-sigma of centroids with pixel sigma ``sigma_px`` (see module doc)."""
    xy = camera.pixel_to_normalized(uv_px)
    jac = camera.distortion.jacobian(xy)
    magnification = np.sqrt(np.abs(np.linalg.det(jac)))
    cos2 = 1.0 / (1.0 + np.sum(xy**2, axis=1))
    f_px = math.sqrt(camera.fx_px * camera.fy_px)
    out: F64 = sigma_px / f_px / magnification * cos2
    return out


def _tangent_basis(p: F64) -> tuple[F64, F64]:
    """Two unit vectors perpendicular to each row of ``p`` (N, 3)."""
    helper = np.where(np.abs(p[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = np.cross(p, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(p, e1)
    return e1, e2


@dataclass(frozen=True)
class _Problem:
    uv_px: F64
    v_ref: F64
    sigma_px: F64
    camera: CameraModel


def _solve(
    prob: _Problem, idx: NDArray[np.int64], R0: F64, scale0: float, free: bool
) -> tuple[F64, float, F64]:
    """Least squares on the stars ``idx``: (R, scale, covariance of (theta[, log s]))."""
    from scipy.optimize import least_squares  # local: a second to import, only fits need it
    from scipy.spatial.transform import Rotation

    cam0 = with_focal_scale(prob.camera, scale0)
    sigma = angular_sigma_rad(cam0, prob.uv_px[idx], prob.sigma_px[idx])
    p0 = prob.v_ref[idx] @ R0.T
    e1, e2 = _tangent_basis(p0)
    uv = prob.uv_px[idx]

    def residuals(x: F64) -> F64:
        s = scale0 * math.exp(x[3]) if free else scale0
        b = with_focal_scale(prob.camera, s).unproject(uv)
        p = p0 @ Rotation.from_rotvec(x[:3]).as_matrix().T
        d = b - p
        return np.concatenate((np.sum(d * e1, 1) / sigma, np.sum(d * e2, 1) / sigma))

    x0 = np.zeros(4 if free else 3)
    sol = least_squares(residuals, x0, method="lm", x_scale=1e-4, xtol=1e-12, ftol=1e-12)
    J = sol.jac
    cov = np.linalg.inv(J.T @ J)
    R = Rotation.from_rotvec(sol.x[:3]).as_matrix() @ R0
    scale = scale0 * math.exp(sol.x[3]) if free else scale0
    return R, scale, cov


def _fit_loop(
    prob: _Problem, scale: float, free: bool, attitude: AttitudeOptions
) -> tuple[F64, float, F64, F64, BoolArray] | str:
    """Fit, reject outliers, refit (up to ``max_iterations``): (R, scale, cov, sigma, inlier)."""
    n = prob.uv_px.shape[0]
    inlier = np.ones(n, dtype=np.bool_)
    sigma = angular_sigma_rad(with_focal_scale(prob.camera, scale), prob.uv_px, prob.sigma_px)
    b = with_focal_scale(prob.camera, scale).unproject(prob.uv_px)
    R = wahba_svd(b, prob.v_ref, 1.0 / sigma**2)
    for _ in range(attitude.max_iterations):
        idx = np.flatnonzero(inlier)
        R, scale, cov = _solve(prob, idx, R, scale, free)
        cam = with_focal_scale(prob.camera, scale)
        sigma = angular_sigma_rad(cam, prob.uv_px, prob.sigma_px)
        res = residual_angles(R, cam.unproject(prob.uv_px), prob.v_ref)
        z = res / sigma
        spread = max(1.0, float(np.median(z[inlier])) / _RAYLEIGH_MEDIAN)
        new = (z <= attitude.outlier_sigma * spread) & (res <= attitude.max_residual_rad)
        if np.count_nonzero(new) < attitude.min_stars:
            return (
                f"only {int(np.count_nonzero(new))} of {n} matched stars agree on one attitude "
                f"(need {attitude.min_stars})"
            )
        if np.array_equal(new, inlier):
            return R, scale, cov, sigma, inlier
        inlier = new
    idx = np.flatnonzero(inlier)
    R, scale, cov = _solve(prob, idx, R, scale, free)
    sigma = angular_sigma_rad(with_focal_scale(prob.camera, scale), prob.uv_px, prob.sigma_px)
    return R, scale, cov, sigma, inlier


def _finish(
    prob: _Problem,
    fitted: tuple[F64, float, F64, F64, BoolArray],
    free: bool,
    scale_sigma_free: float,
    attitude: AttitudeOptions,
) -> FocalFit:
    R, scale, cov_all, sigma, inlier = fitted
    cam = with_focal_scale(prob.camera, scale)
    res = residual_angles(R, cam.unproject(prob.uv_px), prob.v_ref)
    m = int(np.count_nonzero(inlier))
    dof = 2 * m - (4 if free else 3)
    chi2 = float(np.sum((res[inlier] / sigma[inlier]) ** 2))
    chi2_red = chi2 / dof if dof > 0 else math.nan
    cov = cov_all[:3, :3].copy()
    if attitude.scale_covariance and dof > 0 and chi2_red > 1.0:
        cov = cov * chi2_red
    cov = 0.5 * (cov + cov.T)
    w = 1.0 / sigma[inlier] ** 2
    solution = WahbaSolution(
        R_cam_from_icrs=R,
        covariance_rad2=cov,
        residual_rad=res,
        inlier=inlier,
        rms_rad=float(np.sqrt(np.mean(res[inlier] ** 2))),
        weighted_rms_rad=float(np.sqrt(np.sum(w * res[inlier] ** 2) / np.sum(w))),
        chi2_reduced=chi2_red,
    )
    scale_sigma = 0.0
    if free:
        scale_sigma = math.sqrt(cov_all[3, 3] * max(1.0, chi2_red if dof > 0 else 1.0))
    return FocalFit(
        solution=solution,
        scale=scale,
        scale_sigma=scale_sigma,
        scale_fitted=free,
        scale_sigma_free=scale_sigma_free,
        camera=cam,
        chi2=chi2,
        dof=dof,
        sigma_rad=sigma,
    )


def fit_attitude_and_focal(
    uv_px: F64,
    v_ref: F64,
    sigma_px: F64,
    camera: CameraModel,
    *,
    start_scale: float = 1.0,
    options: FocalFitOptions = FocalFitOptions(),
    attitude: AttitudeOptions = _DEFAULT_ATTITUDE,
) -> FocalFit | str:
    """Attitude (and focal scale) from matched stars; a string (the reason) when unsolvable.

    ``uv_px``: (N, 2) centroids, pixels. ``v_ref``: (N, 3) catalogue (or apparent) unit
    vectors, ICRS. ``sigma_px``: (N,) centroid 1-sigma, pixels. ``camera``: the calibration.
    ``start_scale``: the starting focal scale (the pattern solver's field of view, as a
    focal length over the calibrated one).
    """
    n = uv_px.shape[0]
    if n < attitude.min_stars:
        return f"{n} matched stars, need at least {attitude.min_stars}"
    lo, hi = options.start_scale_limits
    start = start_scale if lo <= start_scale <= hi and math.isfinite(start_scale) else 1.0
    prob = _Problem(uv_px, v_ref, sigma_px, camera)
    try:
        scale_sigma_free = math.nan
        if options.fit_focal and n >= options.focal_min_stars:
            free = _fit_loop(prob, start, True, attitude)
            if not isinstance(free, str):
                scale_sigma_free = math.sqrt(free[2][3, 3])
                supported = int(np.count_nonzero(free[4])) >= options.focal_min_stars
                if supported and scale_sigma_free <= options.focal_max_sigma:
                    return _finish(prob, free, True, scale_sigma_free, attitude)
        held = _fit_loop(prob, 1.0, False, attitude)
    except np.linalg.LinAlgError:
        return "the matched stars are collinear: the roll about them is not observable"
    except CameraModelError as exc:
        return f"cannot undistort the centroids at the fitted focal length: {exc}"
    if isinstance(held, str):
        return held
    return _finish(prob, held, False, scale_sigma_free, attitude)
