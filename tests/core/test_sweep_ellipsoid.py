"""The sweep's terrain point on an ellipsoid against the geometry solved to convergence.

On the Earth heights lie along the normal, which leaves the vertical plane of an azimuth by up
to 0.19 deg; the sweep finds the terrain standing in the plane with a first-order pull-back
(no trigonometry per sample). Here the same point is found the slow way: the surface foot
point whose terrain column meets the plane, by a secant iteration on exact geodesy and the
DEM's own bilinear heights.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from horizon_nav.core.dem.site import load_site_terrain
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.horizon.predict import observer_above_ground
from horizon_nav.core.kernels.common import surface_latlon
from horizon_nav.core.kernels.sweep import sweep_point
from horizon_nav.core.raytrace import terrain_heights

SITE = (34.3, -118.1)


def _column_point(terrain: Terrain, u: np.ndarray, e: float, N: np.ndarray) -> np.ndarray:
    """Terrain point above the surface foot point in direction u - e N (exact geodesy)."""
    a = terrain.body.equatorial_radius_m
    e2 = terrain.body.eccentricity_squared
    v = u - e * N
    v = v / np.linalg.norm(v)
    r = 1.0 / math.sqrt((v[0] ** 2 + v[1] ** 2) / a**2 + v[2] ** 2 / (a**2 * (1.0 - e2)))
    lat = math.atan2(v[2], math.hypot(v[0], v[1]) * (1.0 - e2))
    lon = math.atan2(v[1], v[0])
    h, covered = terrain_heights(terrain, np.array([lat]), np.array([lon]))
    assert covered[0] and np.isfinite(h[0])
    n = np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)])
    return np.asarray(r * v + h[0] * n)


def _in_plane_point(terrain: Terrain, u: np.ndarray, N: np.ndarray) -> np.ndarray:
    """The terrain point in the plane (normal N) whose foot point's direction projects onto u."""
    e0, e1 = 0.0, 1e-7
    g0 = float(_column_point(terrain, u, e0, N) @ N)
    g1 = float(_column_point(terrain, u, e1, N) @ N)
    for _ in range(30):
        if abs(g1) < 1e-9 or g1 == g0:
            break
        e0, e1 = e1, e1 - g1 * (e1 - e0) / (g1 - g0)
        g0, g1 = g1, float(_column_point(terrain, u, e1, N) @ N)
    return _column_point(terrain, u, e1, N)


@pytest.fixture(scope="module")
def tujunga(tujunga_path: Path) -> Terrain:
    return load_site_terrain([tujunga_path], lat_deg=SITE[0], lon_deg=SITE[1], radius_m=30_000.0)


def test_sweep_point_stands_in_the_plane_to_a_tenth_of_a_millimetre(tujunga: Terrain) -> None:
    obs = observer_above_ground(tujunga, math.radians(SITE[0]), math.radians(SITE[1]))
    R = obs.R_enu_from_body
    U = np.ascontiguousarray(R[2])
    a = tujunga.body.equatorial_radius_m
    e2 = tujunga.body.eccentricity_squared
    worst = 0.0
    for az in np.radians(np.arange(0.0, 360.0, 30.0)):
        D = np.ascontiguousarray(math.sin(az) * R[0] + math.cos(az) * R[1])
        N = np.cross(U, D)
        for dist_m in (60.0, 150.0, 400.0, 1500.0, 6000.0):
            phi = dist_m / a
            c, s = math.cos(phi), math.sin(phi)
            u = c * U + s * D
            lat, lon, r = surface_latlon(u[0], u[1], u[2], a, e2)
            covered, has_h, *p = sweep_point(c, s, lat, lon, r, U, D, N, tujunga.packed)
            assert covered and has_h
            want = _in_plane_point(tujunga, u, N)
            assert abs(float(np.asarray(p) @ N)) < 1e-6  # projected into the plane
            worst = max(worst, float(np.linalg.norm(np.asarray(p) - want)))
    # Without the pull-back the error is metres; with one fixed-point step, millimetres.
    assert worst < 1e-4, worst


def test_one_pull_back_step_far_out_stays_below_a_tenth_of_a_microradian(
    tujunga: Terrain,
) -> None:
    """Past `ONE_PULLBACK_STEP_BEYOND_M` a march sample takes one fixed-point step: its point
    is millimetres off (the slope x deflection the second step would remove), under 0.1 urad
    seen from the observer. Checked where the DEM reaches 21 km from the site."""
    from horizon_nav.core.kernels.sweep import ONE_PULLBACK_STEP_BEYOND_M

    dist_m = 21_000.0
    assert dist_m > ONE_PULLBACK_STEP_BEYOND_M
    obs = observer_above_ground(tujunga, math.radians(SITE[0]), math.radians(SITE[1]))
    R = obs.R_enu_from_body
    U = np.ascontiguousarray(R[2])
    a = tujunga.body.equatorial_radius_m
    e2 = tujunga.body.eccentricity_squared
    worst, checked = 0.0, 0
    for az in np.radians(np.arange(0.0, 360.0, 15.0)):
        D = np.ascontiguousarray(math.sin(az) * R[0] + math.cos(az) * R[1])
        N = np.cross(U, D)
        c, s = math.cos(dist_m / a), math.sin(dist_m / a)
        u = c * U + s * D
        lat, lon, r = surface_latlon(u[0], u[1], u[2], a, e2)
        try:
            want = _in_plane_point(tujunga, u, N)
        except AssertionError:  # the DEM ends before 21 km this way
            continue
        covered, has_h, *p = sweep_point(c, s, lat, lon, r, U, D, N, tujunga.packed)
        assert covered and has_h
        worst = max(worst, float(np.linalg.norm(np.asarray(p) - want)))
        checked += 1
    assert checked >= 3, checked
    assert 1e-5 < worst < 1e-7 * dist_m, worst  # one step (not two: micrometres), < 0.1 urad
