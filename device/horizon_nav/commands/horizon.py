"""``horizon-nav horizon``: the horizon seen from a site, as JSON, a summary or a plot."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from horizon_nav.commands.terrain_source import choose_terrain
from horizon_nav.core.dem.site import load_site_terrain
from horizon_nav.core.horizon.predict import (
    BisectOptions,
    HorizonOptions,
    HorizonProfile,
    Method,
    horizon_profile,
    observer_above_ground,
)
from horizon_nav.core.raytrace import RayMarchOptions


@dataclass(frozen=True)
class HorizonRequest:
    dem_paths: tuple[str, ...]
    lat_deg: float | None
    lon_deg: float | None
    height_m: float
    azimuth_deg: float
    fov_deg: float
    points: int
    method: Method
    max_range_m: float


@dataclass(frozen=True)
class HorizonResult:
    request: HorizonRequest
    profile: HorizonProfile
    elapsed_s: float
    load_s: float
    terrain_name: str
    builtin: bool


def ground_range_m(profile: HorizonProfile, radius_m: float) -> np.ndarray:
    """Great-circle distance (metres on the reference sphere) from observer to each point."""
    o = profile.observer.p_body / np.linalg.norm(profile.observer.p_body)
    p = profile.p_body / np.linalg.norm(profile.p_body, axis=1, keepdims=True)
    cosang = np.clip(p @ o, -1.0, 1.0)
    sinang = np.linalg.norm(np.cross(p, o), axis=1)
    out: np.ndarray = radius_m * np.arctan2(sinang, cosang)
    return out


def run(req: HorizonRequest) -> HorizonResult:
    if req.points < 1:
        raise ValueError("--points must be at least 1")
    if not 0.0 < req.fov_deg <= 360.0:
        raise ValueError("--fov-deg must be in (0, 360]")
    if req.height_m < 0.0:
        raise ValueError("--height-m is the height above the ground; it cannot be negative")
    choice = choose_terrain(req.dem_paths)
    lat = req.lat_deg if req.lat_deg is not None else choice.default_lat_deg
    lon = req.lon_deg if req.lon_deg is not None else choice.default_lon_deg
    if lat is None or lon is None:
        raise ValueError("--lat and --lon are required with --dem")
    t0 = time.perf_counter()
    terrain = load_site_terrain(
        choice.paths, lat_deg=lat, lon_deg=lon, radius_m=req.max_range_m * 1.02 + 1000.0
    )
    load_s = time.perf_counter() - t0
    observer = observer_above_ground(
        terrain, math.radians(lat), math.radians(lon), height_above_ground_m=req.height_m
    )
    if req.points == 1:
        az_deg = np.array([req.azimuth_deg])
    elif req.fov_deg >= 360.0:
        az_deg = req.azimuth_deg + np.linspace(-180.0, 180.0, req.points, endpoint=False)
    else:
        az_deg = req.azimuth_deg + np.linspace(-req.fov_deg / 2, req.fov_deg / 2, req.points)
    options = HorizonOptions(
        method=req.method,
        march=RayMarchOptions(max_range_m=req.max_range_m),
        bisect=BisectOptions(),
    )
    t1 = time.perf_counter()
    profile = horizon_profile(terrain, observer, np.radians(np.mod(az_deg, 360.0)), options)
    elapsed = time.perf_counter() - t1
    return HorizonResult(
        request=req,
        profile=profile,
        elapsed_s=elapsed,
        load_s=load_s,
        terrain_name=terrain.name,
        builtin=choice.builtin,
    )


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def to_json(res: HorizonResult) -> dict[str, Any]:
    """The CLI contract: {"method", "elapsed_s", "points": [...]} (plus context keys)."""
    p = res.profile
    radius = p.observer.p_body.dot(p.observer.p_body) ** 0.5 - p.observer.height_m
    rng = ground_range_m(p, radius)
    points = []
    for i in range(p.azimuth_rad.size):
        ok = bool(p.ok[i])
        points.append(
            {
                "azimuth_deg": float(np.degrees(p.azimuth_rad[i])),
                "elevation_deg": _num(float(np.degrees(p.elevation_rad[i]))) if ok else None,
                "range_m": _num(float(rng[i])) if ok else None,
                "lat_deg": _num(float(np.degrees(p.lat_rad[i]))) if ok else None,
                "lon_deg": _num(float(np.degrees(p.lon_rad[i]))) if ok else None,
                "height_m": _num(float(p.height_m[i])) if ok else None,
                "slant_range_m": _num(float(p.range_m[i])) if ok else None,
                "status": "ok" if ok else "no_terrain",
            }
        )
    obs = p.observer
    return {
        "method": p.method,
        "elapsed_s": res.elapsed_s,
        "load_s": res.load_s,
        "terrain": res.terrain_name,
        "builtin_terrain": res.builtin,
        "observer": {
            "lat_deg": math.degrees(obs.lat_rad),
            "lon_deg": math.degrees(obs.lon_rad),
            "height_m": obs.height_m,
            "ground_height_m": obs.ground_height_m,
        },
        "points": points,
    }


def summary(res: HorizonResult) -> str:
    p = res.profile
    ok = p.ok
    el = np.degrees(p.elevation_rad[ok])
    obs = p.observer
    radius = float(np.linalg.norm(obs.p_body)) - obs.height_m
    rng = ground_range_m(p, radius)[ok]
    lines = [
        f"terrain   {res.terrain_name}{' (built-in)' if res.builtin else ''}",
        f"observer  {math.degrees(obs.lat_rad):.5f} N {math.degrees(obs.lon_rad):.5f} E, "
        f"{obs.ground_height_m:.1f} m ground + {obs.height_m - obs.ground_height_m:.2f} m",
        f"method    {p.method}: {p.azimuth_rad.size} points in {res.elapsed_s * 1e3:.1f} ms "
        f"(terrain loaded in {res.load_s:.2f} s)",
    ]
    if ok.any():
        lines += [
            f"elevation {el.min():+.3f} .. {el.max():+.3f} deg (median {np.median(el):+.3f})",
            f"range     {rng.min() / 1e3:.2f} .. {rng.max() / 1e3:.2f} km "
            f"(median {np.median(rng) / 1e3:.2f} km)",
        ]
    if (~ok).any():
        lines.append(f"no terrain in {int((~ok).sum())} directions (outside the DEM or range)")
    return "\n".join(lines)


def write_plot(res: HorizonResult, path: Path) -> Path:
    from horizon_nav.batch.plots import plot_horizon_profile

    p = res.profile
    obs = p.observer
    radius = float(np.linalg.norm(obs.p_body)) - obs.height_m
    title = (
        f"{res.terrain_name}: {math.degrees(obs.lat_rad):.4f} N {math.degrees(obs.lon_rad):.4f} E"
        f" ({p.method})"
    )
    return plot_horizon_profile(
        azimuth_deg=np.degrees(p.azimuth_rad),
        elevation_deg=np.degrees(p.elevation_rad),
        range_m=ground_range_m(p, radius),
        ok=p.ok,
        title=title,
        path=path,
    )
