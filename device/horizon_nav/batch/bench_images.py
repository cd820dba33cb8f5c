"""The image-pipeline section of BENCHMARKS.md: the paper's single-image experiment,
star identification on rendered fields, horizon-extraction accuracy, render times.

Each site: a random point in 25-26 N 30-31 E on GLD100, a time with the Sun 20-45 deg up, the
horizon image taken with the Sun behind the camera (+-40 deg), a prior 400 m off (the paper's
single-image set-up; the map is the truth here), and the `VARIANTS`: the BOM's MEMS part
sky-calibrated (the device as shipped: a simulated 10-image session of each site's unit,
`sim.device_calibration`), the same part uncalibrated, the tactical LN-200S class (a named
option), each press told the map's height error as the device measures it (the map's own
roughness: it does not know the map is the truth); and the shipped part's capture again with the
press told the map is the ground (the ideal set-up, `locate --map-sigma-m 0`).
`locate_bundle` solves each; its LM positions give the error after each iteration.
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from horizon_nav.batch.bench import GLD100, _commit, _data_dir, _machine
from horizon_nav.batch.bench_batch import replace_section
from horizon_nav.core.camera import paper_camera
from horizon_nav.core.frames import R_enu_from_body_radial
from horizon_nav.core.horizon.predict import observer_above_ground

START_NS = 1_798_761_600_000_000_000  # 2027-01-01
STAGES = ("stars", "imu", "horizon", "solve", "total")
# (row label, IMU profile, sky-calibrated); the first is the shipped device.
# (label, IMU profile, sky-calibrated, the map's height error the press is told: None =
# measured from the map's roughness as the device does, 0 = the map is the ground)
VARIANTS: tuple[tuple[str, str, bool, float | None], ...] = (
    ("mems, sky-calibrated (shipped)", "mems", True, None),
    ("mems, uncalibrated", "mems", False, None),
    ("tactical (option), sky-calibrated", "tactical", True, None),
    ("mems, sky-calibrated; the press told the map is the ground (ideal)", "mems", True, 0.0),
)
SHIPPED = VARIANTS[0][0]
ITER_COLUMNS = (0, 1, 2, 3, 5, 10, 20)  # 0: the prior
CHI2_2DOF_3SIGMA = 11.83  # the 99.73 % point of chi-square(2): outside the 3-sigma ellipse


def _sun_azimuth(obs: Any, sun: np.ndarray) -> float:
    e = obs.R_enu_from_body @ sun
    return math.atan2(e[0], e[1])


def _single_image(terrain: Any, cache: Path, n_sites: int, rng: np.random.Generator,
                  progress: tqdm) -> list[dict[str, Any]]:  # fmt: skip
    from horizon_nav.core.bundle import read_bundle
    from horizon_nav.sim.device_calibration import SimCalibrationRequest, sim_device_calibration
    from horizon_nav.sim.render_horizon import sun_direction_body
    from horizon_nav.sim.scenario import ScenarioOptions, simulate_capture, sunlit_time_ns

    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="hn-bench-"))
    for i in range(n_sites):
        lat, lon = 25.0 + rng.uniform(0.1, 0.9), 30.0 + rng.uniform(0.1, 0.9)
        t = sunlit_time_ns(terrain, lat, lon, start_ns=START_NS + int(rng.uniform(0, 20) * 86400e9))
        obs = observer_above_ground(terrain, math.radians(lat), math.radians(lon))
        az = math.degrees(_sun_azimuth(obs, sun_direction_body(t))) + 180 + rng.uniform(-40, 40)
        bundles: dict[tuple[str, bool], Any] = {}
        for k, (label, imu, calibrated, map_sigma) in enumerate(VARIANTS):
            if (imu, calibrated) not in bundles:  # one capture per device, located per variant
                cal = None
                if calibrated:
                    cal = sim_device_calibration(SimCalibrationRequest(profile=imu, seed=i), cache)
                out = tmp / f"s{i}_{k}"
                simulate_capture(terrain, lat_deg=lat, lon_deg=lon, out_dir=out, cache_dir=cache,
                                 options=ScenarioOptions(azimuth_deg=az, t_ns=t, seed=i,
                                                         imu_profile=imu, prior_offset_m=400.0,
                                                         prior_sigma_m=400.0),
                                 calibration=cal)  # fmt: skip
                bundles[(imu, calibrated)] = read_bundle(out)
            row = _locate_row(bundles[(imu, calibrated)], terrain, cache, map_sigma)
            rows.append({"site": i, "imu": label, "lat": lat, "lon": lon, "az": az % 360, **row})
            progress.update()
    return rows


def _locate_row(b: Any, terrain: Any, cache: Path, map_sigma_m: float | None) -> dict[str, Any]:
    """One bundle located from a prior 400 m off: the outcome, the error and the LM's track."""
    from horizon_nav.core.locate_bundle import BundlePrior, locate_bundle

    t0 = time.perf_counter()
    prior = BundlePrior(b.info.prior.lat_deg, b.info.prior.lon_deg, 400.0)
    res = locate_bundle(b, terrain, star_cache_dir=cache, prior=prior, timer=time.perf_counter,
                        map_sigma_m=map_sigma_m)  # fmt: skip
    wall = time.perf_counter() - t0
    p_true = np.asarray(b.truth["p_body_m"]) if b.truth else None
    err = nees2 = sigma = None
    if res["ok"] and p_true is not None:
        e = R_enu_from_body_radial(p_true) @ (np.asarray(res["position_body_m"]) - p_true)
        err = math.hypot(e[0], e[1])
        C = np.asarray(res["covariance_enu_m2"], dtype=np.float64)[:2, :2]
        nees2 = float(e[:2] @ np.linalg.solve(C, e[:2]))  # horizontal NEES of the claim
        sigma = math.sqrt(float(np.trace(C)))
    track = []
    if p_true is not None and res["stages"].get("solve", {}).get("ok"):
        solve = res["stages"]["solve"]
        E = R_enu_from_body_radial(p_true)
        for q in [solve["prior_body_m"], *solve["track_body_m"]]:
            e = E @ (np.asarray(q) - p_true)
            track.append(math.hypot(e[0], e[1]))
    return {"ok": res["ok"], "reason": res["reason"], "error_m": err, "nees2": nees2,
            "sigma_m": sigma, "elapsed": res["elapsed_s"], "wall_s": wall,
            "track": track}  # fmt: skip


def _star_id(cache: Path, n: int, rng: np.random.Generator, progress: tqdm) -> dict[str, Any]:
    from horizon_nav.core.stars import StarAttitude, load_star_database, solve_star_attitude
    from horizon_nav.sim.render_stars import R_cam_from_icrs_pointing, render_star_field
    from horizon_nav.sim.star_catalog import load_hipparcos

    cam = paper_camera()
    cat = load_hipparcos(cache)
    db = load_star_database(cam, cache)
    errs, times, failed, false = [], [], 0, 0
    for _ in range(n):
        ra = rng.uniform(0, 2 * math.pi)
        dec = math.asin(rng.uniform(-1, 1))
        R = R_cam_from_icrs_pointing(ra, dec, rng.uniform(0, 2 * math.pi))
        field = render_star_field(cat, cam, R, t_ns=START_NS, rng=rng)
        t0 = time.perf_counter()
        att = solve_star_attitude(field.image, cam, db)
        times.append(time.perf_counter() - t0)
        if not isinstance(att, StarAttitude):
            failed += 1
            continue
        z_true, z_est = R[2], att.R_cam_from_icrs[2]
        ang = math.degrees(math.acos(min(1.0, float(z_true @ z_est)))) * 3600
        if ang > 60.0:
            false += 1
        else:
            errs.append(ang)
    progress.update()
    return {"n": n, "failed": failed, "false": false, "errs": errs, "times": times}


def _extraction(terrain: Any, n: int, rng: np.random.Generator, progress: tqdm) -> dict[str, Any]:
    from horizon_nav.core.frames import R_cam_from_enu
    from horizon_nav.core.horizon.extract import HorizonExtraction, extract_horizon
    from horizon_nav.sim.render_horizon import (
        pixel_rays_cam,
        render_horizon,
        sun_direction_from_enu,
    )

    cam = paper_camera()
    rays = pixel_rays_cam(cam)
    d_all, t_render, t_extract, lost = [], [], [], 0
    for _ in range(n):
        lat, lon = 25.0 + rng.uniform(0.1, 0.9), 30.0 + rng.uniform(0.1, 0.9)
        obs = observer_above_ground(terrain, math.radians(lat), math.radians(lon))
        az = rng.uniform(0, 2 * math.pi)
        R = R_cam_from_enu(az, 0.0) @ obs.R_enu_from_body
        sun = sun_direction_from_enu(obs.R_enu_from_body, az + math.pi + rng.uniform(-0.7, 0.7),
                                     math.radians(rng.uniform(15, 45)))  # fmt: skip
        t0 = time.perf_counter()
        r = render_horizon(terrain, camera=cam, p_cam_body=obs.p_body, R_cam_from_body=R,
                           sun_dir_body=sun, rng=rng, rays_cam=rays)  # fmt: skip
        t_render.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ext = extract_horizon(r.image_dn, camera=cam)
        t_extract.append(time.perf_counter() - t0)
        if not isinstance(ext, HorizonExtraction):
            lost += 1
            continue
        cols = np.round(ext.uv_px[:, 0]).astype(int)
        truth = r.skyline_v_px[cols]
        ok = np.isfinite(truth)
        d_all.append(ext.uv_px[ok, 1] - truth[ok])
    progress.update()
    d = np.concatenate(d_all) if d_all else np.zeros(0)
    return {"n": n, "lost": lost, "d": d, "t_render": t_render, "t_extract": t_extract}


def run_images_section(*, data_dir: Path | None, out: Path, cache: Path, sites: int = 10,
                       star_fields: int = 200, extraction_images: int = 10) -> str:  # fmt: skip
    from horizon_nav.core.dem.site import load_site_terrain
    from horizon_nav.core.kernels.warmup import warm_up

    warm_up()
    dem = _data_dir(data_dir) / GLD100
    if not dem.exists():
        raise FileNotFoundError(f"benchmark DEM {dem} missing; pass --data or set HORIZON_NAV_DATA")
    terrain = load_site_terrain([dem], lat_deg=25.5, lon_deg=30.5, radius_m=175_000.0)
    rng = np.random.default_rng(2027)
    progress = tqdm(total=len(VARIANTS) * sites + 2, desc="bench images", unit="step")
    single = _single_image(terrain, cache, sites, rng, progress)
    stars = _star_id(cache, star_fields, rng, progress)
    ext = _extraction(terrain, extraction_images, rng, progress)
    progress.close()
    text = _format(single, stars, ext, sites, star_fields, extraction_images)
    out.write_text(replace_section(out, "images", text))
    return text


def _pct(v: list[float] | np.ndarray, q: float) -> float:
    return float(np.percentile(v, q)) if len(v) else math.nan


def _variant_row(single: list[dict[str, Any]], label: str) -> str:
    """One row of the single-image table: fixes, error, the claim and how often it failed."""
    rs = [r for r in single if r["imu"] == label]
    ok = [r for r in rs if r["ok"] and r["error_m"] is not None]
    e = [r["error_m"] for r in ok]
    st = {k: statistics.median([r["elapsed"].get(k, math.nan) for r in ok]) * 1e3
          for k in ("stars", "imu", "horizon", "solve", "total")} if ok else {}  # fmt: skip
    sig = [r["sigma_m"] for r in ok if r.get("sigma_m") is not None]
    beyond = sum(1 for r in ok if (r.get("nees2") or 0.0) > CHI2_2DOF_3SIGMA)
    return (
        f"| {label} | {len(ok)}/{len(rs)} | {_pct(e, 50):.2f} m | "
        f"{(max(e) if e else math.nan):.1f} m | {_pct(sig, 50):.1f} m | {beyond}/{len(ok)} | "
        f"{len(rs) - len(ok)} | " + " / ".join(f"{st.get(k, math.nan):.0f}" for k in STAGES) + " |"
    )


def _format(single: list[dict[str, Any]], stars: dict[str, Any], ext: dict[str, Any],
            sites: int, n_fields: int, n_images: int) -> str:  # fmt: skip
    lines = [
        "## Image pipeline",
        "",
        f"- machine: {_machine()}; commit {_commit()}; one core",
        "- made by `make bench-images` (`horizon-nav bench --images`)",
        "",
        f"### The paper's single-image experiment ({sites} sites in 25-26 N 30-31 E on GLD100, "
        "prior 400 m off, rendered images, Sun behind the camera; the map is the truth)",
        "",
        "| IMU | fixes | median horizontal | max horizontal | claimed horizontal sigma median | "
        "beyond the 3-sigma ellipse | failed | median stars / imu / horizon / solve / total (ms) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    lines += [_variant_row(single, label) for label, *_ in VARIANTS]
    lines += ["", f"Error after each iteration (median over the {SHIPPED} sites; an iteration "
              "is one prediction + solve of the fit, the coarse grid comes before iteration "
              "1):", "",
              "| iteration | " + " | ".join(str(k) for k in ITER_COLUMNS) + " | final |",
              "|---|" + "---|" * (len(ITER_COLUMNS) + 1)]  # fmt: skip
    tracks = [r["track"] for r in single if r["imu"] == SHIPPED and r["track"]]
    if tracks:
        cells = []
        for k in ITER_COLUMNS:
            vals = [t[min(k, len(t) - 1)] for t in tracks]
            cells.append(f"{statistics.median(vals):.1f} m")
        done = [r["error_m"] for r in single if r["imu"] == SHIPPED and r["error_m"] is not None]
        final = statistics.median(done)
        lines.append("| median horizontal error | " + " | ".join(cells) + f" | {final:.2f} m |")
    failed = [r for r in single if not r["ok"]]
    if failed:
        lines += ["", "Failures:", ""]
        lines += [f"- site {r['site']} ({r['lat']:.4f}, {r['lon']:.4f}, facing "
                  f"{r['az']:.0f} deg), {r['imu']}: {r['reason']}" for r in failed]  # fmt: skip
    lines += [
        "",
        "The paper: 400 m -> 73 m after 20 iterations (SQPnP, one rendered image). The press "
        "assumes the map lacks the relief its own roughness says it lacks (3 m on GLD100, "
        "`core.dem.roughness`), so it weighs down the near ridges that would pin it here, where "
        "the map is the ground; the ideal row tells it so (its claim then counts pixels, the "
        "attitude chain and the focal length only, and the count outside the 3-sigma ellipse "
        "says how far to trust it). Goals: the shipped part 10/10 "
        "fixes, median <= 2 m, max <= 15 m; the whole press-to-fix "
        "computation <= 250 ms on one core (the `total` column: star attitude with the "
        "database loaded, gyro integration, extraction, fit).",
        "",
        f"### Star identification on {n_fields} rendered Hipparcos fields (random attitudes, "
        "30 deg FOV, mag <= 7.5, noise and hot pixels)",
        "",
        '| solved | false (> 60") | boresight error median / p95 / max | time median / p95 |',
        "|---|---|---|---|",
        f"| {100 * (stars['n'] - stars['failed'] - stars['false']) / stars['n']:.1f} % | "
        f'{stars["false"]} | {_pct(stars["errs"], 50):.2f}" / {_pct(stars["errs"], 95):.2f}" '
        f'/ {(max(stars["errs"]) if stars["errs"] else math.nan):.2f}" | '
        f"{_pct(stars['times'], 50) * 1e3:.1f} ms / {_pct(stars['times'], 95) * 1e3:.1f} ms |",
        "",
        'Goals: >= 99.5 % solved, no false solutions, <= 5" cross-boresight. The eight real '
        'frames: worst 4.9" against cedar-solve (tests/core/test_stars.py).',
        "",
        f"### Horizon extraction against the rendered silhouette ({n_images} images)",
        "",
        "| points | bias | RMS | p99 abs | lost images | render median | extraction median |",
        "|---|---|---|---|---|---|---|",
        f"| {ext['d'].size} | {float(np.mean(ext['d'])):+.4f} px | "
        f"{float(np.sqrt(np.mean(ext['d'] ** 2))):.4f} px | "
        f"{_pct(np.abs(ext['d']), 99):.3f} px | {ext['lost']} | "
        f"{_pct(ext['t_render'], 50):.2f} s | {_pct(ext['t_extract'], 50) * 1e3:.1f} ms |",
        "",
        "Goals: <= 0.1 px RMS, <= 0.02 px bias; extraction <= 20 ms and render <= 2 s per "
        "1024^2 image on one core.",
    ]
    return "\n".join(lines)
