"""How far the true terrain departs from the DEM, as an image error: one model for the planner
(`core.planning.information`) and the fix (`core.profile_fit`).

Between postings the true surface is not the DEM's bilinear one. A horizon point's height is
off by ``sigma_h`` with ``sigma_h^2 = (posting * slope / sqrt(12))^2 + sigma_v^2``: the DEM's
slope there times a position uniform over one posting, plus the product's stated random
vertical error ``sigma_v`` (`core.dem.accuracy`). That moves its image across the curve by
``J_h sigma_h`` px (``J_h``: normal residual per metre of the point's height, about ``f /
range``: far ridges are hurt less).

Points within one posting of each other along the ridge share that error. With ``m_i = posting
/ (range_i * spacing_rad)`` observed points per posting, the per-point variance used as weight
is ``sigma_px^2 + m_i (J_h sigma_h)^2``: a block of m fully correlated errors carries the
information of one. `residual_test_moments` gives the mean and variance of the weighted sum of
squared residuals under the same model, for the fault-detection test.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.raytrace import terrain_heights

F64 = NDArray[np.float64]
SQRT12 = math.sqrt(12.0)


def height_sigma_m(posting_m: float, slope: ArrayLike, vertical_sigma_m: float = 0.0) -> F64:
    """(N,) 1-sigma height error of the true terrain against the DEM at points of |grad h|
    ``slope`` (module docstring)."""
    s = np.asarray(slope, dtype=np.float64)
    out: F64 = np.sqrt((posting_m * s / SQRT12) ** 2 + vertical_sigma_m**2)
    return out


def points_per_posting(posting_m: float, range_m: ArrayLike, spacing_rad: float) -> F64:
    """(N,) observed points that share one posting's error (at least 1)."""
    rng = np.maximum(np.asarray(range_m, dtype=np.float64), 1e-3)
    out: F64 = np.maximum(1.0, posting_m / (rng * max(spacing_rad, 1e-12)))
    return out


def dem_pixel_variance(J_height_px_m: ArrayLike, sigma_h_m: ArrayLike) -> F64:
    """(N,) px^2: the marginal variance of each residual from the DEM error alone."""
    out: F64 = (np.asarray(J_height_px_m) * np.asarray(sigma_h_m)) ** 2
    return out


def weighted_variance(pixel_sigma_px: float, dem_var_px2: ArrayLike, per_posting: ArrayLike) -> F64:
    """(N,) px^2: the variance each residual is weighted with (module docstring)."""
    out: F64 = pixel_sigma_px**2 + np.asarray(per_posting) * np.asarray(dem_var_px2)
    return out


def residual_test_moments(
    pixel_sigma_px: float, dem_var_px2: ArrayLike, per_posting: ArrayLike
) -> tuple[float, float]:
    """(mean, variance) of ``T = sum r_i^2 / v_i`` (``v_i`` the `weighted_variance`) when the
    residuals are pixel noise plus DEM errors shared by blocks of ``m_i`` points.

    Pixel part independent; DEM part fully correlated within a block, so a block of m points
    contributes ``(sum_i a_i d_i)^2``-like terms: variance ``2 m (a d)^2`` per point instead of
    ``2 (a d)^2``. The cross terms between pixel and DEM parts (``4 a^2 s^2 d``) are kept.
    """
    d = np.asarray(dem_var_px2, dtype=np.float64)
    m = np.asarray(per_posting, dtype=np.float64)
    s2 = pixel_sigma_px**2
    a = 1.0 / (s2 + m * d)
    mean = float(np.sum(a * (s2 + d)))
    var = float(np.sum(2.0 * a**2 * s2**2 + 2.0 * m * a**2 * d**2 + 4.0 * a**2 * s2 * d))
    return mean, var


def scaled_chi2(mean: float, var: float, n_params: int) -> tuple[float, float]:
    """(c, nu) of the scaled chi-square ``c chi2(nu)`` with this mean and variance less
    ``n_params`` fitted parameters (Satterthwaite): the residual test's distribution."""
    mean_f = max(mean - n_params, 1.0)
    var_f = var * mean_f / mean
    return var_f / (2.0 * mean_f), 2.0 * mean_f**2 / var_f


def terrain_slope(
    terrain: Terrain, lat_rad: ArrayLike, lon_rad: ArrayLike, baseline_m: float
) -> F64:
    """|grad h| (N,) of the DEM at points, central differences over ``baseline_m`` (0 where a
    neighbour has no height)."""
    lat = np.atleast_1d(np.asarray(lat_rad, dtype=np.float64))
    lon = np.atleast_1d(np.asarray(lon_rad, dtype=np.float64))
    r = terrain.body.mean_radius_m
    dlat = baseline_m / r
    dlon = baseline_m / (r * np.maximum(np.cos(lat), 1e-9))
    lats = np.concatenate((lat, lat, lat + dlat, lat - dlat))
    lons = np.concatenate((lon + dlon, lon - dlon, lon, lon))
    h, _ = terrain_heights(terrain, lats, lons)
    h = h.reshape(4, lat.size)
    gx = (h[0] - h[1]) / (2.0 * baseline_m)
    gy = (h[2] - h[3]) / (2.0 * baseline_m)
    out: F64 = np.nan_to_num(np.hypot(gx, gy), nan=0.0)
    return out
