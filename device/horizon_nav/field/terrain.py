"""What the terrain offered each fix (with a DEM): the range to the horizon in the image and the
relief around the site.

* Range: the horizon predicted from the truth (1.7 m above the DEM there) along the azimuths
  the image looked at: the observed horizon pixels (result.json ``horizon_points``) unprojected
  with the fix's attitude (``R_cam_from_body``); without them, the image's columns along its
  middle row. ``range_to_horizon_m`` is the median slant range of those horizon points.
* Relief: the DEM heights on a grid within ``radius_m`` (5 km) of the site: ``relief_m`` the
  95th minus the 5th percentile (a hill's height, not its one highest pixel), ``relief_std_m``
  their standard deviation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.errors import DemError
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.horizon.predict import HorizonOptions, horizon_profile, observer_above_ground
from horizon_nav.core.raytrace import terrain_heights

F64 = NDArray[np.float64]
MAX_AZIMUTHS = 64  # enough for a median over a 30 deg image


@dataclass(frozen=True)
class SiteTerrain:
    range_to_horizon_m: float | None
    relief_m: float | None
    relief_std_m: float | None
    azimuth_span_deg: tuple[float, float] | None  # the image's, clockwise from north
    note: str | None = None  # why a value is missing


def image_azimuths_rad(result: dict[str, Any], camera: CameraModel,
                       observer_R_enu_from_body: F64) -> F64 | None:  # fmt: skip
    """Azimuths (radians) the horizon image looked along, from the fix's attitude."""
    R = result.get("R_cam_from_body")
    if R is None:
        return None
    R_cam_from_body = np.asarray(R, dtype=np.float64)
    uv = None
    points = result.get("horizon_points") or {}
    obs = points.get("observed_uv_px")
    if obs:
        uv = np.asarray(obs, dtype=np.float64).reshape(-1, 2)
        uv = uv[np.all(np.isfinite(uv), axis=1)]
    if uv is None or len(uv) == 0:
        u = np.linspace(0.0, camera.width_px - 1.0, MAX_AZIMUTHS)
        uv = np.stack([u, np.full_like(u, 0.5 * (camera.height_px - 1))], axis=1)
    if len(uv) > MAX_AZIMUTHS:
        uv = uv[np.linspace(0, len(uv) - 1, MAX_AZIMUTHS).round().astype(int)]
    rays_body = camera.unproject(uv) @ R_cam_from_body  # R^T ray, row-wise
    enu = rays_body @ observer_R_enu_from_body.T
    az: F64 = np.arctan2(enu[:, 0], enu[:, 1])
    return az


def site_terrain(
    terrain: Terrain,
    lat_deg: float,
    lon_deg: float,
    *,
    result: dict[str, Any] | None,
    camera: CameraModel,
    relief_radius_m: float = 5000.0,
    relief_step_m: float | None = None,
) -> SiteTerrain:
    """Range to the horizon in the image and the relief around the site (module doc)."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    relief, relief_std = _relief(terrain, lat, lon, relief_radius_m, relief_step_m)
    notes = []
    if relief is None:
        notes.append(f"the DEM has no heights within {relief_radius_m:.0f} m")
    try:
        obs = observer_above_ground(terrain, lat, lon)
    except DemError as exc:  # the site is outside the DEM or in a hole
        return SiteTerrain(None, relief, relief_std, None, f"range: {exc}")
    az = image_azimuths_rad(result or {}, camera, obs.R_enu_from_body)
    if az is None:
        notes.append("range: the fix failed, so the image's azimuths are unknown")
        return SiteTerrain(None, relief, relief_std, None, "; ".join(notes))
    prof = horizon_profile(terrain, obs, az, HorizonOptions(method="sweep"))
    ok = prof.ok & np.isfinite(prof.range_m)
    deg = np.degrees(np.unwrap(az))
    span = (float(deg.min() % 360.0), float(deg.max() % 360.0))
    if not ok.any():
        notes.append("range: no horizon point found within the DEM along the image's azimuths")
        return SiteTerrain(None, relief, relief_std, span, "; ".join(notes))
    rng = float(np.median(prof.range_m[ok]))
    return SiteTerrain(rng, relief, relief_std, span, "; ".join(notes) or None)


def _relief(terrain: Terrain, lat: float, lon: float, radius_m: float,
            step_m: float | None) -> tuple[float | None, float | None]:  # fmt: skip
    step = step_m or max(terrain.pixel_size_m, radius_m / 60.0)
    r = terrain.body.mean_radius_m
    n = math.ceil(radius_m / step)
    e, nn = np.meshgrid(np.arange(-n, n + 1) * step, np.arange(-n, n + 1) * step)
    inside = np.hypot(e, nn) <= radius_m
    e, nn = e[inside], nn[inside]
    # a local tangent-plane grid: metres to degrees at the site (5 km: errors of centimetres)
    la = lat + nn / r
    lo = lon + e / (r * math.cos(lat))
    h, _covered = terrain_heights(terrain, la, lo)
    h = h[np.isfinite(h)]
    if h.size < 0.5 * inside.sum():
        return None, None
    return float(np.percentile(h, 95) - np.percentile(h, 5)), float(np.std(h))
