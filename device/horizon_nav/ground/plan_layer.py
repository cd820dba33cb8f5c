"""The planner's map (`horizon-nav plan --json`) as a layer of the ground station's scene:
one point per site, coloured by the best predicted horizontal sigma (green: good, red:
poor, on a log scale from 1 to 100 m), with an arrow along the best heading, in the 3-D
scene (``plan/``) and on the map (``map/plan/``). Static: it is the map the teams plan the
traverse on."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from horizon_nav.core.bodies import Body
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import geodetic_to_body
from horizon_nav.core.raytrace import terrain_heights
from horizon_nav.ground.map_layer import ORDER_LAYER, to_map
from horizon_nav.ground.scene import Origin


def read_plan(path: Path) -> list[dict[str, Any]]:
    """The sites of a plan JSON, checked (ValueError saying what is wrong)."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable plan JSON ({exc}): write one with "
                         "`horizon-nav plan --json`") from exc  # fmt: skip
    sites = doc.get("sites") if isinstance(doc, dict) else None
    if not isinstance(sites, list) or not sites:
        raise ValueError(f'{path}: no "sites" list: not a `horizon-nav plan` JSON')
    for i, s in enumerate(sites):
        if not all(isinstance(s.get(k), (int, float)) for k in ("lat_deg", "lon_deg")):
            raise ValueError(f"{path}: site {i} has no numeric lat_deg / lon_deg")
    return sites


def sigma_colors(sigma_m: Any) -> Any:
    """RGB (N, 3) uint8: green at 1 m to red at 100 m (log), grey where there is no fix."""
    s = np.asarray(sigma_m, dtype=np.float64)
    x = np.clip(np.log10(np.where(np.isfinite(s) & (s > 0), s, 1e9)) / 2.0, 0.0, 1.0)
    rgb = np.stack([255 * x, 255 * (1 - x), np.full_like(x, 40.0)], axis=1)
    rgb[~np.isfinite(s)] = 128
    return rgb.astype(np.uint8)


def log_plan(rec: Any, sites: list[dict[str, Any]], origin: Origin, body: Body,
             terrain: Terrain | None = None, *, arrow_m: float = 300.0) -> int:  # fmt: skip
    """Log the layer under ``plan/`` (static); returns the number of sites drawn."""
    import rerun as rr

    lat = np.radians([float(s["lat_deg"]) for s in sites])
    lon = np.radians([float(s["lon_deg"]) for s in sites])
    h = np.zeros(lat.size)
    if terrain is not None:
        g, covered = terrain_heights(terrain, lat, lon)
        h = np.where(covered & np.isfinite(g), g + 5.0, 0.0)
    pts = [geodetic_to_body(a, b, c, body) for a, b, c in zip(lat, lon, h, strict=True)]
    p = origin.enu(np.stack(pts))
    sigma = np.array([_num(s.get("best_sigma_horizontal_m")) for s in sites])
    az = np.array([_num(s.get("best_azimuth_deg")) for s in sites])
    labels = [f"{s['lat_deg']:.4f}, {s['lon_deg']:.4f}: {_fmt(sg)} toward {_fmt(a, 'deg')}"
              for s, sg, a in zip(sites, sigma, az, strict=True)]  # fmt: skip
    rr.log("plan/sites", rr.Points3D(p, colors=sigma_colors(sigma), radii=[25.0],
                                     labels=labels), static=True, recording=rec)  # fmt: skip
    rr.log("map/plan/sites", rr.Points2D(to_map(p), colors=sigma_colors(sigma), radii=[-4.0],
                                         labels=labels, draw_order=ORDER_LAYER), static=True,
           recording=rec)  # fmt: skip
    ok = np.isfinite(az)
    if ok.any():
        a = np.radians(az[ok])
        vec = np.stack([np.sin(a), np.cos(a), np.zeros(a.size)], axis=1) * arrow_m
        rr.log("plan/best_heading", rr.Arrows3D(origins=p[ok], vectors=vec,
                                                colors=sigma_colors(sigma[ok])),
               static=True, recording=rec)  # fmt: skip
        rr.log("map/plan/best_heading", rr.Arrows2D(
            origins=to_map(p[ok]), vectors=to_map(vec), colors=sigma_colors(sigma[ok]),
            radii=[-1.5], draw_order=ORDER_LAYER), static=True, recording=rec)  # fmt: skip
    return int(lat.size)


def body_of_position(p_body: Any) -> Body:
    """The body a body-frame position is on (the Moon's 1737 km or the Earth's 6371 km)."""
    from horizon_nav.core.bodies import EARTH, MOON

    return MOON if float(np.linalg.norm(np.asarray(p_body, dtype=np.float64))) < 4.0e6 else EARTH


def _num(v: Any) -> float:
    return float(v) if isinstance(v, (int, float)) and v is not None else math.nan


def _fmt(v: float, unit: str = "m") -> str:
    return "no fix" if not math.isfinite(v) else f"{v:.0f} {unit}" if unit == "deg" else (
        f"sigma {v:.1f} m")  # fmt: skip
