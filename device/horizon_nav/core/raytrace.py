"""Ray-terrain intersection and terrain sampling (Python API over the compiled kernels).

Rays are straight lines in the body frame, optionally bent towards the ground by atmospheric
refraction (a coefficient k: the ray's curvature is k times the body's; 0 on the Moon). The
body curvature is exact: heights are measured above the reference sphere / ellipsoid.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core import kernels as _kernels
from horizon_nav.core.dem.terrain import Terrain

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class RayMarchOptions:
    """How finely rays are marched.

    step_fraction: march step as a fraction of the finest DEM pixel (0.5 samples every cell
    twice, so no cell is stepped over). max_range_m: rays stop here (the paper's far field).
    refraction_coefficient: None (default) takes the body's (`Body.refraction_coefficient`:
    0 on the Moon, 0.13 on Earth); a number overrides it (a measured k on the day).
    """

    step_fraction: float = 0.5
    max_range_m: float = 150_000.0
    refraction_coefficient: float | None = None
    substeps: int = 8  # ray samples between two steps where the ray grazes the terrain

    def __post_init__(self) -> None:
        if not 0.0 < self.step_fraction <= 2.0:
            raise ValueError(f"step_fraction must be in (0, 2], got {self.step_fraction}")
        if self.substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {self.substeps}")
        if not self.max_range_m > 0.0:
            raise ValueError(f"max_range_m must be positive, got {self.max_range_m}")
        if self.refraction_coefficient is not None and not 0.0 <= self.refraction_coefficient < 1.0:
            raise ValueError(
                f"refraction_coefficient must be in [0, 1), got {self.refraction_coefficient}"
            )

    def step_m(self, terrain: Terrain) -> float:
        return self.step_fraction * terrain.pixel_size_m

    def refraction_k(self, terrain: Terrain) -> float:
        """The refraction coefficient to march with: the explicit one, else the body's."""
        if self.refraction_coefficient is not None:
            return self.refraction_coefficient
        return terrain.body.refraction_coefficient


class RayStatus(Enum):
    HIT = 1
    MISS = 0
    LEFT_COVERAGE = -1


@dataclass(frozen=True)
class RayHit:
    status: RayStatus
    distance_m: float
    p_body: F64  # (3,) hit point, NaN unless status is HIT


def cast_ray(
    terrain: Terrain,
    origin_body: ArrayLike,
    direction_body: ArrayLike,
    options: RayMarchOptions = RayMarchOptions(),
) -> RayHit:
    """First terrain intersection of one ray (origin (3,) metres, direction (3,) any length)."""
    o = np.asarray(origin_body, dtype=np.float64).reshape(3)
    d = np.asarray(direction_body, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(d))
    if not np.isfinite(norm) or norm == 0.0 or not np.isfinite(o).all():
        raise ValueError("cast_ray needs a finite origin and a non-zero finite direction")
    d = d / norm
    st, t = _kernels.first_hit(
        o,
        d,
        options.step_m(terrain),
        options.max_range_m,
        options.refraction_k(terrain),
        options.substeps,
        terrain.packed,
    )
    status = RayStatus(int(st))
    p = o + t * d if status is RayStatus.HIT else np.full(3, np.nan)
    return RayHit(status=status, distance_m=float(t), p_body=p)


def terrain_heights(
    terrain: Terrain, lat_rad: ArrayLike, lon_rad: ArrayLike
) -> tuple[F64, NDArray[np.bool_]]:
    """Bilinear heights (metres above the reference surface) from the first valid layer.

    Returns (heights, covered): heights NaN in holes and outside; covered False outside every
    layer.
    """
    lat = np.ascontiguousarray(lat_rad, dtype=np.float64)
    lon = np.ascontiguousarray(lon_rad, dtype=np.float64)
    shape = np.broadcast_shapes(lat.shape, lon.shape)
    lat_b = np.ascontiguousarray(np.broadcast_to(lat, shape).ravel())
    lon_b = np.ascontiguousarray(np.broadcast_to(lon, shape).ravel())
    h, cov = _kernels.heights_kernel(lat_b, lon_b, terrain.packed)
    return np.asarray(h).reshape(shape), np.asarray(cov).reshape(shape)


def terrain_heights_below(terrain: Terrain, p_body: ArrayLike) -> tuple[F64, NDArray[np.bool_]]:
    """Terrain heights below body-fixed points (..., 3) metres (along the surface normal)."""
    from horizon_nav.core.frames import body_to_geodetic

    lat, lon, _h = body_to_geodetic(p_body, terrain.body)
    return terrain_heights(terrain, lat, lon)


def surface_normal_enu(
    terrain: Terrain, lat_rad: float, lon_rad: float, *, baseline_m: float | None = None
) -> F64:
    """Unit terrain normal (3,) in local ENU by central differences over ``baseline_m``.

    The default baseline is one DEM pixel.
    """
    b = baseline_m or terrain.pixel_size_m
    r = terrain.body.mean_radius_m
    dlat = b / r
    dlon = b / (r * max(np.cos(lat_rad), 1e-9))
    lats = np.array([lat_rad, lat_rad, lat_rad + dlat, lat_rad - dlat])
    lons = np.array([lon_rad + dlon, lon_rad - dlon, lon_rad, lon_rad])
    h, _ = terrain_heights(terrain, lats, lons)
    if not np.isfinite(h).all():
        raise ValueError("no terrain normal here: the neighbourhood has no heights")
    dzdx = (h[0] - h[1]) / (2 * b)
    dzdy = (h[2] - h[3]) / (2 * b)
    n = np.array([-dzdx, -dzdy, 1.0])
    out: F64 = n / np.linalg.norm(n)
    return out
