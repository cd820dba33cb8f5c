"""Frame conversions: geodetic <-> body-fixed, local ENU, camera.

Naming follows ARCHITECTURE.md: ``R_b_from_a`` maps a vector expressed in frame ``a`` into frame
``b`` (``v_b = R_b_from_a @ v_a``). Angles are radians. Arrays broadcast over leading axes.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.bodies import Body

F64 = NDArray[np.float64]


def geodetic_to_body(
    lat_rad: ArrayLike, lon_rad: ArrayLike, height_m: ArrayLike, body: Body
) -> F64:
    """Geodetic latitude, longitude and ellipsoidal height -> body-fixed point.

    Returns ``p_body``: (..., 3) float64, metres. On a sphere latitude is planetocentric.
    """
    lat = np.asarray(lat_rad, dtype=np.float64)
    lon = np.asarray(lon_rad, dtype=np.float64)
    h = np.asarray(height_m, dtype=np.float64)
    a = body.equatorial_radius_m
    e2 = body.eccentricity_squared
    sin_lat = np.sin(lat)
    n = a / np.sqrt(1.0 - e2 * sin_lat * sin_lat)
    x = (n + h) * np.cos(lat) * np.cos(lon)
    y = (n + h) * np.cos(lat) * np.sin(lon)
    z = (n * (1.0 - e2) + h) * sin_lat
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)


def body_to_geodetic(p_body: ArrayLike, body: Body) -> tuple[F64, F64, F64]:
    """Body-fixed point (..., 3) metres -> (lat_rad, lon_rad, height_m).

    Sphere: exact. Ellipsoid: Bowring's method with two Newton refinements, better than 1 um
    from the centre of the Earth out to geostationary height.
    """
    p = np.asarray(p_body, dtype=np.float64)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    lon = np.arctan2(y, x)
    rho = np.hypot(x, y)
    a = body.equatorial_radius_m
    if body.is_sphere:
        lat = np.arctan2(z, rho)
        h = np.sqrt(rho * rho + z * z) - a
        return lat, lon, h
    b = body.polar_radius_m
    e2 = body.eccentricity_squared
    ep2 = e2 / (1.0 - e2)
    beta = np.arctan2(a * z, b * rho)  # parametric latitude, first guess
    lat = np.arctan2(z + ep2 * b * np.sin(beta) ** 3, rho - e2 * a * np.cos(beta) ** 3)
    for _ in range(2):
        beta = np.arctan2((1.0 - body.flattening) * np.sin(lat), np.cos(lat))
        lat = np.arctan2(z + ep2 * b * np.sin(beta) ** 3, rho - e2 * a * np.cos(beta) ** 3)
    sin_lat = np.sin(lat)
    n = a / np.sqrt(1.0 - e2 * sin_lat * sin_lat)
    cos_lat = np.cos(lat)
    # Height along the normal; the two forms are well-conditioned away from pole / equator.
    h = np.where(
        np.abs(cos_lat) > 0.5,
        rho / np.where(cos_lat == 0, 1.0, cos_lat) - n,
        z / np.where(sin_lat == 0, 1.0, sin_lat) - n * (1.0 - e2),
    )
    return lat, lon, h


def R_enu_from_body(lat_rad: ArrayLike, lon_rad: ArrayLike) -> F64:
    """Rotation body-fixed -> local east-north-up at a geodetic latitude/longitude.

    Rows are the east, north and up unit vectors in body coordinates. (..., 3, 3).
    """
    lat = np.asarray(lat_rad, dtype=np.float64)
    lon = np.asarray(lon_rad, dtype=np.float64)
    if lat.ndim == 0 and lon.ndim == 0:  # one place (the fit asks thousands of times a fix)
        return _R_enu_from_body_one(float(lat), float(lon))
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    zero = np.zeros_like(sl * so)
    east = np.stack(np.broadcast_arrays(-so, co, zero), axis=-1)
    north = np.stack(np.broadcast_arrays(-sl * co, -sl * so, cl), axis=-1)
    up = np.stack(np.broadcast_arrays(cl * co, cl * so, sl), axis=-1)
    return np.stack([east, north, up], axis=-2)


def _R_enu_from_body_one(lat: float, lon: float) -> F64:
    sl, cl = math.sin(lat), math.cos(lat)
    so, co = math.sin(lon), math.cos(lon)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


def R_enu_from_body_radial(p_body: ArrayLike) -> F64:
    """Local east-north-up whose up is the body-centre direction (radial), not the normal.

    This is the frame in which horizon elevations are quoted (elevation above the plane normal
    to the radial at the observer). On the Moon it equals :func:`R_enu_from_body`.
    """
    p = np.asarray(p_body, dtype=np.float64)
    if p.shape == (3,):
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        return _R_enu_from_body_one(math.atan2(z, math.hypot(x, y)), math.atan2(y, x))
    lat_c = np.arctan2(p[..., 2], np.hypot(p[..., 0], p[..., 1]))
    lon = np.arctan2(p[..., 1], p[..., 0])
    return R_enu_from_body(lat_c, lon)


def enu_to_body(v_enu: ArrayLike, R_enu_from_body_: ArrayLike) -> F64:
    """Rotate ENU vectors (..., 3) into the body frame."""
    R = np.asarray(R_enu_from_body_, dtype=np.float64)
    v = np.asarray(v_enu, dtype=np.float64)
    out: F64 = np.einsum("...ji,...j->...i", R, v)
    return out


def body_to_enu(v_body: ArrayLike, R_enu_from_body_: ArrayLike) -> F64:
    """Rotate body-frame vectors (..., 3) into ENU."""
    R = np.asarray(R_enu_from_body_, dtype=np.float64)
    v = np.asarray(v_body, dtype=np.float64)
    out: F64 = np.einsum("...ij,...j->...i", R, v)
    return out


def direction_enu(azimuth_rad: ArrayLike, elevation_rad: ArrayLike) -> F64:
    """Unit vector (..., 3) in ENU for an azimuth (clockwise from north) and elevation."""
    az = np.asarray(azimuth_rad, dtype=np.float64)
    el = np.asarray(elevation_rad, dtype=np.float64)
    ce = np.cos(el)
    return np.stack(np.broadcast_arrays(ce * np.sin(az), ce * np.cos(az), np.sin(el)), axis=-1)


def azimuth_elevation_enu(v_enu: ArrayLike) -> tuple[F64, F64]:
    """Azimuth (clockwise from north, [0, 2 pi)) and elevation of ENU vectors (..., 3)."""
    v = np.asarray(v_enu, dtype=np.float64)
    az = np.mod(np.arctan2(v[..., 0], v[..., 1]), 2.0 * np.pi)
    el = np.arctan2(v[..., 2], np.hypot(v[..., 0], v[..., 1]))
    return az, el


def R_cam_from_enu(azimuth_rad: float, elevation_rad: float, roll_rad: float = 0.0) -> F64:
    """Camera (OpenCV: x right, y down, z boresight) from ENU for a pointing and roll.

    Roll is about the boresight, positive clockwise as seen by the camera (image turns
    counter-clockwise). With zero roll the image x axis stays horizontal.
    """
    z = direction_enu(azimuth_rad, elevation_rad)
    x = np.array([np.cos(azimuth_rad), -np.sin(azimuth_rad), 0.0])  # right of boresight, level
    y = np.cross(z, x)  # down in the image
    R0 = np.stack([x, y, z])  # rows: camera axes in ENU
    c, s = np.cos(roll_rad), np.sin(roll_rad)
    R_roll = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    out: F64 = R_roll @ R0
    return out


def quat_from_matrix(R: ArrayLike) -> F64:
    """Rotation matrix (3, 3) -> unit quaternion, scalar-first Hamilton (w, x, y, z), w >= 0."""
    m = np.asarray(R, dtype=np.float64)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array(
            [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        )
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = np.empty(4)
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def matrix_from_quat(q: ArrayLike) -> F64:
    """Unit quaternion, scalar-first Hamilton (w, x, y, z) -> rotation matrix (3, 3)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
