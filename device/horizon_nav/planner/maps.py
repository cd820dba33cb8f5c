"""Maps of the predicted fix quality over a region (issue 12, part 2).

Sites on a grid ``step_m`` apart (north-south and east-west, on the body's mean sphere) over
the region; at each, `advise_heading` for ``headings`` headings evenly from north. Sites are
spread over local processes or a Dask cluster by `batch.parallel.map_runs` (a worker loads
the region's terrain once: `batch.run_one.region_terrains`). The result (`run_plan`) is the
JSON of ``horizon-nav plan``: ``{"sites": [{"lat_deg", "lon_deg", "best_azimuth_deg",
"best_sigma_horizontal_m", "sigma_by_azimuth_m": [...]}, ...], "azimuths_deg", "config",
...}``; a sigma is null where no fix is possible (too few horizon points in the image, no DEM).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from horizon_nav.batch.parallel import Progress, map_runs

MAX_SITES = 20_000
MIN_STEP_M = 10.0


@dataclass(frozen=True)
class PlanConfig:
    """The map's set-up (``config`` in the JSON)."""

    dem: str
    region: tuple[float, float, float, float]  # lat min, lat max, lon min, lon max (deg)
    step_m: float = 500.0
    headings: int = 36
    solver: Literal["tdlt", "epnp", "sqpnp"] = "tdlt"
    pixel_noise_px: float = 0.1
    attitude_noise_arcsec: float = 30.0
    refine_attitude: bool = True
    dem_error: bool = True
    height_above_ground_m: float = 1.7
    max_range_m: float = 150_000.0

    def __post_init__(self) -> None:
        la0, la1, lo0, lo1 = self.region
        if not (-90.0 <= la0 < la1 <= 90.0) or not lo0 < lo1:
            raise ValueError(
                "--region LATMIN LATMAX LONMIN LONMAX needs LATMIN < LATMAX within ±90 and "
                f"LONMIN < LONMAX, got {list(self.region)}"
            )
        if not (self.step_m >= MIN_STEP_M and math.isfinite(self.step_m)):
            raise ValueError(f"--step-m must be >= {MIN_STEP_M:g} m, got {self.step_m}")
        if not 1 <= self.headings <= 360:
            raise ValueError(f"--headings must be in 1..360, got {self.headings}")
        if self.solver not in ("tdlt", "epnp", "sqpnp"):
            raise ValueError(f"--solver must be tdlt, epnp or sqpnp, got {self.solver!r}")
        if not self.pixel_noise_px > 0.0 or not self.attitude_noise_arcsec >= 0.0:
            raise ValueError("--pixel-noise-px must be > 0 and --attitude-noise-arcsec >= 0")
        if not self.max_range_m > 0.0:
            raise ValueError(f"--max-range-m must be > 0, got {self.max_range_m}")

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["region"] = list(self.region)
        return d

    def azimuths_deg(self) -> list[float]:
        return [360.0 * k / self.headings for k in range(self.headings)]


def site_grid(
    region: tuple[float, float, float, float], step_m: float, body_radius_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """(latitudes, longitudes) of the grid's rows and columns (deg): ``step_m`` apart from the
    south-west corner (longitude spacing at the region's mid latitude)."""
    la0, la1, lo0, lo1 = region
    dlat = math.degrees(step_m / body_radius_m)
    lat_c = math.radians(0.5 * (la0 + la1))
    dlon = math.degrees(step_m / (body_radius_m * max(math.cos(lat_c), 1e-6)))
    lats = la0 + dlat * np.arange(math.floor((la1 - la0) / dlat + 1e-9) + 1)
    lons = lo0 + dlon * np.arange(math.floor((lo1 - lo0) / dlon + 1e-9) + 1)
    return lats, lons


def check_region(config: PlanConfig) -> tuple[np.ndarray, np.ndarray]:
    """The grid, after checking that the DEM opens, holds the region and that the grid is not
    too big (clear errors otherwise)."""
    from horizon_nav.core.dem.errors import DemOutsideCoverage
    from horizon_nav.core.dem.io import open_dem

    with open_dem(config.dem) as src:
        c = src.coverage
        radius = src.body.mean_radius_m
    la0, la1, lo0, lo1 = config.region
    if (
        la0 < c.lat_south_deg
        or la1 > c.lat_north_deg
        or lo0 < c.lon_west_deg
        or (lo1 > c.lon_east_deg)
    ):
        raise DemOutsideCoverage(
            f"--region {la0:g} {la1:g} {lo0:g} {lo1:g} is not inside the DEM {config.dem} "
            f"(covers {c.describe()}); choose a region inside it (horizons beyond the DEM's "
            "edge are cut short)"
        )
    lats, lons = site_grid(config.region, config.step_m, radius)
    n = lats.size * lons.size
    if n > MAX_SITES:
        raise ValueError(
            f"--step-m {config.step_m:g} gives {lats.size} x {lons.size} = {n} sites over the "
            f"region, more than {MAX_SITES}; use a larger --step-m or a smaller --region"
        )
    return lats, lons


def plan_site(cfg: dict[str, Any], index: int) -> dict[str, Any]:
    """Site ``index`` of the grid (row-major from the south-west): the advisor's record."""
    from horizon_nav.batch.run_one import region_terrains
    from horizon_nav.core.camera import paper_camera
    from horizon_nav.core.dem.errors import DemError
    from horizon_nav.core.planning import ErrorModel, advise_heading

    region = tuple(cfg["region"])
    truth, _ = region_terrains(cfg["dem"], None, region, cfg["max_range_m"])  # type: ignore[arg-type]
    lats, lons = cfg["grid_lat_deg"], cfg["grid_lon_deg"]
    lat, lon = lats[index // len(lons)], lons[index % len(lons)]
    model = ErrorModel(
        pixel_sigma_px=cfg["pixel_noise_px"],
        attitude_sigma_arcsec=cfg["attitude_noise_arcsec"],
        refine_attitude=cfg["refine_attitude"],
        dem_error=cfg["dem_error"],
    )
    n = len(cfg["azimuths_deg"])
    rec: dict[str, Any] = {"index": index, "lat_deg": lat, "lon_deg": lon,
                           "best_azimuth_deg": None, "best_sigma_horizontal_m": None,
                           "sigma_by_azimuth_m": [None] * n, "reason": None}  # fmt: skip
    t0 = time.perf_counter()
    try:
        adv = advise_heading(truth, lat_deg=lat, lon_deg=lon, camera=paper_camera(), model=model,
                             solver=cfg["solver"], azimuths_deg=cfg["azimuths_deg"],
                             height_above_ground_m=cfg["height_above_ground_m"])  # fmt: skip
    except (DemError, ValueError) as exc:
        rec["reason"] = str(exc)
        rec["elapsed_s"] = time.perf_counter() - t0
        return rec
    rec["elapsed_s"] = time.perf_counter() - t0
    rec["best_azimuth_deg"] = adv.best_azimuth_deg
    rec["best_sigma_horizontal_m"] = _finite(adv.best_sigma_horizontal_m)
    rec["sigma_by_azimuth_m"] = [_finite(v) for v in adv.sigma_by_azimuth_m]
    if not adv.ok:
        rec["reason"] = adv.predictions[0].reason
    return rec


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def run_plan(
    config: PlanConfig,
    *,
    workers: int = 1,
    scheduler: Any = None,
    progress: Progress | None = None,
    grid: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, Any]:
    """The map (module docstring); ``grid`` from `check_region` (checked here if None)."""
    from horizon_nav import __version__
    from horizon_nav.batch.run_one import region_terrains

    lats, lons = grid if grid is not None else check_region(config)
    t0 = time.perf_counter()
    region_terrains(config.dem, None, config.region, config.max_range_m)
    load_s = time.perf_counter() - t0
    cfg = {**config.to_json(), "azimuths_deg": config.azimuths_deg(),
           "grid_lat_deg": [float(v) for v in lats],
           "grid_lon_deg": [float(v) for v in lons]}  # fmt: skip
    sites = map_runs(plan_site, cfg, lats.size * lons.size, workers=workers, scheduler=scheduler,
                     progress=progress)  # fmt: skip
    elapsed = time.perf_counter() - t0
    per_site = [r["elapsed_s"] for r in sites if r.get("elapsed_s") is not None]
    best = [r["best_sigma_horizontal_m"] for r in sites if r["best_sigma_horizontal_m"] is not None]
    typical = [float(np.median([v for v in r["sigma_by_azimuth_m"] if v is not None]))
               for r in sites if any(v is not None for v in r["sigma_by_azimuth_m"])]  # fmt: skip
    return {
        "software_version": __version__,
        "config": {**config.to_json(), "workers": workers if scheduler is None else None,
                   "scheduler": None if scheduler is None else str(scheduler)},
        "azimuths_deg": config.azimuths_deg(),
        "grid": {"lat_deg": cfg["grid_lat_deg"], "lon_deg": cfg["grid_lon_deg"]},
        "elapsed_s": elapsed,
        "load_s": load_s,
        "median_site_s": float(np.median(per_site)) if per_site else None,
        "summary": {
            "sites": len(sites),
            "sites_without_fix": len(sites) - len(best),
            "median_best_sigma_m": float(np.median(best)) if best else None,
            "median_sigma_any_heading_m": float(np.median(typical)) if typical else None,
        },
        "sites": [{k: v for k, v in r.items() if k not in ("index",)} for r in sites],
    }  # fmt: skip


def summary_text(result: dict[str, Any]) -> str:
    s = result["summary"]
    c = result["config"]

    def m(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.3g} m"

    return "\n".join([
        f"sites             {s['sites']} ({len(result['grid']['lat_deg'])} x "
        f"{len(result['grid']['lon_deg'])}, {c['step_m']:g} m), {len(result['azimuths_deg'])} "
        f"headings, {c['solver']}",
        f"best heading      median sigma {m(s['median_best_sigma_m'])} (a typical heading: "
        f"{m(s['median_sigma_any_heading_m'])})",
        f"no fix possible   {s['sites_without_fix']} sites",
        f"time              {result['elapsed_s']:.1f} s (terrain {result['load_s']:.1f} s, "
        f"{1e3 * (result['median_site_s'] or 0):.0f} ms per site)",
    ])  # fmt: skip
