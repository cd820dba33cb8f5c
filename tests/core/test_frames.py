"""Bodies and frames: against pyproj for the Earth, analytic for the Moon, round trips."""

from __future__ import annotations

import numpy as np
import pyproj
import pytest

from horizon_nav.core.bodies import EARTH, MOON, body_by_name
from horizon_nav.core.frames import (
    R_cam_from_enu,
    R_enu_from_body,
    azimuth_elevation_enu,
    body_to_enu,
    body_to_geodetic,
    direction_enu,
    enu_to_body,
    geodetic_to_body,
    matrix_from_quat,
    quat_from_matrix,
)


def _random_sites(seed: int, n: int = 500) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lat = np.arcsin(rng.uniform(-1, 1, n))
    lon = rng.uniform(-np.pi, np.pi, n)
    h = rng.uniform(-11_000, 20_000, n)
    return lat, lon, h


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_earth_geodetic_matches_pyproj(seed: int) -> None:
    lat, lon, h = _random_sites(seed)
    t = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    x, y, z = t.transform(np.degrees(lon), np.degrees(lat), h)
    p = geodetic_to_body(lat, lon, h, EARTH)
    assert np.max(np.abs(p - np.stack([x, y, z], -1))) < 1e-6, f"seed {seed}"
    lat2, lon2, h2 = body_to_geodetic(p, EARTH)
    assert np.max(np.abs(lat2 - lat)) < 1e-12, f"seed {seed}"
    assert np.max(np.abs(np.angle(np.exp(1j * (lon2 - lon))))) < 1e-12, f"seed {seed}"
    assert np.max(np.abs(h2 - h)) < 1e-6, f"seed {seed}"


def test_moon_is_planetocentric_sphere() -> None:
    lat, lon, h = _random_sites(3)
    p = geodetic_to_body(lat, lon, h, MOON)
    r = np.linalg.norm(p, axis=-1)
    assert np.allclose(r, MOON.equatorial_radius_m + h, atol=1e-6)
    assert np.allclose(np.arcsin(p[:, 2] / r), lat, atol=1e-12)
    lat2, _lon2, h2 = body_to_geodetic(p, MOON)
    assert np.allclose(lat2, lat, atol=1e-13) and np.allclose(h2, h, atol=1e-6)


def test_enu_axes_are_orthonormal_and_up_is_normal() -> None:
    lat, lon, _ = _random_sites(4, 50)
    R = R_enu_from_body(lat, lon)
    assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    # Up is the geodetic normal: moving along it changes only the height.
    p0 = geodetic_to_body(lat, lon, 0.0, EARTH)
    p1 = p0 + 100.0 * R[:, 2, :]
    lat1, _lon1, h1 = body_to_geodetic(p1, EARTH)
    assert np.allclose(h1, 100.0, atol=1e-6) and np.allclose(lat1, lat, atol=1e-12)


def test_enu_round_trip_and_directions() -> None:
    R = R_enu_from_body(np.radians(25.5), np.radians(30.5))
    v = np.random.default_rng(5).normal(size=(20, 3))
    assert np.allclose(enu_to_body(body_to_enu(v, R), R), v)
    az, el = np.radians([0.0, 90.0, 200.0]), np.radians([0.0, 10.0, -5.0])
    az2, el2 = azimuth_elevation_enu(direction_enu(az, el))
    assert np.allclose(az2, az) and np.allclose(el2, el)
    assert np.allclose(direction_enu(0.0, 0.0), [0, 1, 0])  # north
    assert np.allclose(direction_enu(np.pi / 2, 0.0), [1, 0, 0])  # east


def test_camera_frame_convention() -> None:
    R = R_cam_from_enu(np.radians(90.0), 0.0)  # looking east, level
    assert np.allclose(R @ [1, 0, 0], [0, 0, 1])  # east is the boresight (z)
    assert np.allclose(R @ [0, 0, 1], [0, -1, 0])  # up is image -y
    assert np.allclose(R @ [0, -1, 0], [1, 0, 0])  # south is image right (x)
    Rr = R_cam_from_enu(0.3, 0.1, 0.2)
    assert np.allclose(Rr @ Rr.T, np.eye(3)) and np.isclose(np.linalg.det(Rr), 1.0)


@pytest.mark.parametrize("seed", range(5))
def test_quaternion_round_trip(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    q = q if q[0] >= 0 else -q
    R = matrix_from_quat(q)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12), f"seed {seed}"
    assert np.allclose(quat_from_matrix(R), q, atol=1e-12), f"seed {seed}"


def test_quaternion_is_hamilton_scalar_first() -> None:
    # 90 deg about z: x -> y.
    q = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    assert np.allclose(matrix_from_quat(q) @ [1, 0, 0], [0, 1, 0])


def test_body_lookup() -> None:
    assert body_by_name("Moon") is MOON and body_by_name("earth") is EARTH
    with pytest.raises(ValueError, match="known bodies"):
        body_by_name("mars")
