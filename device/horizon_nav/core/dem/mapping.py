"""Geographic (lat, lon) -> DEM pixel coordinates, fast enough for ray marching.

pyproj is exact but costs microseconds a point; a ray march needs millions of points. So each
DEM gets a mapping evaluated inside the compiled kernels:

* ``affine``: equirectangular / plate-carree grids (GLD100, LDEM, geographic grids) are exactly
  affine in (lon, lat). Detected numerically, not by projection name, so any CRS that is affine
  in lon/lat qualifies. Longitude wraps for global grids.
* ``lut``: any other projection (orthographic, UTM, ...) through a lat/lon lookup table of pixel
  coordinates built with pyproj and interpolated bilinearly; its error is checked against pyproj
  at cell midpoints when it is built (bound stored in ``max_error_px``).

Pixel coordinates are pixel-centre based: (col, row) = (0, 0) is the centre of the first pixel.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

# Layout of the per-layer parameter vector read by the kernels (core/raytrace.py).
KIND_AFFINE = 0.0
KIND_LUT = 1.0
P_KIND, P_C0, P_CLON, P_CLAT, P_R0, P_RLON, P_RLAT, P_PERIOD, P_CREF = range(9)
P_LAT0, P_LON0, P_DLAT, P_DLON, P_NLAT, P_NLON, P_INVPERIOD = range(9, 16)
N_PARAMS = 16

ForwardFn = Callable[[F64, F64], tuple[F64, F64]]
"""(lat_rad, lon_rad) arrays -> (col, row) pixel-centre arrays; NaN where undefined."""


@dataclass(frozen=True)
class GridMapping:
    """How the kernels turn (lat, lon) into (col, row) for one DEM layer."""

    params: F64  # (N_PARAMS,)
    lut: F64  # (nlat, nlon, 2) for kind lut, else (1, 1, 2)
    max_error_px: float
    wraps_longitude: bool

    @property
    def kind(self) -> str:
        return "affine" if self.params[P_KIND] == KIND_AFFINE else "lut"

    def shifted(self, *, col0: float, row0: float, ncols: int) -> GridMapping:
        """The same mapping for a window whose first pixel is (col0, row0) of this grid."""
        p = self.params.copy()
        lut = self.lut.copy()
        if p[P_KIND] == KIND_AFFINE:
            p[P_C0] -= col0
            p[P_R0] -= row0
            if p[P_PERIOD] > 0:
                # Place the wrap seam in the middle of the columns the window does not hold.
                p[P_CREF] = -0.5 - (p[P_PERIOD] - ncols) / 2.0
        else:
            lut[..., 0] -= col0
            lut[..., 1] -= row0
        return GridMapping(
            params=p, lut=lut, max_error_px=self.max_error_px, wraps_longitude=self.wraps_longitude
        )

    def to_pixel(self, lat_rad: F64, lon_rad: F64) -> tuple[F64, F64]:
        """Vectorised mapping (for setup code and tests; kernels inline the same maths)."""
        lat = np.asarray(lat_rad, dtype=np.float64)
        lon = np.asarray(lon_rad, dtype=np.float64)
        p = self.params
        if p[P_KIND] == KIND_AFFINE:
            col = p[P_C0] + p[P_CLON] * lon + p[P_CLAT] * lat
            row = p[P_R0] + p[P_RLON] * lon + p[P_RLAT] * lat
            if p[P_PERIOD] > 0:
                col = col - p[P_PERIOD] * np.floor((col - p[P_CREF]) / p[P_PERIOD])
            return col, row
        fi = (lat - p[P_LAT0]) / p[P_DLAT]
        fj = (np.mod(lon - p[P_LON0] + np.pi, 2 * np.pi) - np.pi) / p[P_DLON]
        nlat, nlon = int(p[P_NLAT]), int(p[P_NLON])
        ok = (fi >= 0) & (fi <= nlat - 1) & (fj >= 0) & (fj <= nlon - 1)
        i = np.clip(np.floor(fi).astype(np.int64), 0, nlat - 2)
        j = np.clip(np.floor(fj).astype(np.int64), 0, nlon - 2)
        a = (fi - i)[..., None]
        b = (fj - j)[..., None]
        L = self.lut
        v = (1 - a) * ((1 - b) * L[i, j] + b * L[i, j + 1]) + a * (
            (1 - b) * L[i + 1, j] + b * L[i + 1, j + 1]
        )
        v = np.where(ok[..., None], v, np.nan)
        return v[..., 0], v[..., 1]


def fit_affine(
    forward: ForwardFn,
    *,
    lat_bounds_rad: tuple[float, float],
    lon_bounds_rad: tuple[float, float],
    width_px: int,
    center_rad: tuple[float, float] | None = None,
) -> GridMapping | None:
    """The exact affine (lon, lat) -> (col, row) mapping if ``forward`` is one, else None.

    Fitted on a small patch at the box centre, then verified over the whole box, allowing whole
    turns of longitude (global grids wrap).
    """
    lat_lo, lat_hi = lat_bounds_rad
    lon_lo, lon_hi = lon_bounds_rad
    rng = np.random.default_rng(12345)
    lat_c, lon_c = center_rad or (0.5 * (lat_lo + lat_hi), 0.5 * (lon_lo + lon_hi))
    h_lat, h_lon = 0.01 * (lat_hi - lat_lo), 0.01 * (lon_hi - lon_lo)
    lat_f = lat_c + rng.uniform(-h_lat, h_lat, 16)
    lon_f = lon_c + rng.uniform(-h_lon, h_lon, 16)
    col_f, row_f = forward(lat_f, lon_f)
    if not (np.isfinite(col_f).all() and np.isfinite(row_f).all()):
        return None
    A = np.column_stack([np.ones(16), lon_f, lat_f])
    cc, *_ = np.linalg.lstsq(A, col_f, rcond=None)
    rc, *_ = np.linalg.lstsq(A, row_f, rcond=None)
    if abs(cc[2]) > 1e-9 * abs(cc[1]) or abs(rc[1]) > 1e-9 * abs(rc[2]):
        return None  # rotated or sheared: not a plain lon/lat grid
    period = abs(cc[1]) * 2 * np.pi
    wraps = abs(period - width_px) < 0.5
    lat_t = rng.uniform(lat_lo, lat_hi, 256)
    lon_t = rng.uniform(lon_lo, lon_hi, 256)
    col_t, row_t = forward(lat_t, lon_t)
    if not (np.isfinite(col_t).all() and np.isfinite(row_t).all()):
        return None
    B = np.column_stack([np.ones(256), lon_t, lat_t])
    dc = B @ cc - col_t
    if wraps:
        dc = dc - period * np.round(dc / period)
    err = max(float(np.max(np.abs(dc))), float(np.max(np.abs(B @ rc - row_t))))
    if err > 1e-6:
        return None
    p = np.zeros(N_PARAMS)
    p[P_KIND] = KIND_AFFINE
    p[P_C0], p[P_CLON], p[P_CLAT] = cc
    p[P_R0], p[P_RLON], p[P_RLAT] = rc
    if wraps:
        p[P_PERIOD] = period
        p[P_INVPERIOD] = 1.0 / period
        p[P_CREF] = -0.5 - (period - width_px) / 2.0
    return GridMapping(params=p, lut=np.zeros((1, 1, 2)), max_error_px=err, wraps_longitude=wraps)


def build_lut(
    forward: ForwardFn,
    *,
    lat_bounds_rad: tuple[float, float],
    lon_bounds_rad: tuple[float, float],
    pixel_size_rad: float,
    tolerance_px: float = 0.01,
    max_nodes: int = 2048 * 2048,
) -> GridMapping:
    """Lookup-table mapping over a lat/lon box, refined until midpoints agree with ``forward``.

    lon_bounds_rad may exceed pi (a box across the antimeridian). ``pixel_size_rad`` (angular
    pixel size) sets the first node spacing (16 pixels).
    """
    lat_lo, lat_hi = lat_bounds_rad
    lon_lo, lon_hi = lon_bounds_rad
    spacing = 16.0 * pixel_size_rad
    best: GridMapping | None = None
    while True:
        nlat = max(3, int(np.ceil((lat_hi - lat_lo) / spacing)) + 1)
        nlon = max(3, int(np.ceil((lon_hi - lon_lo) / spacing)) + 1)
        if best is not None and nlat * nlon > max_nodes:
            return best
        lat_n = np.linspace(lat_lo, lat_hi, nlat)
        lon_n = np.linspace(lon_lo, lon_hi, nlon)
        LAT, LON = np.meshgrid(lat_n, lon_n, indexing="ij")
        col, row = forward(LAT.ravel(), LON.ravel())
        lut = np.stack([col, row], axis=-1).reshape(nlat, nlon, 2)
        lut[~np.isfinite(lut).all(axis=-1)] = np.nan
        p = np.zeros(N_PARAMS)
        p[P_KIND] = KIND_LUT
        p[P_LAT0], p[P_LON0] = lat_lo, lon_lo
        p[P_DLAT] = (lat_hi - lat_lo) / (nlat - 1)
        p[P_DLON] = (lon_hi - lon_lo) / (nlon - 1)
        p[P_NLAT], p[P_NLON] = nlat, nlon
        trial = GridMapping(params=p, lut=lut, max_error_px=np.inf, wraps_longitude=False)
        lat_m = (lat_n[:-1] + lat_n[1:]) / 2
        lon_m = (lon_n[:-1] + lon_n[1:]) / 2
        LATm, LONm = np.meshgrid(lat_m, lon_m, indexing="ij")
        col_e, row_e = forward(LATm.ravel(), LONm.ravel())
        col_i, row_i = trial.to_pixel(LATm.ravel(), LONm.ravel())
        d = np.hypot(col_e - col_i, row_e - row_i)
        d = d[np.isfinite(d)]
        err = float(d.max()) if d.size else np.inf
        best = GridMapping(params=p, lut=lut, max_error_px=err, wraps_longitude=False)
        if err <= tolerance_px:
            return best
        spacing /= 2.0
