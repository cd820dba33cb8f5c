"""Predicted covariance of a position fix from the horizon's geometry (issue 12, part 1).

A fix is a least-squares fit of normal pixel residuals (`profile_fit.residuals`): residual i of
observed horizon point i changes with the camera position by ``J_i`` (1 x 3 px/m) and with its
attitude by ``Jr_i`` (1 x 3 px/rad), ``J = n^T d(uv)/d(p)`` with the horizon point held fixed
(envelope theorem) and ``n`` the curve's normal, so motion along the horizon carries nothing.
Given the horizon points a camera would see, the predicted covariance is that of the
linearised estimator:

* estimated parameters ``theta`` with information ``H = sum_i w_i a_i a_i^T / s_i^2`` (+ priors),
* error sources that are not estimated, ``c`` with covariance ``S_c``, enter as a bias
  ("consider" covariance): ``C = H^-1 + H^-1 M S_c M^T H^-1``, ``M = sum_i w_i a_i b_i^T / s_i^2``.

The solvers (`locate_profile`):

* ``tdlt`` (translation-only, the product's default): ``theta`` = (east, north) on the ground
  (`ground_tangent_basis`: the user stands 1.7 m above the DEM). With ``refine_attitude`` (the
  device: `locate_bundle` refines within a 30" prior) the attitude's small rotation joins
  ``theta`` with the prior ``I / sigma_att^2``; without it the attitude error is a considered
  error. The DEM height error under the observer (it sets the camera's height) is considered.
* ``epnp`` / ``sqpnp`` (6-DOF): ``theta`` = (position, rotation) with no attitude prior (these
  solvers ignore the star attitude) plus the surface-height pseudo-measurement
  ``g^T p`` with variance ``surface_sigma_m^2 + sigma_dem(observer)^2``.

The error model (`ErrorModel`):

* pixel noise ``sigma_px`` per observed point (independent, isotropic; 0.1 px as in the batch);
* attitude error ``sigma_att`` per axis (30" as the device's fit prior);
* DEM resolution and the product's random vertical error (`core.dem.height_error`, the
  same model the fix weights its points with): a horizon point's height is off by
  ``sigma_h``, which moves its image across the curve by about ``f sigma_h / range`` px; points
  within one posting share that error. The same height error under the observer is a common
  error of the camera height.

``sigma_horizontal_m = sqrt(trace C_en)`` (the RMS horizontal error, as the batch reports it).
Validated against the batch Monte Carlo at fixed sites and headings (`horizon_nav.planner`,
BENCHMARKS.md). Refraction is left out of the Jacobian (its effect on the geometry is second
order); the horizon points themselves come from the prediction, which includes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.height_error import (
    dem_pixel_variance,
    height_sigma_m,
    points_per_posting,
    terrain_slope,
    weighted_variance,
)
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_enu_from_body_radial, body_to_geodetic
from horizon_nav.core.pnp._inputs import project_with_jacobian
from horizon_nav.core.pnp.pose import skew
from horizon_nav.core.profile_fit.ground import ground_tangent_basis, height_gradient
from horizon_nav.core.profile_fit.normals import curve_normals

F64 = NDArray[np.float64]
Solver = Literal["tdlt", "epnp", "sqpnp"]
ARCSEC = math.pi / (180.0 * 3600.0)


@dataclass(frozen=True)
class ErrorModel:
    """What the prediction assumes (module docstring).

    ``pixel_sigma_px`` (0.1): observed pixel noise. ``attitude_sigma_arcsec`` (30): attitude
    error per axis. ``refine_attitude`` (True, as the device): TDLT refines the attitude within
    that prior; False holds it (its error becomes position error). ``dem_error`` (True): the
    DEM resolution term; ``dem_posting_m`` (None: the terrain's finest posting);
    ``dem_vertical_sigma_m`` (0): the product's random vertical error (`core.dem.height_error`).
    ``surface_sigma_m`` (1.0): the height pseudo-measurement of the 6-DOF fixes.
    ``observed_points`` (512): horizon points observed across the horizontal FOV (evenly in
    azimuth, as the batch). ``min_points`` (16): fewer in the image is no fix (inf sigma).
    """

    pixel_sigma_px: float = 0.1
    attitude_sigma_arcsec: float = 30.0
    refine_attitude: bool = True
    dem_error: bool = True
    dem_posting_m: float | None = None
    dem_vertical_sigma_m: float = 0.0
    surface_sigma_m: float = 1.0
    observed_points: int = 512
    min_points: int = 16

    def __post_init__(self) -> None:
        if not (self.pixel_sigma_px > 0.0 and math.isfinite(self.pixel_sigma_px)):
            raise ValueError(f"pixel_sigma_px must be > 0, got {self.pixel_sigma_px}")
        if not (self.attitude_sigma_arcsec >= 0.0 and math.isfinite(self.attitude_sigma_arcsec)):
            raise ValueError(
                f"attitude_sigma_arcsec must be >= 0, got {self.attitude_sigma_arcsec}"
            )
        if self.dem_posting_m is not None and not self.dem_posting_m > 0.0:
            raise ValueError(f"dem_posting_m must be > 0 or None, got {self.dem_posting_m}")
        if not self.surface_sigma_m > 0.0:
            raise ValueError(f"surface_sigma_m must be > 0, got {self.surface_sigma_m}")
        if self.observed_points < 2 or self.min_points < 3:
            raise ValueError("observed_points must be >= 2 and min_points >= 3")

    @property
    def attitude_sigma_rad(self) -> float:
        return self.attitude_sigma_arcsec * ARCSEC


@dataclass(frozen=True)
class FixPrediction:
    """Predicted fix quality for one pose.

    ``covariance_en_m2`` (2, 2) east/north (NaN when unobservable), ``sigma_horizontal_m``
    (sqrt of its trace; inf when there is no fix: ``reason`` says why), ``n_points`` observed
    points in the image, and the parts: ``sigma_pixel_m`` (pixel noise alone, attitude known),
    ``sigma_no_dem_m`` (pixel noise and attitude, a perfect DEM).
    """

    covariance_en_m2: F64
    sigma_horizontal_m: float
    n_points: int
    sigma_pixel_m: float
    sigma_no_dem_m: float
    reason: str | None = None

    @property
    def ok(self) -> bool:
        return self.reason is None


def _failed(n: int, reason: str) -> FixPrediction:
    nan = np.full((2, 2), np.nan)
    return FixPrediction(nan, math.inf, n, math.inf, math.inf, reason)


@dataclass(frozen=True)
class SiteGeometry:
    """What every heading at one site shares: the camera position, its ground basis, height
    gradient and radial frame, the DEM posting and error under the observer."""

    p_body: F64
    basis_en: F64  # (3, 2) ground_tangent_basis
    height_gradient: F64  # (3,)
    R_enu_from_body: F64
    posting_m: float
    observer_dem_sigma_m: float  # 0 without the DEM term


def site_geometry(terrain: Terrain, p_body: ArrayLike, model: ErrorModel) -> SiteGeometry:
    p = np.asarray(p_body, dtype=np.float64).reshape(3)
    posting = model.dem_posting_m or terrain.pixel_size_m
    sig0 = 0.0
    if model.dem_error:
        lat, lon, _h = body_to_geodetic(p, terrain.body)
        slope0 = terrain_slope(terrain, lat, lon, posting)
        sig0 = float(height_sigma_m(posting, slope0, model.dem_vertical_sigma_m)[0])
    return SiteGeometry(
        p_body=p,
        basis_en=ground_tangent_basis(terrain, p),
        height_gradient=height_gradient(terrain, p),
        R_enu_from_body=R_enu_from_body_radial(p),
        posting_m=posting,
        observer_dem_sigma_m=sig0,
    )


def predict_fix(
    site: SiteGeometry,
    *,
    camera: CameraModel,
    R_cam_from_body: ArrayLike,
    points_body: ArrayLike,
    slope: ArrayLike | None = None,
    point_weight: float = 1.0,
    spacing_rad: float | None = None,
    solver: Solver = "tdlt",
    model: ErrorModel = ErrorModel(),
) -> FixPrediction:
    """Predicted covariance of a fix from the horizon points (M, 3) a camera at ``site.p_body``
    with attitude ``R_cam_from_body`` sees (module docstring).

    ``slope`` (M,): |grad h| of the DEM at the points (needed with the DEM term; 0 if None).
    ``point_weight``: observed points each given point stands for (1 when the points are the
    observed ones; a coarser sweep stands for more). ``spacing_rad``: azimuth between observed
    points (default: the horizontal FOV over ``model.observed_points``). Points behind the
    camera or outside the image are dropped.
    """
    if solver not in ("tdlt", "epnp", "sqpnp"):
        raise ValueError(f"solver must be 'tdlt', 'epnp' or 'sqpnp', got {solver!r}")
    R = np.asarray(R_cam_from_body, dtype=np.float64).reshape(3, 3)
    X = np.asarray(points_body, dtype=np.float64).reshape(-1, 3)
    s = np.zeros(X.shape[0]) if slope is None else np.asarray(slope, dtype=np.float64).ravel()
    p_cam = (X - site.p_body) @ R.T
    with np.errstate(invalid="ignore"):
        front = np.isfinite(p_cam).all(axis=1) & (p_cam[:, 2] > 0.0)
    p_cam, X, s = p_cam[front], X[front], s[front]
    uv, J_cam, _z = project_with_jacobian(camera, p_cam)
    inside = camera.in_image(uv) & np.isfinite(J_cam).all(axis=(1, 2))
    p_cam, X, s, uv, J_cam = p_cam[inside], X[inside], s[inside], uv[inside], J_cam[inside]
    n_obs = round(point_weight * X.shape[0])
    if n_obs < model.min_points:
        return _failed(
            n_obs, f"{n_obs} observed horizon points in the image (< {model.min_points})"
        )
    try:
        normals = curve_normals(uv)
    except ValueError as exc:
        return _failed(n_obs, f"horizon curve: {exc}")
    # Residual rows (module docstring): camera move, camera turn, DEM height of the point.
    Jp = -np.einsum("ni,nij,jk->nk", normals, J_cam, R)  # px/m, body
    Jr = -np.einsum("ni,nij,njk->nk", normals, J_cam, skew(p_cam))  # px/rad
    up_pts = X / np.linalg.norm(X, axis=1, keepdims=True)
    Jh = np.einsum("ni,nij,nj->n", normals, J_cam, up_pts @ R.T)  # px per m of height
    var = np.full(X.shape[0], model.pixel_sigma_px**2)
    var_no_dem = var.copy()
    if model.dem_error:
        spacing = spacing_rad or camera.hfov_rad / max(model.observed_points - 1, 1)
        rng = np.linalg.norm(X - site.p_body, axis=1)
        per_posting = points_per_posting(site.posting_m, rng, spacing)
        sig_h = height_sigma_m(site.posting_m, s, model.dem_vertical_sigma_m)
        var = weighted_variance(model.pixel_sigma_px, dem_pixel_variance(Jh, sig_h), per_posting)
    w = point_weight / var
    w0 = point_weight / var_no_dem
    up = site.R_enu_from_body[2]
    att = model.attitude_sigma_rad
    if solver == "tdlt":
        A = Jp @ site.basis_en  # (M, 2)
        Jz = Jp @ up  # camera height
        full = _tdlt(A, Jr, Jz, w, att, site.observer_dem_sigma_m, model.refine_attitude)
        no_dem = _tdlt(A, Jr, Jz, w0, att, 0.0, model.refine_attitude)
        pix = _tdlt(A, Jr, Jz, w0, 0.0, 0.0, False)
    else:
        g = site.height_gradient
        R_en = site.R_enu_from_body[:2]
        s_surf = model.surface_sigma_m
        full = _six_dof(Jp, Jr, w, g, math.hypot(s_surf, site.observer_dem_sigma_m), R_en)
        no_dem = _six_dof(Jp, Jr, w0, g, s_surf, R_en)
        pix = no_dem  # the 6-DOF solve does not use the attitude
    if full is None or no_dem is None or pix is None:
        return _failed(n_obs, "the horizon does not constrain the position (singular information)")
    return FixPrediction(
        covariance_en_m2=full,
        sigma_horizontal_m=_sigma(full),
        n_points=n_obs,
        sigma_pixel_m=_sigma(pix),
        sigma_no_dem_m=_sigma(no_dem),
    )


def predict_view(
    terrain: Terrain,
    *,
    camera: CameraModel,
    p_cam_body: ArrayLike,
    R_cam_from_body: ArrayLike,
    points_body: ArrayLike,
    solver: Solver = "tdlt",
    model: ErrorModel = ErrorModel(),
) -> FixPrediction:
    """`predict_fix` for the observed horizon points (M, 3) themselves (e.g. the in-image
    points of `predict_camera_horizon`), with the site and the DEM slopes from ``terrain``."""
    X = np.asarray(points_body, dtype=np.float64).reshape(-1, 3)
    site = site_geometry(terrain, p_cam_body, model)
    slope = None
    if model.dem_error and X.shape[0]:
        lat, lon, _h = body_to_geodetic(X, terrain.body)
        slope = terrain_slope(terrain, lat, lon, site.posting_m)
    return predict_fix(site, camera=camera, R_cam_from_body=R_cam_from_body, points_body=X,
                       slope=slope, solver=solver, model=model)  # fmt: skip


def _sigma(C: F64) -> float:
    return math.sqrt(max(float(np.trace(C)), 0.0))


def _inverse(H: F64) -> F64 | None:
    d = np.sqrt(np.clip(np.diag(H), 0.0, None))
    if not np.all(d > 0.0):
        return None
    Hs = H / np.outer(d, d)  # Jacobi scaling: metres and radians
    eig = np.linalg.eigvalsh(Hs)
    if eig[0] <= eig[-1] * 1e-14:
        return None
    out: F64 = np.linalg.inv(Hs) / np.outer(d, d)
    return 0.5 * (out + out.T)


def _tdlt(A: F64, Jr: F64, Jz: F64, w: F64, att: float, sig_z: float, refine: bool) -> F64 | None:
    """(2, 2) east/north covariance of the fit on the ground (module docstring)."""
    if refine and att > 0.0:
        E = np.concatenate((A, Jr), axis=1)
        H = (E * w[:, None]).T @ E
        H[2:, 2:] += np.eye(3) / att**2
        cons = Jz[:, None]
        S = np.array([[sig_z**2]])
    else:
        E = A
        H = (E * w[:, None]).T @ E
        cons = np.concatenate((Jr, Jz[:, None]), axis=1)
        S = np.diag([att**2, att**2, att**2, sig_z**2])
    Hi = _inverse(H)
    if Hi is None:
        return None
    K = Hi @ ((E * w[:, None]).T @ cons)
    C = Hi + K @ S @ K.T
    out: F64 = 0.5 * (C[:2, :2] + C[:2, :2].T)
    return out


def _six_dof(Jp: F64, Jr: F64, w: F64, g: F64, sig_surf: float, R_en: F64) -> F64 | None:
    """(2, 2) east/north covariance of the 6-DOF solve with the surface height fused."""
    E = np.concatenate((Jp, Jr), axis=1)
    H = (E * w[:, None]).T @ E
    H[:3, :3] += np.outer(g, g) / sig_surf**2
    Hi = _inverse(H)
    if Hi is None:
        return None
    C = R_en @ Hi[:3, :3] @ R_en.T
    out: F64 = 0.5 * (C + C.T)
    return out
