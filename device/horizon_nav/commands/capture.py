"""``horizon-nav simulate`` (write a capture bundle) and ``horizon-nav locate`` (solve one)."""

from __future__ import annotations

import json
import math
import threading
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from horizon_nav.commands.terrain_source import cache_dir
from horizon_nav.core.dem.site import load_site_terrain

TERRAIN_RADIUS_M = 155_000.0
DEFAULT_SEARCH_START_NS = 1_798_761_600_000_000_000  # 2027-01-01T00:00Z: reproducible default


def parse_utc_ns(text: str) -> int:
    """ISO 8601 (``2027-01-05T12:00:00Z``; no zone means UTC) to UTC ns."""
    try:
        dt = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError as exc:
        raise ValueError(f"--utc {text!r}: not an ISO 8601 time like 2027-01-05T12:00:00Z") from exc
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=UTC)
    epoch = datetime(1970, 1, 1, tzinfo=UTC)
    return (dt - epoch) // timedelta(microseconds=1) * 1000


def simulate(
    *,
    dem: Path,
    lat_deg: float,
    lon_deg: float,
    azimuth_deg: float,
    utc: str | None,
    seed: int,
    imu: str,
    out: Path,
    body: str | None = None,
    attitude: str | None = None,
    gnss_sigma_m: float | None = None,
    calibrated: bool = True,
) -> dict[str, Any]:
    """Render one press's bundle; ``calibrated``: the IMU carries its simulated sky calibration
    (`sim.device_calibration`), else none."""
    from horizon_nav.sim.device_calibration import SimCalibrationRequest, sim_device_calibration
    from horizon_nav.sim.scenario import ScenarioOptions, simulate_capture, sunlit_time_ns

    if not dem.is_file():
        raise FileNotFoundError(f"DEM not found: {dem}")
    if out.exists():
        raise FileExistsError(f"{out} exists: a bundle is never overwritten; choose a new --out")
    terrain = load_site_terrain([dem], lat_deg=lat_deg, lon_deg=lon_deg, radius_m=TERRAIN_RADIUS_M)
    check_body(body, terrain.body.name, dem)
    if utc is None:
        t_ns = sunlit_time_ns(terrain, lat_deg, lon_deg, start_ns=DEFAULT_SEARCH_START_NS)
    else:
        t_ns = parse_utc_ns(utc)
    calibration = None
    if calibrated:
        request = SimCalibrationRequest(profile=imu, seed=seed, body=terrain.body.name)
        calibration = sim_device_calibration(request, cache_dir())
    t0 = time.perf_counter()
    path = simulate_capture(
        terrain, lat_deg=lat_deg, lon_deg=lon_deg, out_dir=out,
        options=ScenarioOptions(azimuth_deg=azimuth_deg, t_ns=t_ns, seed=seed, imu_profile=imu,
                                attitude=attitude, gnss_sigma_m=gnss_sigma_m),
        cache_dir=cache_dir(), calibration=calibration,
    )  # fmt: skip
    utc_text = datetime.fromtimestamp(t_ns / 1e9, tz=UTC).isoformat()
    truth = json.loads((path / "truth.json").read_text())
    sun_az = float(truth["sun_azimuth_deg"])
    # Facing the Sun, the slopes that face the camera are in their own shadow: no lit skyline.
    off_sun = abs((azimuth_deg - sun_az + 180.0) % 360.0 - 180.0)
    return {
        "bundle": str(path), "utc": utc_text, "elapsed_s": time.perf_counter() - t0,
        "sun_azimuth_deg": sun_az, "sun_elevation_deg": float(truth["sun_elevation_deg"]),
        "view_to_sun_deg": off_sun, "body": terrain.body.name,
        "attitude_source": truth.get("attitude_source", "stars"),
    }  # fmt: skip


def check_body(asked: str | None, dem_body: str, dem: Path) -> None:
    """``--body`` must agree with the body the DEM's CRS names (it cannot turn a lunar map
    into an Earth one)."""
    if asked is not None and asked != dem_body:
        raise ValueError(
            f"--body {asked}, but {dem} is a {dem_body} DEM (its CRS says so): use a DEM of "
            f"the {asked}, or drop --body"
        )


def load_kernels_meanwhile() -> threading.Thread:
    """Start loading the horizon extraction's compiled kernels on a thread. A process's first
    numba call sets up numba's compiler context (about 0.3 s here, more on a CM4); the DEM's
    reading meanwhile is I/O and numpy, which release the GIL, so a one-shot `locate` pays
    for the set-up while it waits on the disk instead of in its horizon stage."""
    from horizon_nav.core.kernels.warmup import warm_extraction

    def load() -> None:
        try:
            warm_extraction()
        except Exception:  # the press's own call meets it and says what it is
            return

    thread = threading.Thread(target=load, name="load-kernels", daemon=True)
    thread.start()
    return thread


def locate(
    *,
    bundle_dir: Path,
    dem: Path,
    prior_lat_deg: float | None,
    prior_lon_deg: float | None,
    prior_sigma_m: float,
    solver: str,
    write_result: bool = True,
    body: str | None = None,
    map_sigma_m: float | None = None,
) -> dict[str, Any]:
    from horizon_nav.core.bundle import read_bundle
    from horizon_nav.core.bundle import write_result as save
    from horizon_nav.core.locate_bundle import BundlePrior, locate_bundle

    if not dem.is_file():
        raise FileNotFoundError(f"DEM not found: {dem}")
    if (prior_lat_deg is None) != (prior_lon_deg is None):
        raise ValueError("give both --prior-lat and --prior-lon, or neither (the bundle's prior)")
    if not prior_sigma_m > 0:
        raise ValueError(f"--prior-sigma-m must be > 0, got {prior_sigma_m}")
    if map_sigma_m is not None and not map_sigma_m >= 0:
        raise ValueError(f"--map-sigma-m must be >= 0, got {map_sigma_m}")
    t0 = time.perf_counter()
    kernels = load_kernels_meanwhile()
    bundle = read_bundle(bundle_dir)
    prior = None
    if prior_lat_deg is not None and prior_lon_deg is not None:
        prior = BundlePrior(prior_lat_deg, prior_lon_deg, prior_sigma_m)
    centre = prior or BundlePrior(bundle.info.prior.lat_deg, bundle.info.prior.lon_deg,
                                  bundle.info.prior.sigma_horizontal_m)  # fmt: skip
    terrain = load_site_terrain([dem], lat_deg=centre.lat_deg, lon_deg=centre.lon_deg,
                                radius_m=TERRAIN_RADIUS_M)  # fmt: skip
    check_body(body, terrain.body.name, dem)
    if bundle.info.body != terrain.body.name:
        raise ValueError(f"{bundle_dir} was taken on the {bundle.info.body} but {dem} maps the "
                         f"{terrain.body.name}: give the {bundle.info.body}'s DEM")  # fmt: skip
    kernels.join()
    t_load = time.perf_counter() - t0
    result = locate_bundle(
        bundle, terrain, star_cache_dir=cache_dir(), prior=prior,
        solver=solver,  # type: ignore[arg-type]
        timer=time.perf_counter, map_sigma_m=map_sigma_m,
    )  # fmt: skip
    result["elapsed_s"]["load"] = t_load
    if bundle.truth is not None and result["ok"]:
        result["truth_error_m"] = _truth_error(bundle.truth, result, terrain)
    if write_result:
        save(bundle_dir, result)
    return result


def _truth_error(truth: dict[str, Any], result: dict[str, Any], terrain: Any) -> dict[str, float]:
    import numpy as np

    from horizon_nav.core.frames import R_enu_from_body

    p_true = np.asarray(truth["p_body_m"], dtype=float)
    lat, lon = math.radians(truth["lat_deg"]), math.radians(truth["lon_deg"])
    e = R_enu_from_body(lat, lon) @ (np.asarray(result["position_body_m"]) - p_true)
    return {"horizontal": float(math.hypot(e[0], e[1])), "vertical": float(e[2])}
