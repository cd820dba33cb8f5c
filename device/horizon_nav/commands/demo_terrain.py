"""The demo's look at the terrain (after the press): horizon prediction all around the site
with both methods (checked against each other), what the paper's camera would see at four
headings, and a position fix from the horizon observed at the true pose (ray-traced plus
0.1 px noise) located from a prior 320 m off (`locate_profile`, TDLT); plots and a JSON
summary (``terrain.json``) in the output directory.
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

FIX_KEYS = (
    "heading_deg",
    "prior_error_m",
    "error_m",
    "sigma_horizontal_m",
    "iterations",
    "elapsed_s",
    "method",
    "failed",
)


def terrain_report(
    *,
    out_dir: Path,
    dem_paths: tuple[str, ...] = (),
    lat_deg: float | None = None,
    lon_deg: float | None = None,
) -> str:
    from horizon_nav.batch import plots

    steps = tqdm(total=6, desc="terrain", unit="step", leave=False)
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

    steps.set_postfix_str("position fix")
    fix = _demo_fix(terrain, obs, cam, sweep, az)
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
    fix_png = plots.plot_fix(
        camera=cam,
        uv_observed=fix["uv_observed"],
        uv_at_prior=fix["uv_at_prior"],
        uv_at_fix=fix["uv_at_fix"],
        offsets_en_m=fix["offsets_en_m"],
        sigma_en_m2=fix["sigma_en_m2"],
        title=f"Position fix at heading {fix['heading_deg']:.0f} deg: prior "
        f"{fix['prior_error_m']:.0f} m off -> {fix['error_m']:.2f} m "
        f"({fix['iterations']} iterations, {fix['elapsed_s'] * 1e3:.0f} ms)",
        path=out_dir / "position_fix.png",
    )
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
        "position_fix": {k: fix[k] for k in FIX_KEYS},
        "plots": [str(profile_png), str(map_png), str(views_png), str(fix_png)],
    }
    (out_dir / "terrain.json").write_text(json.dumps(summary, indent=2))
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
        f"fix           heading {fix['heading_deg']:.0f} deg, prior {fix['prior_error_m']:.0f} m "
        f"off -> {fix['error_m']:.2f} m (3-sigma {3 * fix['sigma_horizontal_m']:.2f} m), "
        f"{fix['iterations']} iterations, {fix['elapsed_s'] * 1e3:.0f} ms",
        f"plots         {out_dir}/ (horizon_profile.png, horizon_map.png, camera_views.png, "
        "position_fix.png, terrain.json)",
    ]
    return "\n".join(lines)


def _demo_fix(terrain, obs, cam, sweep, az) -> dict:  # type: ignore[no-untyped-def]
    """Locate from a simulated observation at the heading with the farthest horizon."""
    from horizon_nav.core.frames import R_enu_from_body_radial
    from horizon_nav.core.locate import LocateFix
    from horizon_nav.core.locate_profile import locate_profile

    ok = sweep.ok
    heading = float(np.degrees(az[ok][np.argmax(sweep.range_m[ok])]))
    R = R_cam_from_enu(math.radians(heading), 0.0) @ obs.R_enu_from_body
    truth = predict_camera_horizon(
        terrain, p_cam_body=obs.p_body, R_cam_from_body=R, camera=cam, n_points=512,
        fov_widening=1.0,
    )  # fmt: skip
    rng = np.random.default_rng(2026)
    uv = truth.image_px[truth.in_image] + rng.normal(0.0, 0.1, (int(truth.in_image.sum()), 2))
    prior = obs.p_body + R.T @ np.array([200.0, 0.0, -250.0])
    t0 = time.perf_counter()
    fix = locate_profile(
        terrain, camera=cam, uv_observed_px=uv, R_cam_from_body=R, prior_position_body_m=prior,
        prior_covariance_body_m2=np.eye(3) * 300.0**2, timer=time.perf_counter,
    )  # fmt: skip
    elapsed = time.perf_counter() - t0
    E = R_enu_from_body_radial(obs.p_body)
    from horizon_nav.core.profile_fit.ground import on_ground

    # What the camera would see at the prior, standing on the ground there (as the fit does).
    prior_on_ground = on_ground(terrain, prior, 1.7)
    at_prior = predict_camera_horizon(
        terrain,
        p_cam_body=prior if prior_on_ground is None else prior_on_ground,
        R_cam_from_body=R,
        camera=cam,
        n_points=512,
        fov_widening=1.0,
    )
    out = {
        "heading_deg": heading,
        "prior_error_m": float(np.linalg.norm(prior - obs.p_body)),
        "uv_observed": uv,
        "uv_at_prior": at_prior.image_px,
        "iterations": fix.iterations,
        "elapsed_s": elapsed,
        "failed": not isinstance(fix, LocateFix),
    }
    offsets = {"prior": (E @ (prior - obs.p_body))[:2], "truth": np.zeros(2)}
    if isinstance(fix, LocateFix):
        at_fix = predict_camera_horizon(
            terrain, p_cam_body=fix.position_body_m, R_cam_from_body=R, camera=cam,
            n_points=512, fov_widening=1.0,
        )  # fmt: skip
        offsets["fix"] = (E @ (fix.position_body_m - obs.p_body))[:2]
        cov = fix.covariance_enu_m2
        out |= {
            "uv_at_fix": at_fix.image_px,
            "error_m": float(np.linalg.norm(fix.position_body_m - obs.p_body)),
            "sigma_en_m2": None if cov is None else cov[:2, :2],
            "sigma_horizontal_m": math.nan if cov is None else math.sqrt(np.trace(cov[:2, :2])),
            "method": fix.method,
        }
    else:
        out |= {"uv_at_fix": np.full((0, 2), np.nan), "error_m": math.nan, "sigma_en_m2": None,
                "sigma_horizontal_m": math.nan, "method": f"failed: {fix.reason}"}  # fmt: skip
    out["offsets_en_m"] = offsets
    return out
