"""The user stands on the surface: positions placed at a height above the DEM, and moves in
the local horizontal plane."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_enu_from_body_radial, body_to_geodetic, geodetic_to_body
from horizon_nav.core.raytrace import surface_normal_enu, terrain_heights

F64 = NDArray[np.float64]


def on_ground(terrain: Terrain, p_body: F64, height_above_ground_m: float) -> F64 | None:
    """``p_body`` moved along the vertical to ``height_above_ground_m`` above the DEM; None
    where the DEM has no height (outside it or in a hole)."""
    lat, lon, _h = body_to_geodetic(p_body, terrain.body)
    g, _covered = terrain_heights(terrain, np.atleast_1d(lat), np.atleast_1d(lon))
    ground = float(g[0])
    if not math.isfinite(ground):
        return None
    h = ground + height_above_ground_m
    out: F64 = geodetic_to_body(float(lat), float(lon), h, terrain.body)
    return out


def ground_slopes(terrain: Terrain, p_body: F64) -> tuple[float, float]:
    """(dh/de, dh/dn) of the DEM below ``p_body`` (0, 0 where it has no neighbourhood)."""
    lat, lon, _h = body_to_geodetic(p_body, terrain.body)
    try:
        n = surface_normal_enu(terrain, float(lat), float(lon))
    except ValueError:
        return 0.0, 0.0
    return float(-n[0] / n[2]), float(-n[1] / n[2])


def ground_tangent_basis(terrain: Terrain, p_body: F64) -> F64:
    """(3, 2) body-frame displacements per metre east and north when walking on the ground
    (the horizontal unit vectors plus the climb the slope adds)."""
    R = R_enu_from_body_radial(p_body)
    se, sn = ground_slopes(terrain, p_body)
    out: F64 = np.stack((R[0] + se * R[2], R[1] + sn * R[2]), axis=1)
    return out


def height_gradient(terrain: Terrain, p_body: F64) -> F64:
    """d(height above ground)/d(p_body) (3,): the vertical minus the ground slope."""
    R = R_enu_from_body_radial(p_body)
    se, sn = ground_slopes(terrain, p_body)
    out: F64 = R[2] - se * R[0] - sn * R[1]
    return out
