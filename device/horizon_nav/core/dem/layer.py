"""A DEM layer held in memory: heights on the DEM's own grid plus its lat/lon mapping."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.bodies import Body
from horizon_nav.core.dem.mapping import GridMapping

F32 = NDArray[np.float32]


def max_pyramid(heights_m: F32) -> list[F32]:
    """Max-height pyramid: level k holds the maximum over 2^k x 2^k pixel blocks.

    Level 0 is the heights themselves with nodata as -inf, so a hole never raises a bound.
    """
    level = np.where(np.isfinite(heights_m), heights_m, -np.inf).astype(np.float32)
    levels = [level]
    while max(level.shape) > 1:
        r, c = level.shape
        pad = np.full((r + r % 2, c + c % 2), -np.inf, dtype=np.float32)
        pad[:r, :c] = level
        level = np.maximum(
            np.maximum(pad[0::2, 0::2], pad[0::2, 1::2]),
            np.maximum(pad[1::2, 0::2], pad[1::2, 1::2]),
        )
        levels.append(level)
    return levels


@dataclass(frozen=True)
class DemLayer:
    """Heights (rows, cols) float32 metres above the body's reference surface, NaN = nodata.

    ``mapping`` turns (lat, lon) into this array's pixel-centre (col, row). ``pixel_size_m`` is
    the nominal ground spacing, used to choose ray-march steps.

    ``vertical_datum`` is what the file's heights were above (``egm96``, ``egm2008``, or
    ``ellipsoid``: the body's reference surface), ``vertical_datum_source`` why the loader
    decided so, and ``geoid_undulation_m`` the (min, max) geoid height it added to reach the
    ellipsoid (None: nothing added). ``heights_m`` is above the ellipsoid in every case.
    """

    heights_m: F32
    mapping: GridMapping
    body: Body
    pixel_size_m: float
    name: str = "dem"
    crs_wkt: str = ""
    vertical_datum: str = "ellipsoid"
    vertical_datum_source: str = ""
    geoid_undulation_m: tuple[float, float] | None = None
    pyramid: list[F32] = field(default_factory=list, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.pyramid:
            object.__setattr__(self, "pyramid", max_pyramid(self.heights_m))

    @property
    def shape(self) -> tuple[int, int]:
        r, c = self.heights_m.shape
        return int(r), int(c)

    @property
    def valid_fraction(self) -> float:
        return float(np.isfinite(self.heights_m).mean())

    def sample(
        self, lat_rad: NDArray[np.float64], lon_rad: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Bilinear heights (metres) at lat/lon arrays; NaN outside coverage or in holes."""
        col, row = self.mapping.to_pixel(lat_rad, lon_rad)
        return bilinear(self.heights_m, col, row)


def bilinear(grid: F32, col: NDArray[np.float64], row: NDArray[np.float64]) -> NDArray[np.float64]:
    """GDAL pixel-centre bilinear interpolation; NaN outside [0, n-1] or next to nodata."""
    rows, cols = grid.shape
    col = np.asarray(col, dtype=np.float64)
    row = np.asarray(row, dtype=np.float64)
    ok = np.isfinite(col) & np.isfinite(row)
    ok &= (col >= 0) & (col <= cols - 1) & (row >= 0) & (row <= rows - 1)
    c = np.where(ok, col, 0.0)
    r = np.where(ok, row, 0.0)
    j = np.clip(np.floor(c).astype(np.int64), 0, max(cols - 2, 0))
    i = np.clip(np.floor(r).astype(np.int64), 0, max(rows - 2, 0))
    b = c - j
    a = r - i
    g = grid.astype(np.float64)
    j1 = np.minimum(j + 1, cols - 1)
    i1 = np.minimum(i + 1, rows - 1)
    v = (1 - a) * ((1 - b) * g[i, j] + b * g[i, j1]) + a * ((1 - b) * g[i1, j] + b * g[i1, j1])
    out: NDArray[np.float64] = np.where(ok, v, np.nan)
    return out


def layer_from_lonlat_grid(
    heights_m: NDArray[np.floating],
    *,
    lat_north_deg: float,
    lon_west_deg: float,
    lat_step_deg: float,
    lon_step_deg: float,
    body: Body,
    name: str = "grid",
) -> DemLayer:
    """A layer from a north-up lat/lon grid (row 0 centre at lat_north, column 0 at lon_west).

    For synthetic terrain and tests; files go through :func:`horizon_nav.core.dem.open_dem`.
    """
    from horizon_nav.core.dem.mapping import KIND_AFFINE, N_PARAMS, P_C0, P_CLON, P_R0, P_RLAT

    h = np.asarray(heights_m, dtype=np.float32)
    if h.ndim != 2 or min(h.shape) < 2:
        raise ValueError(f"heights must be a 2-D grid of at least 2 x 2, got {h.shape}")
    if lat_step_deg <= 0 or lon_step_deg <= 0:
        raise ValueError("grid steps must be positive")
    p = np.zeros(N_PARAMS)
    p[0] = KIND_AFFINE
    p[P_CLON] = 1.0 / np.radians(lon_step_deg)
    p[P_C0] = -np.radians(lon_west_deg) * p[P_CLON]
    p[P_RLAT] = -1.0 / np.radians(lat_step_deg)
    p[P_R0] = -np.radians(lat_north_deg) * p[P_RLAT]
    mapping = GridMapping(
        params=p, lut=np.zeros((1, 1, 2)), max_error_px=0.0, wraps_longitude=False
    )
    return DemLayer(
        heights_m=h,
        mapping=mapping,
        body=body,
        pixel_size_m=float(np.radians(lat_step_deg) * body.mean_radius_m),
        name=name,
    )
