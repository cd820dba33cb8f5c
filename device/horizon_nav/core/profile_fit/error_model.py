"""The fit's error sources beyond pixel noise: the map is not the truth, the camera's
calibration is a little off.

* **DEM** (`core.dem.height_error`, the planner's model): each observed point's variance is
  ``sigma_px^2 + m_i (J_h sigma_h)^2``, kept as a relative weight ``omega_i = sigma_px^2 /
  v_i``. The fit itself weights its points by pixel noise (``dem_weights`` False): the
  covariance is then the sandwich ``H^-1 (sum_i w_i^2 a_i a_i^T v_i) H^-1``, which holds the
  DEM's errors whatever the weights. The same height error under the observer moves the
  camera's height: a considered error (below).
* **Camera**: focal length (ppm, from calibration plus thermal drift), principal point (px) and
  the radial term k1 are not estimated; each moves every point of the horizon together, so they
  enter the covariance as a bias (a "consider" covariance) through the sensitivity of the
  normal residuals: ``C = H^-1 + H^-1 M S M^T H^-1``, ``M = sum_i w_i a_i b_i^T``.

The attitude is estimated with the position when it has a prior (`ProfileFitOptions`), so the
part of a principal-point or focal error that looks like a turn is absorbed by it, and the
consider term holds only what is left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.height_error import (
    dem_pixel_variance,
    height_sigma_m,
    points_per_posting,
    residual_test_moments,
    scaled_chi2,
    terrain_slope,
    weighted_variance,
)
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import body_to_geodetic
from horizon_nav.core.profile_fit.cost import residual_statistic
from horizon_nav.core.profile_fit.residuals import ProfileResiduals

F64 = NDArray[np.float64]
PPM = 1e-6
# A horizon whose median range is under this many map resolutions is relief the map does not
# hold (`core.integrity.assess.near_horizon_test`, where the figure is measured).
NEAR_HORIZON_RESOLUTIONS = 2.0


@dataclass(frozen=True)
class FitErrorModel:
    """``dem_error`` (True): count the DEM's height error at each point's slope in the
    covariance and the residual test; ``dem_weights`` (False): also weight the fit's points by
    it (the generalised least-squares estimate: efficient when the map's errors are as
    modelled, but the near ridges that put the descent in the right valley lose their pull:
    on rugged Earth terrain the fit then lands in wrong valleys); ``dem_polish`` (True; when:
    `polishes`): once the search (pixel weights) has chosen its valley, descend once more
    from there weighted by the DEM model, so that near ridges, whose unmapped relief moves
    them most in the image, no longer pull the position (the covariance stays the
    pixel-weighted sandwich);
    ``dem_variance_floor`` (0.5): the least fraction of that modelled variance the covariance
    keeps when the residuals show a smaller one (`dem_variance_scale`);
    ``dem_posting_m`` (None: the terrain's finest posting); ``dem_vertical_sigma_m`` (0): the
    product's stated random vertical error (`core.dem.accuracy`); ``map_resolution_m`` (None:
    unknown) the smallest wavelength the map resolves, where it was measured with that error
    (`core.dem.roughness`): a horizon much nearer than it is not on the map
    (`core.integrity.assess.near_horizon_test`). Camera (1 sigma, not
    estimated): ``focal_sigma_ppm``, ``principal_point_sigma_px``, ``k1_sigma``.
    ``near_occlusion`` (True; when: `occlusion`): ground nearer than the map resolves may
    hide the mapped horizon (`profile_fit.occlusion`)."""

    dem_error: bool = True
    dem_weights: bool = False
    dem_polish: bool = True
    dem_variance_floor: float = 0.1
    dem_posting_m: float | None = None
    dem_vertical_sigma_m: float = 0.0
    map_resolution_m: float | None = None
    focal_sigma_ppm: float = 0.0
    principal_point_sigma_px: float = 0.0
    k1_sigma: float = 0.0
    near_occlusion: bool = True

    def __post_init__(self) -> None:
        for name in ("dem_vertical_sigma_m", "focal_sigma_ppm", "principal_point_sigma_px",
                     "k1_sigma"):  # fmt: skip
            v = getattr(self, name)
            if not (v >= 0.0 and math.isfinite(v)):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")
        if self.map_resolution_m is not None and not self.map_resolution_m > 0.0:
            raise ValueError(f"map_resolution_m must be > 0 or None, got {self.map_resolution_m}")
        if self.dem_posting_m is not None and not self.dem_posting_m > 0.0:
            raise ValueError(f"dem_posting_m must be > 0 or None, got {self.dem_posting_m}")

    @property
    def polishes(self) -> bool:
        """Whether the fit polishes (``dem_polish``): only when the map is known to differ
        from the ground (a stated vertical error). With the slope term alone the map is the
        ground between postings, pixel weights are the efficient ones, and the polish only
        loses accuracy (planner validation on GLD100: 0.84 m Monte Carlo sigma against
        0.49 m without it)."""
        return self.dem_error and self.dem_polish and self.dem_vertical_sigma_m > 0.0

    @property
    def occlusion(self) -> bool:
        """Whether the fit allows for near ground hiding the horizon (``near_occlusion``):
        only where the map is known to differ from the ground (a stated vertical error);
        where the map is the ground nothing it lacks stands in front of its horizon."""
        return self.near_occlusion and self.dem_vertical_sigma_m > 0.0

    @property
    def camera_covariance(self) -> F64:
        """(4, 4) of (focal fraction, cx px, cy px, k1)."""
        return np.diag(np.square([self.focal_sigma_ppm * PPM, self.principal_point_sigma_px,
                                  self.principal_point_sigma_px, self.k1_sigma]))  # fmt: skip


@dataclass(frozen=True)
class PointErrors:
    """Per observed point: the relative weight ``omega`` (N,), the DEM's marginal variance
    (N,) px^2 and the points per posting (N,); ``observer_sigma_m`` the DEM error under the
    camera."""

    omega: F64
    dem_var_px2: F64
    per_posting: F64
    observer_sigma_m: float


def point_errors(
    terrain: Terrain,
    res: ProfileResiduals,
    uv_px: F64,
    camera: CameraModel,
    pixel_sigma_px: float,
    model: FitErrorModel,
) -> PointErrors:
    """The DEM part of each point's variance at the residuals ``res`` (module docstring)."""
    n = res.ok.size
    if not model.dem_error or res.J_height is None or res.n_ok == 0:
        return PointErrors(np.ones(n), np.zeros(n), np.ones(n), model.dem_vertical_sigma_m)
    posting = model.dem_posting_m or terrain.pixel_size_m
    idx = np.flatnonzero(res.ok)
    X = res.points_body[idx]
    lat, lon, _h = body_to_geodetic(X, terrain.body)
    slope = np.zeros(n)
    slope[idx] = terrain_slope(terrain, lat, lon, posting)
    rng = np.full(n, np.inf)
    rng[idx] = np.linalg.norm(X - res.p_body, axis=1)
    spacing = _pixel_spacing_rad(uv_px, camera)
    m = np.where(res.ok, points_per_posting(posting, rng, spacing), 1.0)
    sig_h = height_sigma_m(posting, slope, model.dem_vertical_sigma_m)
    d = np.where(res.ok, dem_pixel_variance(res.J_height, sig_h), 0.0)
    v = weighted_variance(pixel_sigma_px, d, m)
    lat0, lon0, _ = body_to_geodetic(res.p_body, terrain.body)
    s0 = float(terrain_slope(terrain, lat0, lon0, posting)[0])
    sig0 = float(height_sigma_m(posting, np.array([s0]), model.dem_vertical_sigma_m)[0])
    return PointErrors(pixel_sigma_px**2 / v, d, m, sig0)


def _pixel_spacing_rad(uv_px: F64, camera: CameraModel) -> float:
    """Median angle between neighbouring observed pixels (rad)."""
    if uv_px.shape[0] < 2:
        return camera.hfov_rad
    step = np.linalg.norm(np.diff(uv_px, axis=0), axis=1)
    return float(np.median(step)) / camera.fx_px


def camera_sensitivity(res: ProfileResiduals, camera: CameraModel) -> F64:
    """(N, 4) d r / d (focal fraction, cx, cy, k1) at the predicted points (0 where not ok)."""
    n = res.ok.size
    if res.gain is None or res.R_cam_from_body is None or res.n_ok == 0:
        return np.zeros((n, 4))
    p_cam = (np.where(res.ok[:, None], res.points_body, 0.0) - res.p_body) @ res.R_cam_from_body.T
    z = np.where(res.ok, p_cam[:, 2], 1.0)
    x, y = p_cam[:, 0] / z, p_cam[:, 1] / z
    f = np.array([camera.fx_px, camera.fy_px])
    xy = np.stack((x, y), axis=1)
    duv = np.empty((n, 2, 4))
    duv[:, :, 0] = f * xy  # u - cx = fx x: a fractional focal change scales it
    duv[:, :, 1] = np.array([1.0, 0.0])
    duv[:, :, 2] = np.array([0.0, 1.0])
    duv[:, :, 3] = f * xy * (x * x + y * y)[:, None]
    b = np.einsum("ni,nik->nk", res.gain, duv)
    out: F64 = np.where(res.ok[:, None], b, 0.0)
    return out


def consider_covariance(H_inv: F64, A: F64, w: F64, b: F64, S: F64) -> F64:
    """``H^-1 M S M^T H^-1`` with ``M = sum_i w_i a_i b_i^T`` (A (N, p), b (N, q))."""
    M = (A * w[:, None]).T @ b
    K = H_inv @ M
    out: F64 = K @ S @ K.T
    return 0.5 * (out + out.T)


def dem_variance_scale(
    res: ProfileResiduals,
    pe: PointErrors,
    pixel_sigma_px: float,
    huber_k: float,
    n_params: int,
    floor: float,
) -> float:
    """The fraction of the modelled DEM variance the residuals support, in [``floor``, 1].

    The model (slope times posting) is an upper bound: a smooth surface departs from its
    bilinear DEM by much less. The residuals measure it (one variance component, as Helmert's
    estimate): with ``T`` the residual statistic and ``c chi2(nu)`` its distribution under the
    model (`residual_test_moments`), the 95 % upper bound of the ratio of the true to the
    modelled ``E[T]`` is ``(T / E[T]) nu / chi2_0.05(nu)``; the DEM part is scaled to match it.
    An upper bound, so that a fix whose residuals are small by chance does not shrink its
    covariance. Never above 1: larger residuals are for the residual test to judge.
    """  # fmt: skip
    from horizon_nav.core.chi2 import chi2_ppf

    ok = res.ok
    if not ok.any() or not np.any(pe.dem_var_px2[ok] > 0.0):
        return 1.0
    d, m = pe.dem_var_px2[ok], pe.per_posting[ok]
    s2 = pixel_sigma_px**2
    v = s2 + m * d
    mean, var = residual_test_moments(pixel_sigma_px, d, m)
    c, nu = scaled_chi2(mean, var, n_params)
    mean_f = c * nu
    T = residual_statistic(res, huber_k, pixel_sigma_px, pe.omega)
    g_up = (T / mean_f) * nu / float(chi2_ppf(0.05, nu))
    P, D = float(np.sum(s2 / v)), float(np.sum(d / v))
    f = (g_up * mean - P) / D
    return float(min(1.0, max(floor, f)))


def scaled_point_weights(pe: PointErrors, pixel_sigma_px: float, scale: float) -> F64:
    """(N,) relative weights with the DEM part of each variance times ``scale``."""
    s2 = pixel_sigma_px**2
    out: F64 = s2 / (s2 + scale * pe.per_posting * pe.dem_var_px2)
    return out


def residual_test(
    res: ProfileResiduals,
    pe: PointErrors | None,
    pixel_sigma_px: float,
    huber_k: float,
    n_params: int,
    false_alarm: float,
) -> tuple[float, float, int]:
    """(statistic, threshold, effective dof) of the residual test (`core.integrity.assess`):
    ``T`` the Huber-clipped sum of squared residuals normalised by the model's variances, its
    threshold the ``1 - false_alarm`` quantile of the scaled chi-square with the moments of
    `residual_test_moments` less the fitted parameters (Satterthwaite)."""  # fmt: skip
    from horizon_nav.core.chi2 import chi2_isf

    if res.n_ok <= n_params:
        return math.inf, math.nan, 0
    ok = res.ok
    T = residual_statistic(res, huber_k, pixel_sigma_px, None if pe is None else pe.omega)
    if pe is None:
        mean, var = float(ok.sum()), 2.0 * float(ok.sum())
    else:
        mean, var = residual_test_moments(pixel_sigma_px, pe.dem_var_px2[ok], pe.per_posting[ok])
    c, nu = scaled_chi2(mean, var, n_params)
    return T, float(c * chi2_isf(false_alarm, nu)), round(nu)


def horizon_range_m(res: ProfileResiduals) -> float:
    """The median range (m) of the predicted horizon points at ``res`` (inf without any)."""
    if not res.ok.any():
        return math.inf
    return float(np.median(np.linalg.norm(res.points_body[res.ok] - res.p_body, axis=1)))


def nearer_than_resolved(res: ProfileResiduals, map_resolution_m: float | None) -> bool:
    """The horizon at ``res`` is nearer than ``NEAR_HORIZON_RESOLUTIONS`` x the map's
    resolution (never when that is unknown): the map cannot draw it, so its misfit neither
    rules the place out nor makes a fix there worth reporting."""
    return (
        map_resolution_m is not None
        and horizon_range_m(res) < NEAR_HORIZON_RESOLUTIONS * map_resolution_m
    )
