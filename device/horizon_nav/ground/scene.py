"""The 3-D scene's frame and its static parts, shared by the live bridge and the offline
recording: east-north-up in metres at ``Origin`` (the first position seen), the DEM's
hill-shaded mesh around the site, and the principal axes of a fix's covariance.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_enu_from_body_radial, geodetic_to_body
from horizon_nav.core.raytrace import terrain_heights

F64 = NDArray[np.float64]


class Origin:
    """The local ENU frame: ``enu(p_body)`` -> metres east, north, up of ``p0``."""

    def __init__(self, p0_body: F64) -> None:
        self.p0 = np.asarray(p0_body, dtype=np.float64)
        self.R = R_enu_from_body_radial(self.p0)

    def enu(self, p_body: Any) -> F64:
        out: F64 = (np.asarray(p_body, dtype=np.float64) - self.p0) @ self.R.T
        return out


def log_terrain(
    rec: Any,
    terrain: Terrain,
    origin: Origin,
    *,
    lat_deg: float,
    lon_deg: float,
    radius_m: float = 20_000.0,
    cells: int = 160,
) -> int:
    """A decimated, hill-shaded mesh of the DEM around the site (static). Returns the number
    of triangles."""
    import rerun as rr

    r = float(terrain.body.mean_radius_m)
    d_lat = math.degrees(radius_m / r)
    d_lon = d_lat / max(math.cos(math.radians(lat_deg)), 1e-6)
    lat = np.radians(np.linspace(lat_deg - d_lat, lat_deg + d_lat, cells))
    lon = np.radians(np.linspace(lon_deg - d_lon, lon_deg + d_lon, cells))
    LAT, LON = np.meshgrid(lat, lon, indexing="ij")
    h, covered = terrain_heights(terrain, LAT.ravel(), LON.ravel())
    h = np.where(covered & np.isfinite(h), h, np.nan)
    if not np.isfinite(h).any():
        raise ValueError("the DEM has no heights around the bundles' site")
    h = np.where(np.isfinite(h), h, np.nanmin(h))
    p = geodetic_to_body(LAT.ravel(), LON.ravel(), h, terrain.body)
    v = origin.enu(p)
    k = np.arange(cells * cells).reshape(cells, cells)
    a, b, c, d = k[:-1, :-1].ravel(), k[:-1, 1:].ravel(), k[1:, :-1].ravel(), k[1:, 1:].ravel()
    tri = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])
    z = v[:, 2].reshape(cells, cells)
    gy, gx = np.gradient(z, 2 * radius_m / cells)
    shade = np.clip(0.5 + 0.5 * (-(gx - gy) / np.sqrt(1 + gx**2 + gy**2)), 0.0, 1.0).ravel()
    colors = (np.stack([shade, shade, shade * 0.95], 1) * 255).astype(np.uint8)
    rr.log(
        "terrain",
        rr.Mesh3D(
            vertex_positions=v.astype(np.float32), triangle_indices=tri, vertex_colors=colors
        ),
        static=True,
        recording=rec,
    )
    return int(tri.shape[0])


def ellipsoid_axes(cov_enu: F64) -> tuple[F64, F64]:
    """(half sizes at 3 sigma, xyzw quaternion of the principal axes)."""
    from scipy.spatial.transform import Rotation

    w, V = np.linalg.eigh(0.5 * (cov_enu + cov_enu.T))
    if np.linalg.det(V) < 0:
        V[:, 0] *= -1
    q = Rotation.from_matrix(V).as_quat()
    return 3.0 * np.sqrt(np.maximum(w, 0.0)), q
