"""``horizon-nav demo``: the most complete real path so far, on terrain the project makes.

Until the device services exist this is: built-in procedural terrain -> horizon prediction all
around the site with both methods (checked against each other) -> what the paper's camera
would see at four headings -> plots and a JSON summary in the output directory.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from horizon_nav.commands.terrain_source import choose_terrain
from horizon_nav.core.camera import paper_camera
from horizon_nav.core.dem.site import load_site_terrain
from horizon_nav.core.frames import R_cam_from_enu
from horizon_nav.core.horizon.predict import (
    CameraHorizon,
    HorizonOptions,
    horizon_profile,
    observer_above_ground,
    predict_camera_horizon,
)


def run(
    *,
    out_dir: Path,
    dem_paths: tuple[str, ...] = (),
    lat_deg: float | None = None,
    lon_deg: float | None = None,
) -> str:
    from horizon_nav.batch import plots

    steps = tqdm(total=5, desc="demo", unit="step", leave=False)
    out_dir.mkdir(parents=True, exist_ok=True)
    steps.set_postfix_str("terrain")
    choice = choose_terrain(dem_paths)
    lat = lat_deg if lat_deg is not None else choice.default_lat_deg
    lon = lon_deg if lon_deg is not None else choice.default_lon_deg
    if lat is None or lon is None:
        raise ValueError("--lat and --lon are required with --dem")
    terrain = load_site_terrain(choice.paths, lat_deg=lat, lon_deg=lon, radius_m=155_000.0)
    obs = observer_above_ground(terrain, math.radians(lat), math.radians(lon))
    steps.update()

    steps.set_postfix_str("horizon (sweep + bisect)")
    az = np.radians(np.linspace(0.0, 360.0, 720, endpoint=False))
    t0 = time.perf_counter()
    sweep = horizon_profile(terrain, obs, az, HorizonOptions(method="sweep"))
    t_sweep = time.perf_counter() - t0
    t0 = time.perf_counter()
    bisect = horizon_profile(terrain, obs, az, HorizonOptions(method="bisect"))
    t_bisect = time.perf_counter() - t0
    both = sweep.ok & bisect.ok
    diff = np.degrees(np.abs(sweep.elevation_rad - bisect.elevation_rad))[both]
    steps.update()

    steps.set_postfix_str("camera views")
    cam = paper_camera()
    views: list[tuple[float, CameraHorizon]] = []
    for heading in (0.0, 90.0, 180.0, 270.0):
        ok = sweep.ok
        el_here = np.interp(
            heading, np.degrees(az[ok]), np.degrees(sweep.elevation_rad[ok]), period=360.0
        )
        R_cam_from_body = (
            R_cam_from_enu(math.radians(heading), math.radians(el_here)) @ obs.R_enu_from_body
        )
        views.append(
            (
                heading,
                predict_camera_horizon(
                    terrain,
                    p_cam_body=obs.p_body,
                    R_cam_from_body=R_cam_from_body,
                    camera=cam,
                    n_points=512,
                ),
            )
        )
    steps.update()

    steps.set_postfix_str("plots")
    radius = float(np.linalg.norm(obs.p_body)) - obs.height_m
    from horizon_nav.commands.horizon import ground_range_m

    rng = ground_range_m(sweep, radius)
    profile_png = plots.plot_horizon_profile(
        azimuth_deg=np.degrees(az),
        elevation_deg=np.degrees(sweep.elevation_rad),
        range_m=rng,
        ok=sweep.ok,
        title=f"{terrain.name}: horizon at {lat:.4f} N {lon:.4f} E",
        path=out_dir / "horizon_profile.png",
    )
    map_png = plots.plot_horizon_map(
        terrain_layer=terrain.layers[0],
        observer=obs,
        profile=sweep,
        path=out_dir / "horizon_map.png",
    )
    views_png = plots.plot_camera_views(views, camera=cam, path=out_dir / "camera_views.png")
    steps.update()

    summary = {
        "terrain": terrain.name,
        "builtin_terrain": choice.builtin,
        "site": {"lat_deg": lat, "lon_deg": lon, "ground_height_m": obs.ground_height_m},
        "points": int(az.size),
        "sweep_s": t_sweep,
        "bisect_s": t_bisect,
        "sweep_vs_bisect_deg": {"median": float(np.median(diff)), "max": float(diff.max())},
        "horizon_range_km": {
            "median": float(np.median(rng[sweep.ok]) / 1e3),
            "max": float(np.max(rng[sweep.ok]) / 1e3),
        },
        "camera_views": [
            {"heading_deg": h, "points_in_image": int(v.in_image.sum())} for h, v in views
        ],
        "plots": [str(profile_png), str(map_png), str(views_png)],
    }
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    steps.update()
    steps.close()
    lines = [
        f"terrain       {terrain.name}{' (built-in procedural)' if choice.builtin else ''}",
        f"site          {lat:.4f} N {lon:.4f} E, ground {obs.ground_height_m:.1f} m",
        f"horizon       {az.size} azimuths: sweep {t_sweep * 1e3:.1f} ms, "
        f"bisection {t_bisect * 1e3:.1f} ms",
        f"agreement     median {np.median(diff):.5f} deg, max {diff.max():.4f} deg",
        f"range         median {np.median(rng[sweep.ok]) / 1e3:.2f} km, "
        f"max {np.max(rng[sweep.ok]) / 1e3:.1f} km",
        "camera        paper camera (1024 px, 30 deg): "
        + ", ".join(f"{h:.0f} deg: {int(v.in_image.sum())} pts" for h, v in views),
        f"outputs       {out_dir}/ (horizon_profile.png, horizon_map.png, camera_views.png, "
        "summary.json)",
    ]
    return "\n".join(lines)
