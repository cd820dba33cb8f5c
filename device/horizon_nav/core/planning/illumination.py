"""Which horizon points the camera will see lit: the skyline is only where the crest is.

On an airless body the sky is black, so a crest in shadow does not stand against it: the
image's skyline in that column is the first lit terrain below it, and the horizon the fit is
given there is not the one the map predicts. A view whose skyline is mostly shadowed
(side light on ridges whose sunward flanks face away, a low Sun behind a nearer ridge) gives
a biased fix or a residual fault however well its geometry would fix.

A crest point is lit when the DEM facet the camera sees just below it (one posting towards the
observer, not the ridge top's straddled normal) faces the Sun (``cos(incidence) >
min_cos_incidence``, the normal by central differences over one posting) and no terrain
stands above the ray from it towards the Sun (a cast shadow, sampled at geometric steps out
to ``shadow_range_m``). The
renderer's shading (`sim.render_horizon`) applies the same two conditions per pixel; this is
the planner's cheap, per-crest version of it. Against GLD100 renders (Sun 3-8 deg up, 90-140
deg to the side of the view) the two agree on 92-100 % of the crests; where they differ the
model mostly calls a lit crest dark.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_enu_from_body_radial, body_to_geodetic
from horizon_nav.core.raytrace import terrain_heights

F64 = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# A facet lit at grazing incidence is as bright as any at grazing emission (Lommel-Seeliger:
# mu0 / (mu0 + mu) with mu ~ 0 at the crest), so any sunward tilt counts; 1 deg of margin for
# the DEM normal's error.
MIN_COS_INCIDENCE = math.sin(math.radians(1.0))
SHADOW_RANGE_M = 30_000.0
SHADOW_SAMPLES = 40
SHADOW_LIFT_M = 0.5  # above the crest: its own facet is the incidence test's
FRONT_POSTINGS = 1.0  # 0.5 agreed with renders on 80-100 % of crests, 1.0 on 92-100 %


def sun_elevation_rad(p_body: ArrayLike, sun_dir_body: ArrayLike) -> float:
    """The Sun's elevation above the local horizontal at ``p_body`` (body frame, m)."""
    p = np.asarray(p_body, dtype=np.float64).reshape(3)
    s = _unit(sun_dir_body)
    up = R_enu_from_body_radial(p)[2]
    return math.asin(float(np.clip(up @ s, -1.0, 1.0)))


def lit_crests(
    terrain: Terrain,
    points_body: ArrayLike,
    sun_dir_body: ArrayLike,
    *,
    min_cos_incidence: float = MIN_COS_INCIDENCE,
    shadow_range_m: float = SHADOW_RANGE_M,
    shadow_samples: int = SHADOW_SAMPLES,
    observer_body: ArrayLike | None = None,
    front_postings: float = FRONT_POSTINGS,
) -> BoolArray:
    """(N,) True where the horizon point ``points_body`` (N, 3; body frame, m) is sunlit
    (module docstring). ``sun_dir_body``: unit vector towards the Sun; ``observer_body``: the
    camera (None: the crest's own facet). A point with no DEM height round it counts as unlit
    (the planner cannot promise it)."""
    P = np.asarray(points_body, dtype=np.float64).reshape(-1, 3)
    s = _unit(sun_dir_body)
    if P.shape[0] == 0:
        return np.zeros(0, dtype=np.bool_)
    Pf = P if observer_body is None else _in_front(terrain, P, observer_body, front_postings)
    facing = _cos_incidence(terrain, Pf, s) > min_cos_incidence
    out = facing.copy()
    if facing.any() and shadow_range_m > 0.0 and shadow_samples > 0:
        out[facing] = ~_cast_shadowed(terrain, P[facing], s, shadow_range_m, shadow_samples)
    return out


def _in_front(terrain: Terrain, P: F64, observer_body: ArrayLike, postings: float) -> F64:
    """The points moved ``postings`` DEM postings back towards the observer (horizontally):
    the slope the camera sees just below the skyline, not the ridge top's straddled normal."""
    O = np.asarray(observer_body, dtype=np.float64).reshape(3)
    d = P - O
    up = P / np.linalg.norm(P, axis=1, keepdims=True)
    d -= np.sum(d * up, axis=1, keepdims=True) * up
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    out: F64 = P - postings * terrain.pixel_size_m * d
    return out


def _cos_incidence(terrain: Terrain, P: F64, s: F64) -> F64:
    """cos(incidence) of the DEM facet at each point, from its gradient over one posting."""
    lat, lon, _h = body_to_geodetic(P, terrain.body)
    step = terrain.pixel_size_m
    r = terrain.body.mean_radius_m
    dlat = step / r
    dlon = step / (r * np.maximum(np.cos(lat), 1e-9))
    h, _c = terrain_heights(
        terrain,
        np.concatenate((lat, lat, lat + dlat, lat - dlat)),
        np.concatenate((lon + dlon, lon - dlon, lon, lon)),
    )
    h = h.reshape(4, lat.size)
    ge = (h[0] - h[1]) / (2.0 * step)
    gn = (h[2] - h[3]) / (2.0 * step)
    # the Sun in each point's own east-north-up frame
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    e_hat = np.stack((-so, co, np.zeros_like(so)), axis=1)
    n_hat = np.stack((-sl * co, -sl * so, cl), axis=1)
    u_hat = np.stack((cl * co, cl * so, sl), axis=1)
    se, sn, su = e_hat @ s, n_hat @ s, u_hat @ s
    cos_i: F64 = (su - ge * se - gn * sn) / np.sqrt(1.0 + ge * ge + gn * gn)
    return np.where(np.isfinite(cos_i), cos_i, -1.0)


def _cast_shadowed(terrain: Terrain, P: F64, s: F64, range_m: float, samples: int) -> BoolArray:
    """True where terrain rises above the ray from the point towards the Sun."""
    t = np.geomspace(terrain.pixel_size_m, range_m, samples)
    up = P / np.linalg.norm(P, axis=1, keepdims=True)
    Q = (P + SHADOW_LIFT_M * up)[:, None, :] + t[None, :, None] * s[None, None, :]
    lat, lon, h_ray = body_to_geodetic(Q, terrain.body)
    h_ground, _c = terrain_heights(terrain, lat, lon)
    above = np.nan_to_num(h_ground.reshape(h_ray.shape) - h_ray, nan=-math.inf) > 0.0
    out: BoolArray = np.asarray(above.any(axis=1), dtype=np.bool_)
    return out


def _unit(v: ArrayLike) -> F64:
    a = np.asarray(v, dtype=np.float64).reshape(3)
    n = float(np.linalg.norm(a))
    if not (math.isfinite(n) and n > 0.0):
        raise ValueError("sun_dir_body must be a finite, non-zero 3-vector")
    out: F64 = a / n
    return out
